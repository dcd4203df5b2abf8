//! Separable Gaussian smoothing of a row-major plane, edges clamped.
//!
//! Small σ use the exact sampled kernel; from σ > 2 three box passes of running sums
//! (variance-matched, Wells 1986) keep the cost independent of σ.

/// Smooths `plane` (`width`×`height`) with a Gaussian of standard deviation `sigma` px.
pub fn gaussian(plane: &[f32], width: usize, height: usize, sigma: f32) -> Vec<f32> {
    let mut out = vec![0.0; plane.len()];
    gaussian_into(plane, width, height, sigma, &mut out);
    out
}

/// [`gaussian`] into `out`, which holds as many values as `plane`: a caller that owns
/// the destination (a feature map's channel) saves a plane's allocation and copy.
///
/// # Panics
/// When `out` and `plane` differ in length.
pub fn gaussian_into(plane: &[f32], width: usize, height: usize, sigma: f32, out: &mut [f32]) {
    assert_eq!(out.len(), plane.len(), "gaussian_into: the output must hold the plane");
    if sigma <= 0.0 || width == 0 || height == 0 {
        out.copy_from_slice(plane);
        return;
    }
    let mut scratch = vec![0.0; plane.len()];
    if sigma <= 2.0 {
        let kernel = kernel(sigma);
        convolve_rows(plane, &mut scratch, width, height, &kernel);
        convolve_cols(&scratch, out, width, height, &kernel);
    } else {
        // Three boxes of width w have variance 3(w² − 1)/12 = σ².
        let radius = (((4.0 * sigma * sigma + 1.0).sqrt() - 1.0) / 2.0).round().max(1.0) as usize;
        box_rows(plane, &mut scratch, width, height, radius);
        box_cols(&scratch, out, width, height, radius);
        for _ in 1..3 {
            box_rows(out, &mut scratch, width, height, radius);
            box_cols(&scratch, out, width, height, radius);
        }
    }
}

fn kernel(sigma: f32) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-radius..=radius).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

fn convolve_rows(src: &[f32], dst: &mut [f32], width: usize, height: usize, kernel: &[f32]) {
    let radius = kernel.len() / 2;
    // Each row is copied once into a clamp-padded buffer, then the taps accumulate
    // whole rows at a time (as in `convolve_cols`), which vectorises.
    let mut padded = vec![0.0f32; width + 2 * radius];
    for y in 0..height {
        let row = &src[y * width..(y + 1) * width];
        padded[..radius].fill(row[0]);
        padded[radius..radius + width].copy_from_slice(row);
        padded[radius + width..].fill(row[width - 1]);
        let out = &mut dst[y * width..(y + 1) * width];
        out.fill(0.0);
        for (k, &w) in kernel.iter().enumerate() {
            for (o, &v) in out.iter_mut().zip(&padded[k..k + width]) {
                *o += w * v;
            }
        }
    }
}

fn convolve_cols(src: &[f32], dst: &mut [f32], width: usize, height: usize, kernel: &[f32]) {
    let radius = (kernel.len() / 2) as isize;
    let last = height as isize - 1;
    for y in 0..height {
        let out = &mut dst[y * width..(y + 1) * width];
        out.iter_mut().for_each(|v| *v = 0.0);
        for (k, &w) in kernel.iter().enumerate() {
            let yi = (y as isize + k as isize - radius).clamp(0, last) as usize;
            let row = &src[yi * width..(yi + 1) * width];
            for (o, &v) in out.iter_mut().zip(row) {
                *o += w * v;
            }
        }
    }
}

fn box_rows(src: &[f32], dst: &mut [f32], width: usize, height: usize, radius: usize) {
    let norm = 1.0 / (2 * radius + 1) as f32;
    let mut padded = vec![0.0f32; width + 2 * radius + 1];
    for y in 0..height {
        let row = &src[y * width..(y + 1) * width];
        // Clamp-padded once, so the running sum needs no bounds logic per pixel.
        padded[..radius].fill(row[0]);
        padded[radius..radius + width].copy_from_slice(row);
        padded[radius + width..].fill(row[width - 1]);
        let out = &mut dst[y * width..(y + 1) * width];
        let mut acc: f32 = padded[..=2 * radius].iter().sum();
        for (x, o) in out.iter_mut().enumerate() {
            *o = acc * norm;
            acc += padded[x + 2 * radius + 1] - padded[x];
        }
    }
}

