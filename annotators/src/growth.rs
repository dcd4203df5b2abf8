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

/// Each segment's size, selected pixels and mean descriptor over one segmentation, and
/// the channels' weights in the distance between means (channel 0, lightness, weighted
/// by `lightness_weight`).
struct SegmentMeans {
    channels: usize,
    size: Vec<usize>,
    inside: Vec<usize>,
    mean: Vec<f64>,
    weights: Vec<f64>,
}

impl SegmentMeans {
    /// `None` when the labels, the selection and the planes disagree in size, or a label
    /// is not below `count`.
    fn new(
        selected: &[bool],
        labels: &[u32],
        count: usize,
        values: &PixelFeatures<'_>,
        lightness_weight: f32,
    ) -> Option<Self> {
        let (w, h, c) = (values.width, values.height, values.channels());
        let sizes_agree = labels.len() == w * h && selected.len() == w * h;
        if !sizes_agree || values.planes.iter().any(|(p, _)| p.len() != w * h) {
            return None;
        }
        let mut size = vec![0usize; count];
        let mut inside = vec![0usize; count];
        for (&label, &selected) in labels.iter().zip(selected) {
            let label = label as usize;
            if label >= count {
                return None;
            }
            size[label] += 1;
            inside[label] += usize::from(selected);
        }
        let mut sum = vec![0.0f64; count * c];
        // Eight channels at a time: eight independent sums hide the addition's latency,
        // which one channel at a time would chain. Each sum still adds its pixels in scan
        // order, so the means are the same bits.
        let mut first = 0;
        for block in values.planes.chunks(8) {
            if let Ok(block) = <&[_; 8]>::try_from(block) {
                add_channels(&mut sum, c, first, labels, block);
            } else {
                for (k, plane) in block.iter().enumerate() {
                    add_channels(&mut sum, c, first + k, labels, &[*plane]);
                }
            }
            first += block.len();
        }
        let weights = (0..c).map(|channel| if channel == 0 { f64::from(lightness_weight) } else { 1.0 }).collect();
        let mean = (0..count * c).map(|i| sum[i] / size[i / c].max(1) as f64).collect();
        Some(Self { channels: c, size, inside, mean, weights })
    }

    fn descriptor(&self, label: usize) -> &[f64] {
        &self.mean[label * self.channels..(label + 1) * self.channels]
    }

    /// Whether `label`'s mean lies within `limit` (a squared distance) of one of `of`'s.
    fn near_any(&self, label: usize, of: &[usize], limit: f64) -> bool {
        of.iter().any(|&s| {
            let d: f64 = (self.descriptor(label).iter().zip(self.descriptor(s)).zip(&self.weights))
                .map(|((a, b), weight)| weight * weight * (a - b) * (a - b))
                .sum();
            d <= limit
        })
    }

    /// The segments most of whose pixels are selected.
    fn mostly_selected(&self) -> Vec<usize> {
        (0..self.size.len()).filter(|&l| self.size[l] > 0 && 2 * self.inside[l] > self.size[l]).collect()
    }
}

/// Adds `planes` (each a plane and its weight) into the sums of channels `first..first + N`
/// of each pixel's label, `channels` sums per label. A run of pixels with one label (the
/// rows of a segment) adds into registers and stores once at its end.
fn add_channels<const N: usize>(
    sum: &mut [f64],
    channels: usize,
    first: usize,
    labels: &[u32],
    planes: &[(&[f32], f32); N],
) {
    let n = labels.len();
    let planes: [(&[f32], f32); N] = std::array::from_fn(|k| (&planes[k].0[..n], planes[k].1));
    let Some(&start) = labels.first() else { return };
    let at = |label: u32| label as usize * channels + first;
    let mut current = start;
    let mut run: [f64; N] = std::array::from_fn(|k| sum[at(current) + k]);
    for (pixel, &label) in labels.iter().enumerate() {
        if label != current {
            sum[at(current)..at(current) + N].copy_from_slice(&run);
            current = label;
            run = std::array::from_fn(|k| sum[at(current) + k]);
        }
        for (s, (plane, weight)) in run.iter_mut().zip(&planes) {
            *s += f64::from(plane[pixel] * weight);
        }
    }
    sum[at(current)..at(current) + N].copy_from_slice(&run);
}

