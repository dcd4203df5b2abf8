//! Growing a prompted mask across segment borders by similarity (issue 17's rule for
//! ground made of several materials). FastSAM's point prompt (Sec. III-B) keeps only
//! the segments the footprints touch, so the tiles, the shadowed lawn or the far rug the
//! robot did not step on in this frame become "not traversable" although the same
//! material is traversable one tile away: the learner then sees one appearance with
//! both labels. Growth adds an unselected segment that borders the mask and looks like
//! a segment the prompts selected, repeatedly, so a material spreads over its own
//! connected extent and no further.

use std::collections::VecDeque;

use crate::felzenszwalb::PixelFeatures;

/// The growth rule's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Growth {
    /// Largest descriptor distance from a selected segment at which a bordering segment
    /// is added; 0 turns growth off.
    pub distance: f32,
    /// Weight of the lightness channel (channel 0) in the distance; below 1 lets a
    /// shadow, which changes lightness more than hue, grow into the lit ground.
    pub lightness_weight: f32,
}

/// Grows `selected` (one flag per pixel) over the segments of `labels` (`count` labels):
/// a segment counts as selected when most of its pixels are; an unselected segment that
/// shares a border with the selected or grown ones and whose mean descriptor lies within
/// `growth.distance` of a selected segment's mean is added, and growth goes on from it.
/// Distances are measured to the segments the prompts selected, never to grown ones, so
/// a chain of small steps cannot drift to another material. Returns the pixels added.
pub fn grow(selected: &mut [bool], labels: &[u32], count: usize, values: &PixelFeatures<'_>, growth: Growth) -> usize {
    let (w, h, c) = (values.width, values.height, values.channels());
    let sizes_agree = labels.len() == w * h && selected.len() == w * h;
    if growth.distance <= 0.0 || count == 0 || !sizes_agree || values.planes.iter().any(|(p, _)| p.len() != w * h) {
        return 0;
    }
    let mut size = vec![0usize; count];
    let mut inside = vec![0usize; count];
    let mut sum = vec![0.0f64; count * c];
    // Pixel by pixel, all channels at once: neighbours share a label, and one channel
    // at a time would chain every addition on the one sum before it.
    for (pixel, &label) in labels.iter().enumerate() {
        let label = label as usize;
        size[label] += 1;
        inside[label] += usize::from(selected[pixel]);
        for (s, &(plane, weight)) in sum[label * c..(label + 1) * c].iter_mut().zip(&values.planes) {
            *s += f64::from(plane[pixel] * weight);
        }
    }
    let weights: Vec<f64> =
        (0..c).map(|channel| if channel == 0 { f64::from(growth.lightness_weight) } else { 1.0 }).collect();
    let mean: Vec<f64> = (0..count * c).map(|i| sum[i] / size[i / c].max(1) as f64).collect();
    let descriptor = |label: usize| &mean[label * c..(label + 1) * c];
    let sources: Vec<usize> = (0..count).filter(|&l| size[l] > 0 && 2 * inside[l] > size[l]).collect();
    if sources.is_empty() {
        return 0;
    }
    let limit = f64::from(growth.distance).powi(2);
    let near_a_source = |label: usize| {
        sources.iter().any(|&s| {
            let d: f64 = descriptor(label)
                .iter()
                .zip(descriptor(s))
                .zip(&weights)
                .map(|((a, b), weight)| weight * weight * (a - b) * (a - b))
                .sum();
            d <= limit
        })
    };
    let neighbours = adjacency(labels, w, h, count);
    let mut member = vec![false; count];
    let mut queue = VecDeque::new();
    for &s in &sources {
        member[s] = true;
        queue.push_back(s);
    }
    let mut grown = vec![false; count];
    while let Some(label) = queue.pop_front() {
        for &next in &neighbours[label] {
            if !member[next] {
                // Decided once: a segment too far from every source stays out.
                member[next] = true;
                if near_a_source(next) {
                    grown[next] = true;
                    queue.push_back(next);
                }
            }
        }
    }
    let mut added = 0;
    for (pixel, &label) in labels.iter().enumerate() {
        if grown[label as usize] && !selected[pixel] {
            selected[pixel] = true;
            added += 1;
        }
    }
    added
}

