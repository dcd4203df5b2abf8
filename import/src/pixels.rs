//! sensor_msgs images to RGB: the raw encodings robots record (rgb8, bgr8, rgba8, bgra8,
//! mono8, mono16 and the four 8-bit Bayer mosaics, demosaiced bilinearly) and
//! CompressedImage's JPEG and PNG.

use imost_core::RgbImage;

use crate::messages::{CompressedImage, RawImage};

/// The bilinear demosaic: each missing colour is the mean of the 3×3 neighbours that
/// carry it (4 for green at a red or blue site, 2 or 4 for red and blue).
fn demosaic(width: usize, height: usize, pattern: [usize; 4], sample: impl Fn(usize, usize) -> u8) -> RgbImage {
    let colour = |x: usize, y: usize| pattern[(y % 2) * 2 + x % 2];
    let mut out = RgbImage::new(width as u32, height as u32);
    for y in 0..height {
        for x in 0..width {
            let mut sums = [0u32; 3];
            let mut counts = [0u32; 3];
            for ny in y.saturating_sub(1)..(y + 2).min(height) {
                for nx in x.saturating_sub(1)..(x + 2).min(width) {
                    let c = colour(nx, ny);
                    sums[c] += u32::from(sample(nx, ny));
                    counts[c] += 1;
                }
            }
            let own = colour(x, y);
            let mut rgb = [0u8; 3];
            for (c, value) in rgb.iter_mut().enumerate() {
                *value = if c == own {
                    sample(x, y)
                } else {
                    (sums[c] + counts[c] / 2).checked_div(counts[c]).unwrap_or(0) as u8
                };
            }
            out.put_pixel(x as u32, y as u32, image::Rgb(rgb));
        }
    }
    out
}

/// Decodes a raw image, refusing encodings it does not know and buffers shorter than
/// `step × height`. The error says what was found.
pub fn decode_raw(image: &RawImage<'_>) -> Result<RgbImage, String> {
    let (width, height, step) = (image.width as usize, image.height as usize, image.step as usize);
    if width == 0 || height == 0 {
        return Err(format!("image is {width}×{height}"));
    }
    let encoding = image.encoding.to_ascii_lowercase();
    let bytes_per_pixel = match encoding.as_str() {
        "rgb8" | "bgr8" | "8uc3" => 3,
        "rgba8" | "bgra8" | "8uc4" => 4,
        "mono8" | "8uc1" | "bayer_rggb8" | "bayer_bggr8" | "bayer_gbrg8" | "bayer_grbg8" => 1,
        "mono16" | "16uc1" => 2,
        other => {
            return Err(format!(
                "unsupported image encoding `{other}` (rgb8, bgr8, rgba8, bgra8, mono8, mono16, bayer_rggb8, \
                 bayer_bggr8, bayer_gbrg8, bayer_grbg8)"
            ));
        }
    };
    if step < width * bytes_per_pixel || image.data.len() < step * (height - 1) + width * bytes_per_pixel {
        return Err(format!(
            "{width}×{height} {encoding} needs {} bytes per row and {} rows, found step {step} and {} bytes",
            width * bytes_per_pixel,
            height,
            image.data.len()
        ));
    }
    let at = |x: usize, y: usize, k: usize| image.data[y * step + x * bytes_per_pixel + k];
    let bayer = |pattern: [usize; 4]| demosaic(width, height, pattern, |x, y| at(x, y, 0));
    const R: usize = 0;
    const G: usize = 1;
    const B: usize = 2;
    Ok(match encoding.as_str() {
        "bayer_rggb8" => bayer([R, G, G, B]),
        "bayer_bggr8" => bayer([B, G, G, R]),
        "bayer_gbrg8" => bayer([G, B, R, G]),
        "bayer_grbg8" => bayer([G, R, B, G]),
        _ => RgbImage::from_fn(width as u32, height as u32, |x, y| {
            let (x, y) = (x as usize, y as usize);
            image::Rgb(match encoding.as_str() {
                "rgb8" | "rgba8" => [at(x, y, 0), at(x, y, 1), at(x, y, 2)],
                // OpenCV's 8UC3 and 8UC4 are BGR(A).
                "bgr8" | "bgra8" | "8uc3" | "8uc4" => [at(x, y, 2), at(x, y, 1), at(x, y, 0)],
                "mono16" | "16uc1" => {
                    let high = if image.is_bigendian { at(x, y, 0) } else { at(x, y, 1) };
                    [high; 3]
                }
                _ => [at(x, y, 0); 3],
            })
        }),
    })
}

