//! Bilinear resampling with half-pixel centres (OpenCV's `INTER_LINEAR`, PyTorch's
//! `align_corners = False`), the convention networks are exported with.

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubling_interpolates_between_centres_and_clamps_at_edges() {
        // Source centres at 0.5 and 1.5; output centres at 0.25, 0.75, 1.25, 1.75.
        assert_eq!(resize_plane(&[0.0, 4.0], 2, 1, 4, 1), [0.0, 1.0, 3.0, 4.0]);
        assert_eq!(resize_plane(&[2.0], 1, 1, 3, 2), [2.0; 6]);
        // Halving averages neighbouring pairs.
        assert_eq!(resize_plane(&[0.0, 2.0, 4.0, 6.0], 4, 1, 2, 1), [1.0, 5.0]);
    }
}
