//! Bilinear resampling with half-pixel centres (OpenCV's `INTER_LINEAR`, PyTorch's
//! `align_corners = False`), the convention networks are exported with; and reduction by
//! area (OpenCV's `INTER_AREA`), as a smaller camera would integrate each pixel.

use imost_core::RgbImage;
use imost_core::image;

/// For each of `out` samples along an axis of `input` samples: the two source indices
/// and the weight of the second, edges clamped.
pub fn axis(out: usize, input: usize) -> Vec<(usize, usize, f32)> {
    let scale = input as f32 / out.max(1) as f32;
    (0..out)
        .map(|o| {
            let source = ((o as f32 + 0.5) * scale - 0.5).max(0.0);
            let low = (source.floor() as usize).min(input.saturating_sub(1));
            (low, (low + 1).min(input.saturating_sub(1)), source - low as f32)
        })
        .collect()
}

/// `plane` (`width`×`height`, row-major) resampled to `out_width`×`out_height`.
pub fn resize_plane(plane: &[f32], width: usize, height: usize, out_width: usize, out_height: usize) -> Vec<f32> {
    let (xs, ys) = (axis(out_width, width), axis(out_height, height));
    let mut out = Vec::with_capacity(out_width * out_height);
    for &(y0, y1, fy) in &ys {
        let (top, bottom) = (&plane[y0 * width..(y0 + 1) * width], &plane[y1 * width..(y1 + 1) * width]);
        out.extend(xs.iter().map(|&(x0, x1, fx)| {
            let upper = top[x0] * (1.0 - fx) + top[x1] * fx;
            let lower = bottom[x0] * (1.0 - fx) + bottom[x1] * fx;
            upper * (1.0 - fy) + lower * fy
        }));
    }
    out
}

/// For each of `out` samples along an axis of `input` samples (`out` ≤ `input`): the
/// first source index and the weights of the sources the output pixel's span covers,
/// each the share of it that source covers (they sum to 1).
pub fn area_axis(out: usize, input: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = input as f64 / out.max(1) as f64;
    (0..out)
        .map(|o| {
            let (start, end) = (o as f64 * scale, (o as f64 + 1.0) * scale);
            let first = start.floor() as usize;
            let last = (end.ceil() as usize).min(input).max(first + 1);
            let weights =
                (first..last).map(|i| ((end.min(i as f64 + 1.0) - start.max(i as f64)) / scale) as f32).collect();
            (first, weights)
        })
        .collect()
}

/// `plane` (`width`×`height`, row-major) reduced to `out_width`×`out_height` by area:
/// each output pixel the mean of the input area it covers, as a camera of the smaller
/// size would integrate it. Both output sides must not exceed the input's.
pub fn area_plane(plane: &[f32], width: usize, height: usize, out_width: usize, out_height: usize) -> Vec<f32> {
    let (xs, ys) = (area_axis(out_width, width), area_axis(out_height, height));
    let mut rows = Vec::with_capacity(out_width * height);
    for y in 0..height {
        let row = &plane[y * width..(y + 1) * width];
        rows.extend(
            xs.iter().map(|(first, weights)| weights.iter().zip(&row[*first..]).map(|(w, v)| w * v).sum::<f32>()),
        );
    }
    let mut out = Vec::with_capacity(out_width * out_height);
    for (first, weights) in &ys {
        out.extend(
            (0..out_width)
                .map(|x| weights.iter().enumerate().map(|(k, w)| w * rows[(first + k) * out_width + x]).sum::<f32>()),
        );
    }
    out
}

/// `image` reduced to `width`×`height` by area ([`area_plane`]), channel by channel.
pub fn area_image(image: &RgbImage, width: u32, height: u32) -> RgbImage {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let planes: Vec<Vec<f32>> = (0..3)
        .map(|c| {
            let plane: Vec<f32> = image.pixels().map(|p| f32::from(p.0[c])).collect();
            area_plane(&plane, w, h, width as usize, height as usize)
        })
        .collect();
    RgbImage::from_fn(width, height, |x, y| {
        let at = y as usize * width as usize + x as usize;
        image::Rgb([0, 1, 2].map(|c| planes[c][at].round().clamp(0.0, 255.0) as u8))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_reduction_averages_what_each_output_pixel_covers() {
        // Halving: the mean of each pair; by 2×2 blocks in two dimensions.
        assert_eq!(area_plane(&[0.0, 2.0, 4.0, 6.0], 4, 1, 2, 1), [1.0, 5.0]);
        assert_eq!(area_plane(&[1.0, 3.0, 5.0, 7.0], 2, 2, 1, 1), [4.0]);
        // Three into two: each output covers one and a half inputs.
        let out = area_plane(&[0.0, 3.0, 6.0], 3, 1, 2, 1);
        assert!((out[0] - 1.0).abs() < 1e-6 && (out[1] - 5.0).abs() < 1e-6, "{out:?}");
        // A uniform plane stays uniform; the size is kept when it is the same.
        assert!(area_plane(&[2.5; 35], 7, 5, 3, 2).iter().all(|v| (v - 2.5).abs() < 1e-5));
        assert_eq!(area_plane(&[1.0, 2.0, 3.0], 3, 1, 3, 1), [1.0, 2.0, 3.0]);
    }

    #[test]
    fn doubling_interpolates_between_centres_and_clamps_at_edges() {
        // Source centres at 0.5 and 1.5; output centres at 0.25, 0.75, 1.25, 1.75.
        assert_eq!(resize_plane(&[0.0, 4.0], 2, 1, 4, 1), [0.0, 1.0, 3.0, 4.0]);
        assert_eq!(resize_plane(&[2.0], 1, 1, 3, 2), [2.0; 6]);
        // Halving averages neighbouring pairs.
        assert_eq!(resize_plane(&[0.0, 2.0, 4.0, 6.0], 4, 1, 2, 1), [1.0, 5.0]);
    }
}