/// Decodes a CompressedImage (JPEG or PNG, whatever `format` says).
pub fn decode_compressed(image: &CompressedImage<'_>) -> Result<RgbImage, String> {
    image::load_from_memory(image.data)
        .map(|decoded| decoded.to_rgb8())
        .map_err(|e| format!("cannot decode the `{}` CompressedImage: {e}", image.format))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::Header;

    fn raw<'a>(encoding: &str, width: u32, height: u32, step: u32, data: &'a [u8]) -> RawImage<'a> {
        RawImage {
            header: Header::default(),
            height,
            width,
            encoding: encoding.into(),
            is_bigendian: false,
            step,
            data,
        }
    }

    #[test]
    fn colour_orders_and_row_padding_are_honoured() {
        // 2×1 pixels, rows padded to 8 bytes.
        let data = [10, 20, 30, 40, 50, 60, 0, 0];
        let rgb = decode_raw(&raw("rgb8", 2, 1, 8, &data)).unwrap();
        assert_eq!(rgb.get_pixel(1, 0).0, [40, 50, 60]);
        let bgr = decode_raw(&raw("bgr8", 2, 1, 8, &data)).unwrap();
        assert_eq!(bgr.get_pixel(1, 0).0, [60, 50, 40]);
        let mono = decode_raw(&raw("mono8", 2, 1, 8, &data)).unwrap();
        assert_eq!(mono.get_pixel(1, 0).0, [20, 20, 20]);
        let mono16 = decode_raw(&raw("mono16", 2, 1, 4, &[0x34, 0x12, 0xff, 0x80])).unwrap();
        assert_eq!(mono16.get_pixel(1, 0).0, [0x80; 3]);
    }

    #[test]
    fn a_uniform_scene_demosaics_to_its_colour() {
        // An RGGB mosaic of a flat (200, 100, 50) surface.
        let (w, h) = (6usize, 4usize);
        let data: Vec<u8> = (0..h)
            .flat_map(|y| {
                (0..w).map(move |x| match (y % 2, x % 2) {
                    (0, 0) => 200,
                    (1, 1) => 50,
                    _ => 100,
                })
            })
            .collect();
        let rgb = decode_raw(&raw("bayer_rggb8", w as u32, h as u32, w as u32, &data)).unwrap();
        assert!(rgb.pixels().all(|p| p.0 == [200, 100, 50]));
        // Read as BGGR, red and blue swap.
        let bgr = decode_raw(&raw("bayer_bggr8", w as u32, h as u32, w as u32, &data)).unwrap();
        assert_eq!(bgr.get_pixel(2, 2).0, [50, 100, 200]);
    }

    #[test]
    fn short_buffers_and_unknown_encodings_are_refused() {
        let error = decode_raw(&raw("rgb8", 4, 4, 12, &[0; 40])).unwrap_err();
        assert!(error.contains("found step 12 and 40 bytes"), "{error}");
        let error = decode_raw(&raw("yuv422", 2, 2, 4, &[0; 8])).unwrap_err();
        assert!(error.contains("unsupported image encoding `yuv422`"), "{error}");
        let broken = CompressedImage { header: Header::default(), format: "jpeg".into(), data: &[0xff, 0xd8, 0x00] };
        assert!(decode_compressed(&broken).unwrap_err().contains("`jpeg` CompressedImage"));
    }
}