/// Grows `selected` (one flag per pixel) over the segments of `labels` (`count` labels):
/// a segment counts as selected when most of its pixels are; an unselected segment that
/// shares a border with the selected or grown ones and whose mean descriptor lies within
/// `growth.distance` of a selected segment's mean is added, and growth goes on from it.
/// Distances are measured to the segments the prompts selected, never to grown ones, so
/// a chain of small steps cannot drift to another material. Returns the pixels added.
pub fn grow(selected: &mut [bool], labels: &[u32], count: usize, values: &PixelFeatures<'_>, growth: Growth) -> usize {
    let (w, h) = (values.width, values.height);
    if growth.distance <= 0.0 || count == 0 {
        return 0;
    }
    let Some(segments) = SegmentMeans::new(selected, labels, count, values, growth.lightness_weight) else {
        return 0;
    };
    let sources = segments.mostly_selected();
    if sources.is_empty() {
        return 0;
    }
    let limit = f64::from(growth.distance).powi(2);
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
                if segments.near_any(next, &sources, limit) {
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

/// Prunes `selected` to the prompted material: the selected pixels of a segment of
/// `labels` that holds none of the `prompted` pixels are cleared when its mean
/// descriptor lies further than `pruning.distance` from every prompted segment's (the
/// distance and lightness weight of [`grow`]). FastSAM's rule writes a coarse candidate
/// holding a footprint whole, and on textured ground it may span the walked path and
/// the cobbles beside it; its finest segments keep the border the segmentation found and
/// drop what does not look walked. Returns the pixels cleared; a distance of 0 turns
/// pruning off.
pub fn prune(
    selected: &mut [bool],
    labels: &[u32],
    count: usize,
    values: &PixelFeatures<'_>,
    prompted: &[usize],
    pruning: Growth,
) -> usize {
    if pruning.distance <= 0.0 || count == 0 {
        return 0;
    }
    let Some(segments) = SegmentMeans::new(selected, labels, count, values, pruning.lightness_weight) else {
        return 0;
    };
    let mut holds_prompt = vec![false; count];
    for &pixel in prompted.iter().filter(|&&p| p < labels.len()) {
        holds_prompt[labels[pixel] as usize] = true;
    }
    let sources: Vec<usize> = (0..count).filter(|&l| holds_prompt[l]).collect();
    if sources.is_empty() {
        return 0;
    }
    let limit = f64::from(pruning.distance).powi(2);
    let cleared: Vec<bool> = (0..count).map(|l| !holds_prompt[l] && !segments.near_any(l, &sources, limit)).collect();
    let mut removed = 0;
    for (pixel, &label) in labels.iter().enumerate() {
        if selected[pixel] && cleared[label as usize] {
            selected[pixel] = false;
            removed += 1;
        }
    }
    removed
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

    #[test]
    fn pruning_clears_selected_segments_unlike_every_prompted_one() {
        let (labels, values) = strip(&[0.50, 0.55, 0.9, 0.2]);
        let view = PixelFeatures { width: 4, height: 1, planes: vec![(&values, 1.0)] };
        let pruning = Growth { distance: 0.1, lightness_weight: 1.0 };
        // All selected, the prompt in segment 0: 1 looks like it, 2 and 3 do not.
        let mut selected = [true; 4];
        assert_eq!(prune(&mut selected, &labels, 4, &view, &[0], pruning), 2);
        assert_eq!(selected, [true, true, false, false]);
        // A segment holding a prompt stays whatever it looks like; unselected ones stay out.
        let mut selected = [true, false, true, true];
        assert_eq!(prune(&mut selected, &labels, 4, &view, &[0, 2], pruning), 1);
        assert_eq!(selected, [true, false, true, false]);
        // Off at distance 0, and without a prompt on the image there is nothing to compare to.
        let mut selected = [true; 4];
        assert_eq!(prune(&mut selected, &labels, 4, &view, &[0], Growth { distance: 0.0, ..pruning }), 0);
        assert_eq!(prune(&mut selected, &labels, 4, &view, &[7], pruning), 0);
        assert_eq!(selected, [true; 4]);
    }

    #[test]
    fn labels_that_disagree_with_the_image_change_nothing() {
        let (labels, values) = strip(&[0.5, 0.9]);
        let view = PixelFeatures { width: 2, height: 1, planes: vec![(&values, 1.0)] };
        let rule = Growth { distance: 0.1, lightness_weight: 1.0 };
        let mut selected = [true, true];
        // Label 1 is out of range for a count of 1.
        assert_eq!(prune(&mut selected, &labels, 1, &view, &[0], rule), 0);
        assert_eq!(grow(&mut selected, &labels[..1], 1, &view, rule), 0);
        assert_eq!(selected, [true, true]);
    }

    #[test]
    fn segment_means_are_the_scan_order_sums_bit_for_bit() {
        // 25 channels: three blocks of eight and one left over, as the annotator's 3 + 22.
        let (w, h, c, count) = (13usize, 7usize, 25usize, 5usize);
        // Runs of four pixels, each label met again further on.
        let labels: Vec<u32> = (0..w * h).map(|i| (((i / 4) * 7 + i / w) % count) as u32).collect();
        let planes: Vec<Vec<f32>> =
            (0..c).map(|k| (0..w * h).map(|i| ((i * 31 + k * 17) % 101) as f32 / 37.0 - 1.3).collect()).collect();
        let view = PixelFeatures {
            width: w,
            height: h,
            planes: planes.iter().enumerate().map(|(k, p)| (p.as_slice(), 0.1 + k as f32 / 9.0)).collect(),
        };
        let selected: Vec<bool> = (0..w * h).map(|i| i % 3 == 0).collect();
        let means = SegmentMeans::new(&selected, &labels, count, &view, 0.5).unwrap();
        for label in 0..count {
            let pixels: Vec<usize> = (0..w * h).filter(|&i| labels[i] as usize == label).collect();
            assert_eq!(means.size[label], pixels.len());
            assert_eq!(means.inside[label], pixels.iter().filter(|&&i| selected[i]).count());
            for (k, &(plane, weight)) in view.planes.iter().enumerate() {
                let mut sum = 0.0f64;
                for &i in &pixels {
                    sum += f64::from(plane[i] * weight);
                }
                let expected = sum / pixels.len() as f64;
                assert_eq!(means.descriptor(label)[k].to_bits(), expected.to_bits(), "label {label}, channel {k}");
            }
        }
    }
}
