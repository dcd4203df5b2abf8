//! Superpixel quality against a ground-truth segmentation (Neubert & Protzel 2012):
//! boundary recall and under-segmentation error, as used to check SLIC against
//! scikit-image's (`cargo xtask slic-reference`).

/// Pixels with a right or lower neighbour of another label.
fn boundaries(labels: &[u32], width: usize) -> Vec<bool> {
    (0..labels.len())
        .map(|i| {
            let (x, below) = (i % width, i + width);
            (x + 1 < width && labels[i + 1] != labels[i]) || (below < labels.len() && labels[below] != labels[i])
        })
        .collect()
}

/// The fraction of ground-truth boundary pixels with a superpixel boundary pixel within
/// `tolerance` pixels (Chebyshev); `None` when the truth has no boundary.
pub fn boundary_recall(superpixels: &[u32], truth: &[u32], width: usize, tolerance: usize) -> Option<f64> {
    let height = truth.len() / width.max(1);
    let (found, wanted) = (boundaries(superpixels, width), boundaries(truth, width));
    let total = wanted.iter().filter(|b| **b).count();
    if total == 0 {
        return None;
    }
    let t = tolerance as isize;
    let recalled = (0..truth.len())
        .filter(|&i| wanted[i])
        .filter(|&i| {
            let (x, y) = ((i % width) as isize, (i / width) as isize);
            (-t..=t).any(|dy| {
                (-t..=t).any(|dx| {
                    let (nx, ny) = (x + dx, y + dy);
                    nx >= 0
                        && ny >= 0
                        && (nx as usize) < width
                        && (ny as usize) < height
                        && found[ny as usize * width + nx as usize]
                })
            })
        })
        .count();
    Some(recalled as f64 / total as f64)
}

/// Neubert & Protzel's corrected under-segmentation error: for every ground-truth
/// segment G and superpixel S overlapping it, min(|S ∩ G|, |S \ G|), summed, over the
/// pixel count. 0 when every superpixel lies inside one segment.
pub fn undersegmentation_error(superpixels: &[u32], truth: &[u32]) -> f64 {
    use std::collections::HashMap;
    let mut size: HashMap<u32, usize> = HashMap::new();
    let mut overlap: HashMap<(u32, u32), usize> = HashMap::new();
    for (&s, &g) in superpixels.iter().zip(truth) {
        *size.entry(s).or_default() += 1;
        *overlap.entry((s, g)).or_default() += 1;
    }
    let leak: usize = overlap.iter().map(|(&(s, _), &inside)| inside.min(size[&s] - inside)).sum();
    leak as f64 / truth.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[rustfmt::skip]
    const TRUTH: [u32; 16] = [
        0, 0, 1, 1,
        0, 0, 1, 1,
        0, 0, 1, 1,
        0, 0, 1, 1,
    ];

    #[test]
    fn a_perfect_segmentation_scores_perfectly() {
        assert_eq!(boundary_recall(&TRUTH, &TRUTH, 4, 0), Some(1.0));
        assert_eq!(undersegmentation_error(&TRUTH, &TRUTH), 0.0);
        assert_eq!(boundary_recall(&[0; 16], &[0; 16], 4, 2), None, "no boundary to recall");
    }

    #[test]
    fn shifted_and_merged_superpixels_score_as_hand_computed() {
        #[rustfmt::skip]
        let shifted = [
            0, 1, 1, 1,
            0, 1, 1, 1,
            0, 1, 1, 1,
            0, 1, 1, 1,
        ];
        // The truth's boundary is column 1; the superpixels' is column 0: found only
        // with a tolerance of 1.
        assert_eq!(boundary_recall(&shifted, &TRUTH, 4, 0), Some(0.0));
        assert_eq!(boundary_recall(&shifted, &TRUTH, 4, 1), Some(1.0));
        // Superpixel 1 (12 px) holds 4 px of segment 0 and 8 of segment 1:
        // min(4, 8) + min(8, 4) = 8 leaked pixels of 16.
        assert_eq!(undersegmentation_error(&shifted, &TRUTH), 0.5);
        assert_eq!(undersegmentation_error(&[7; 16], &TRUTH), 1.0, "one superpixel over two halves");
    }
}
