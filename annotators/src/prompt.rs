//! FastSAM's point prompt (REFERENCE.md, from FastSAM's public code), exactly: all
//! candidate masks sorted by area, largest first; starting from an empty mask, each
//! candidate holding a prompt point is written with that point's label (1 for a
//! positive point, 0 for a negative one, the points taken in order so the last one
//! inside a candidate decides); the answer is the final 1s. Smaller masks therefore
//! override larger ones. Shared by the FastSAM annotator and the embedded segmenter.

use imost_core::footprint::PromptPoint;
use imost_core::{FootprintPrompts, Label, Mask, Result};

/// Candidate masks over a `width`×`height` image, each a list of pixel indices (y·w + x).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Candidates {
    pub width: usize,
    pub height: usize,
    pub masks: Vec<Vec<u32>>,
}

impl Candidates {
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, masks: Vec::new() }
    }

    /// Adds every segment of a label map (one label per pixel, labels 0..count) as a candidate.
    pub fn push_segmentation(&mut self, labels: &[u32], count: usize) {
        let start = self.masks.len();
        self.masks.extend((0..count).map(|_| Vec::new()));
        for (pixel, &label) in labels.iter().enumerate() {
            self.masks[start + label as usize].push(pixel as u32);
        }
        // A label map may skip labels; empty candidates hold no point and change nothing.
        let mut index = start;
        while index < self.masks.len() {
            if self.masks[index].is_empty() {
                self.masks.swap_remove(index);
            } else {
                index += 1;
            }
        }
    }
}

/// How pixels outside the selected masks are labelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outside {
    NotTraversable,
    Unknown,
}

impl Outside {
    /// The mask of a selection: traversable where selected, this label elsewhere.
    pub fn mask(self, width: usize, height: usize, selected: &[bool]) -> Result<Mask> {
        let outside = match self {
            Self::NotTraversable => Label::NotTraversable,
            Self::Unknown => Label::Unknown,
        };
        Mask::new(width, height, selected.iter().map(|&s| if s { Label::Traversable } else { outside }).collect())
    }
}

/// The prompt points of one frame: optional negatives on a grid over the top
/// `negative_top_fraction` of the image (sky, walls) first, then the projected foot
/// centres, then `swath_prompts` positives taken evenly from the footprint swath.
pub fn prompt_points(
    prompts: &FootprintPrompts,
    width: usize,
    height: usize,
    negative_top_fraction: f64,
    swath_prompts: usize,
) -> Vec<PromptPoint> {
    let rows = (height as f64 * negative_top_fraction).floor() as usize;
    let step = (width / 8).max(1);
    let mut points: Vec<PromptPoint> = (0..rows.min(height))
        .step_by(step)
        .flat_map(|y| (step / 2..width).step_by(step).map(move |x| (x, y)))
        .map(|(x, y)| PromptPoint { x: x as f64 + 0.5, y: y as f64 + 0.5, positive: false })
        .collect();
    points.extend(prompts.points.iter().copied());
    if swath_prompts > 0 && (prompts.swath.width(), prompts.swath.height()) == (width, height) {
        let swath: Vec<usize> = (prompts.swath.labels().iter().enumerate())
            .filter(|(_, l)| **l == Label::Traversable)
            .map(|(i, _)| i)
            .collect();
        let stride = swath.len().div_ceil(swath_prompts).max(1);
        points.extend(swath.iter().skip(stride / 2).step_by(stride).map(|&i| PromptPoint {
            x: (i % width) as f64 + 0.5,
            y: (i / width) as f64 + 0.5,
            positive: true,
        }));
    }
    points
}

/// Whether a frame has any positive prompt at all (without one, an annotator has no opinion).
pub fn has_positive(prompts: &FootprintPrompts) -> bool {
    prompts.points.iter().any(|p| p.positive) || prompts.swath.count(Label::Traversable) > 0
}

/// The pixel index of a prompt point, if it lies on the image.
pub fn pixel_of(point: &PromptPoint, width: usize, height: usize) -> Option<usize> {
    let (x, y) = (point.x.floor(), point.y.floor());
    (x >= 0.0 && y >= 0.0 && (x as usize) < width && (y as usize) < height).then(|| y as usize * width + x as usize)
}

/// FastSAM's point-prompt selection over `candidates`; `true` where the result is 1.
pub fn select(candidates: &Candidates, points: &[PromptPoint]) -> Vec<bool> {
    let (w, h) = (candidates.width, candidates.height);
    let mut result = vec![false; w * h];
    let located: Vec<(usize, bool)> =
        points.iter().filter_map(|p| pixel_of(p, w, h).map(|pixel| (pixel, p.positive))).collect();
    if located.is_empty() {
        return result;
    }
    let mut order: Vec<usize> = (0..candidates.masks.len()).collect();
    // Largest first; equal areas keep their given order (a stable sort, as FastSAM's).
    order.sort_by_key(|&i| std::cmp::Reverse(candidates.masks[i].len()));
    let mut member = vec![false; w * h];
    for i in order {
        let mask = &candidates.masks[i];
        for &pixel in mask {
            member[pixel as usize] = true;
        }
        if let Some(&(_, positive)) = located.iter().rev().find(|(pixel, _)| member[*pixel]) {
            for &pixel in mask {
                result[pixel as usize] = positive;
            }
        }
        for &pixel in mask {
            member[pixel as usize] = false;
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f64, y: f64, positive: bool) -> PromptPoint {
        PromptPoint { x, y, positive }
    }

    /// A 4×1 image: a big candidate over all pixels, a small one over pixels 2..4.
    fn nested() -> Candidates {
        Candidates { width: 4, height: 1, masks: vec![vec![2, 3], vec![0, 1, 2, 3]] }
    }

    #[test]
    fn positive_points_select_the_union_of_their_masks() {
        assert_eq!(select(&nested(), &[point(0.5, 0.5, true)]), vec![true; 4]);
        // A point in the small mask also lies in the big one: both are written with 1.
        assert_eq!(select(&nested(), &[point(2.5, 0.5, true)]), vec![true; 4]);
        assert_eq!(select(&nested(), &[]), vec![false; 4]);
        assert_eq!(select(&nested(), &[point(9.0, 0.0, true)]), vec![false; 4], "off-image points are ignored");
    }

    #[test]
    fn smaller_masks_override_larger_ones() {
        // The big mask holds both points and the last one inside it decides: the
        // positive, so it is written with 1; the small mask, written after, holds only
        // the negative and clears its pixels.
        let result = select(&nested(), &[point(3.5, 0.5, false), point(0.5, 0.5, true)]);
        assert_eq!(result, vec![true, true, false, false]);
        // With the points the other way round the negative decides the big mask too.
        let result = select(&nested(), &[point(0.5, 0.5, true), point(3.5, 0.5, false)]);
        assert_eq!(result, vec![false; 4]);
    }

    #[test]
    fn segmentations_become_candidates() {
        let mut candidates = Candidates::new(3, 1);
        candidates.push_segmentation(&[0, 0, 2], 3);
        assert_eq!(candidates.masks, vec![vec![0, 1], vec![2]]);
    }
}