/// The labels that share a 4-neighbour border with each label, sorted.
fn adjacency(labels: &[u32], w: usize, h: usize, count: usize) -> Vec<Vec<usize>> {
    let mut neighbours = vec![Vec::new(); count];
    let mut link = |a: u32, b: u32| {
        if a != b {
            neighbours[a as usize].push(b as usize);
            neighbours[b as usize].push(a as usize);
        }
    };
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if x + 1 < w {
                link(labels[i], labels[i + 1]);
            }
            if y + 1 < h {
                link(labels[i], labels[i + w]);
            }
        }
    }
    for list in &mut neighbours {
        list.sort_unstable();
        list.dedup();
    }
    neighbours
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4×1 strip of four one-pixel segments with values `v`, one channel.
    fn strip(v: &[f32]) -> (Vec<u32>, Vec<f32>) {
        ((0..v.len() as u32).collect(), v.to_vec())
    }

    fn run(selected: &mut [bool], values: &[f32], growth: Growth) -> usize {
        let (labels, values) = strip(values);
        let view = PixelFeatures { width: values.len(), height: 1, planes: vec![(&values, 1.0)] };
        grow(selected, &labels, labels.len(), &view, growth)
    }

    #[test]
    fn a_similar_bordering_segment_is_added_and_growth_goes_on_from_it() {
        let growth = Growth { distance: 0.1, lightness_weight: 1.0 };
        // 0 is selected; 1 and 2 look like it, 3 does not.
        let mut selected = [true, false, false, false];
        assert_eq!(run(&mut selected, &[0.50, 0.55, 0.45, 0.9], growth), 2);
        assert_eq!(selected, [true, true, true, false]);
    }

    #[test]
    fn a_lookalike_that_does_not_border_the_mask_stays_out() {
        let growth = Growth { distance: 0.1, lightness_weight: 1.0 };
        let mut selected = [true, false, false, false];
        assert_eq!(run(&mut selected, &[0.5, 0.9, 0.5, 0.5], growth), 0, "segment 1 separates them");
        assert_eq!(selected, [true, false, false, false]);
    }

    #[test]
    fn distances_are_to_the_selected_segments_so_chains_do_not_drift() {
        let growth = Growth { distance: 0.1, lightness_weight: 1.0 };
        // Each step is 0.08, but 0.66 is 0.16 from the selected 0.5.
        let mut selected = [true, false, false, false];
        assert_eq!(run(&mut selected, &[0.50, 0.58, 0.66, 0.74], growth), 1);
        assert_eq!(selected, [true, true, false, false]);
    }

    #[test]
    fn lightness_weight_lets_a_shadow_in_and_zero_distance_turns_growth_off() {
        // Channel 0 is lightness: the shadowed segment is 0.3 darker, same colour otherwise.
        let labels = vec![0u32, 1];
        let (lightness, colour) = ([0.6f32, 0.3], [0.2f32, 0.2]);
        let view = PixelFeatures { width: 2, height: 1, planes: vec![(&lightness, 1.0), (&colour, 1.0)] };
        let mut selected = [true, false];
        assert_eq!(grow(&mut selected, &labels, 2, &view, Growth { distance: 0.1, lightness_weight: 1.0 }), 0);
        assert_eq!(grow(&mut selected, &labels, 2, &view, Growth { distance: 0.1, lightness_weight: 0.25 }), 1);
        let mut selected = [true, false];
        assert_eq!(grow(&mut selected, &labels, 2, &view, Growth { distance: 0.0, lightness_weight: 0.25 }), 0);
    }
}