fn box_cols(src: &[f32], dst: &mut [f32], width: usize, height: usize, radius: usize) {
    let norm = 1.0 / (2 * radius + 1) as f32;
    let last = height as isize - 1;
    let row = |i: isize| {
        let y = i.clamp(0, last) as usize;
        &src[y * width..(y + 1) * width]
    };
    let mut acc = vec![0.0f32; width];
    for i in -(radius as isize)..=radius as isize {
        for (a, &v) in acc.iter_mut().zip(row(i)) {
            *a += v;
        }
    }
    for y in 0..height {
        let out = &mut dst[y * width..(y + 1) * width];
        for (o, &a) in out.iter_mut().zip(&acc) {
            *o = a * norm;
        }
        let (add, sub) = (row(y as isize + radius as isize + 1), row(y as isize - radius as isize));
        for ((a, &p), &m) in acc.iter_mut().zip(add).zip(sub) {
            *a += p - m;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic non-trivial plane.
    fn plane(width: usize, height: usize) -> Vec<f32> {
        (0..width * height).map(|i| ((i * 7919) % 101) as f32 / 10.0).collect()
    }

    #[test]
    fn the_sampled_kernel_matches_a_direct_clamped_convolution() {
        let (w, h, sigma) = (23, 17, 1.5);
        let src = plane(w, h);
        let k = kernel(sigma);
        let r = (k.len() / 2) as isize;
        let at =
            |x: isize, y: isize| src[(y.clamp(0, h as isize - 1) as usize) * w + x.clamp(0, w as isize - 1) as usize];
        let fast = gaussian(&src, w, h, sigma);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut direct = 0.0;
                for (j, wy) in k.iter().enumerate() {
                    for (i, wx) in k.iter().enumerate() {
                        direct += wy * wx * at(x + i as isize - r, y + j as isize - r);
                    }
                }
                let got = fast[y as usize * w + x as usize];
                assert!((got - direct).abs() < 1e-4, "({x}, {y}): {got} vs {direct}");
            }
        }
    }

    #[test]
    fn box_passes_match_a_direct_clamped_box() {
        let (w, h, radius) = (19, 13, 3);
        let src = plane(w, h);
        let mut rows = vec![0.0; w * h];
        box_rows(&src, &mut rows, w, h, radius);
        let mut both = vec![0.0; w * h];
        box_cols(&rows, &mut both, w, h, radius);
        let r = radius as isize;
        let at =
            |x: isize, y: isize| src[(y.clamp(0, h as isize - 1) as usize) * w + x.clamp(0, w as isize - 1) as usize];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let direct: f32 =
                    (-r..=r).flat_map(|j| (-r..=r).map(move |i| (i, j))).map(|(i, j)| at(x + i, y + j)).sum::<f32>()
                        / ((2 * r + 1) * (2 * r + 1)) as f32;
                let got = both[y as usize * w + x as usize];
                assert!((got - direct).abs() < 1e-3, "({x}, {y}): {got} vs {direct}");
            }
        }
    }

    #[test]
    fn preserves_constants_and_mass() {
        for sigma in [0.8, 1.5, 4.0, 9.0] {
            let flat = gaussian(&[3.0; 40 * 30], 40, 30, sigma);
            assert!(flat.iter().all(|v| (v - 3.0).abs() < 1e-4), "σ {sigma}");
            // An impulse far from the edges keeps its mass and spreads by about σ.
            let mut impulse = vec![0.0; 101 * 101];
            impulse[50 * 101 + 50] = 1.0;
            let blurred = gaussian(&impulse, 101, 101, sigma);
            let mass: f32 = blurred.iter().sum();
            assert!((mass - 1.0).abs() < 1e-3, "σ {sigma}: mass {mass}");
            let var_x: f32 = blurred.iter().enumerate().map(|(i, v)| v * ((i % 101) as f32 - 50.0).powi(2)).sum();
            assert!((var_x.sqrt() - sigma).abs() / sigma < 0.2, "σ {sigma}: measured {}", var_x.sqrt());
        }
    }
}
