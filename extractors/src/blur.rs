//! Separable Gaussian smoothing of a row-major plane, edges clamped.
//!
//! Small σ use the exact sampled kernel; from σ > 2 three box passes of running sums
//! (variance-matched, Wells 1986) keep the cost independent of σ.

/// Smooths `plane` (`width`×`height`) with a Gaussian of standard deviation `sigma` px.
pub fn gaussian(plane: &[f32], width: usize, height: usize, sigma: f32) -> Vec<f32> {
    let mut out = plane.to_vec();
    if sigma <= 0.0 || width == 0 || height == 0 {
        return out;
    }
    let mut scratch = vec![0.0; plane.len()];
    if sigma <= 2.0 {
        let kernel = kernel(sigma);
        convolve_rows(&out, &mut scratch, width, height, &kernel);
        convolve_cols(&scratch, &mut out, width, height, &kernel);
    } else {
        // Three boxes of width w have variance 3(w² − 1)/12 = σ².
        let radius = (((4.0 * sigma * sigma + 1.0).sqrt() - 1.0) / 2.0).round().max(1.0) as usize;
        for _ in 0..3 {
            box_rows(&out, &mut scratch, width, height, radius);
            box_cols(&scratch, &mut out, width, height, radius);
        }
    }
    out
}

fn kernel(sigma: f32) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-radius..=radius).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

fn convolve_rows(src: &[f32], dst: &mut [f32], width: usize, height: usize, kernel: &[f32]) {
    let radius = (kernel.len() / 2) as isize;
    let last = width as isize - 1;
    for y in 0..height {
        let row = &src[y * width..(y + 1) * width];
        let out = &mut dst[y * width..(y + 1) * width];
        for (x, o) in out.iter_mut().enumerate() {
            let (start, end) = (x as isize - radius, x as isize + radius);
            *o = if start >= 0 && end <= last {
                // Interior: no clamping, so the taps vectorise.
                let taps = &row[start as usize..=end as usize];
                taps.iter().zip(kernel).map(|(v, w)| v * w).sum()
            } else {
                let mut acc = 0.0;
                for (k, &w) in kernel.iter().enumerate() {
                    let xi = (x as isize + k as isize - radius).clamp(0, last) as usize;
                    acc += w * row[xi];
                }
                acc
            };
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
    let last = width - 1;
    for y in 0..height {
        let row = &src[y * width..(y + 1) * width];
        let out = &mut dst[y * width..(y + 1) * width];
        let at = |i: isize| row[i.clamp(0, last as isize) as usize];
        let mut acc: f32 = (-(radius as isize)..=radius as isize).map(at).sum();
        for (x, o) in out.iter_mut().enumerate() {
            *o = acc * norm;
            let x = x as isize;
            acc += at(x + radius as isize + 1) - at(x - radius as isize);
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
