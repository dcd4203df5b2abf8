//! sRGB (8-bit, D65) to CIELAB.

use imost_core::RgbImage;

/// L* in [0, 100], a* and b* roughly in [−110, 110], as three row-major planes.
pub fn rgb_to_lab(image: &RgbImage) -> [Vec<f32>; 3] {
    let linear: Vec<f32> = (0..256u16).map(|v| srgb_to_linear(f32::from(v) / 255.0)).collect();
    let n = (image.width() * image.height()) as usize;
    let (mut l, mut a, mut b) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for (i, pixel) in image.pixels().enumerate() {
        let [r, g, bl] = pixel.0.map(|v| linear[usize::from(v)]);
        // sRGB → XYZ (D65), normalised by the white point.
        let x = (0.412_456_4 * r + 0.357_576_1 * g + 0.180_437_5 * bl) / 0.950_47;
        let y = 0.212_672_9 * r + 0.715_152_2 * g + 0.072_175 * bl;
        let z = (0.019_333_9 * r + 0.119_192 * g + 0.950_304_1 * bl) / 1.088_83;
        let (fx, fy, fz) = (lab_f(x), lab_f(y), lab_f(z));
        l[i] = 116.0 * fy - 16.0;
        a[i] = 500.0 * (fx - fy);
        b[i] = 200.0 * (fy - fz);
    }
    [l, a, b]
}

fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.040_45 { v / 12.92 } else { ((v + 0.055) / 1.055).powf(2.4) }
}

fn lab_f(t: f32) -> f32 {
    const DELTA: f32 = 6.0 / 29.0;
    if t > DELTA * DELTA * DELTA { t.cbrt() } else { t / (3.0 * DELTA * DELTA) + 4.0 / 29.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab_of(rgb: [u8; 3]) -> [f32; 3] {
        let image = RgbImage::from_pixel(1, 1, image_rgb(rgb));
        let [l, a, b] = rgb_to_lab(&image);
        [l[0], a[0], b[0]]
    }

    fn image_rgb(rgb: [u8; 3]) -> imost_core::image::Rgb<u8> {
        imost_core::image::Rgb(rgb)
    }

    #[test]
    fn reference_colours() {
        // Reference values from the CIE formulas (e.g. Bruce Lindbloom's calculator).
        let white = lab_of([255, 255, 255]);
        assert!((white[0] - 100.0).abs() < 0.01 && white[1].abs() < 0.01 && white[2].abs() < 0.01, "{white:?}");
        let black = lab_of([0, 0, 0]);
        assert!(black.iter().all(|v| v.abs() < 1e-3), "{black:?}");
        let red = lab_of([255, 0, 0]);
        let expected = [53.24, 80.09, 67.20];
        for (got, want) in red.iter().zip(expected) {
            assert!((got - want).abs() < 0.05, "red {red:?}");
        }
    }
}
