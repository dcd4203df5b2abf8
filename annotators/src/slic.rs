//! `slic`: SLIC superpixels (Achanta et al. 2012), the labeler WVN uses and the paper
//! compares against (Sec. III-B, Table II). A superpixel is traversable when the
//! projected footprint covers it.
//!
//! The clustering follows scikit-image's `slic` (the reference `cargo xtask
//! slic-reference` measures against): CIELAB colour, centres on a regular grid of step
//! S = round(√(pixels / n)) starting at ⌊√(pixels / n) / 2⌋, distance
//! `|Δlab|² / m² + |Δxy|² / S²` (m the compactness), a fixed number of k-means
//! iterations, then connectivity enforced by a 4-neighbour flood fill that merges
//! components smaller than `min_size_factor`·pixels/n into the last neighbour seen.
//! The search window is ±`search_radius`·S around each centre (1: Achanta's 2S×2S;
//! scikit-image uses 2). Optionally the centres start from the previous frame's.

use std::sync::Mutex;

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::{Annotator, ConfigError, Error, FeatureMap, FootprintPrompts, Label, Mask, Result, RgbImage};

use crate::prompt::{Outside, has_positive, pixel_of};

/// `kind = "slic"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlicConfig {
    /// The approximate number of superpixels. Default 100 (WVN).
    pub segments: usize,
    /// m: larger gives more compact, less colour-faithful superpixels. Default 10 (WVN).
    pub compactness: f32,
    /// k-means iterations. Default 10.
    pub iterations: usize,
    /// Half-width of each centre's search window, in grid steps S. Default 1 (a 2S×2S
    /// window, Achanta et al.); scikit-image searches 2.
    pub search_radius: f32,
    /// Connected pieces smaller than this fraction of pixels/n are merged into a
    /// neighbour. Default 0.25 (WVN's ¼S²).
    pub min_size_factor: f64,
    /// Gaussian blur of the Lab planes before clustering, pixels; 0 (default) is none,
    /// as scikit-image's default.
    pub sigma: f32,
    /// Start from the previous frame's centres when the image size is unchanged. Default false.
    pub warm_start: bool,
    /// A superpixel is traversable when more than this fraction of it lies in the
    /// footprint swath, or a foot centre falls in it. Default 0 (any footprint pixel).
    pub min_coverage: f64,
    /// Superpixels the footprint misses: `unknown` (default; WVN's positive-only labels)
    /// or `not_traversable`.
    pub outside: Outside,
}

impl Default for SlicConfig {
    fn default() -> Self {
        Self {
            segments: 100,
            compactness: 10.0,
            iterations: 10,
            search_radius: 1.0,
            min_size_factor: 0.25,
            sigma: 0.0,
            warm_start: false,
            min_coverage: 0.0,
            outside: Outside::Unknown,
        }
    }
}

#[imost_core::plugin(
    "slic",
    "SLIC superpixels (WVN's labeler): a superpixel is traversable when the footprint covers it"
)]
impl AnnotatorConfig for SlicConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        imost_core::error::require_at_least("segments", self.segments, 1)?;
        imost_core::error::require_at_least("iterations", self.iterations, 1)?;
        for (key, value) in [("compactness", self.compactness), ("search_radius", self.search_radius)] {
            imost_core::error::require_positive(key, f64::from(value))?;
        }
        imost_core::error::require_non_negative("sigma", f64::from(self.sigma))?;
        for (key, value, max) in
            [("min_size_factor", self.min_size_factor, 1.0), ("min_coverage", self.min_coverage, 1.0)]
        {
            if !(value.is_finite() && (0.0..max).contains(&value)) {
                return Err(ConfigError::invalid(key, format!("must be in [0, {max}), found {value}")));
            }
        }
        Ok(Box::new(Slic::new(self.clone())))
    }
}

/// One cluster centre: position and Lab colour.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Centre {
    y: f32,
    x: f32,
    lab: [f32; 3],
}

/// Superpixels of one image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Superpixels {
    pub width: usize,
    pub height: usize,
    /// One label per pixel, 0..count, row-major.
    pub labels: Vec<u32>,
    pub count: usize,
}

/// The SLIC annotator.
#[derive(Debug)]
pub struct Slic {
    config: SlicConfig,
    /// The previous frame's centres and image size, for `warm_start`.
    previous: Mutex<Option<(usize, usize, Vec<Centre>)>>,
}

/// scikit-image's `regular_grid` for a 2-D image: (start, step) per axis.
fn grid(width: usize, height: usize, segments: usize) -> (usize, usize) {
    let spacing = ((width * height) as f64 / segments as f64).sqrt();
    let spacing = spacing.min(width.min(height) as f64).max(1.0);
    ((spacing / 2.0).floor() as usize, spacing.round() as usize)
}

impl Slic {
    /// SLIC with `config` (unchecked; [`SlicConfig::build`] validates).
    pub fn new(config: SlicConfig) -> Self {
        Self { config, previous: Mutex::new(None) }
    }

    /// The superpixels of `image` (no footprint involved).
    pub fn superpixels(&self, image: &RgbImage) -> Result<Superpixels> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if w == 0 || h == 0 {
            return Err(Error::InvalidInput("SLIC needs a non-empty image".into()));
        }
        let c = &self.config;
        let mut lab = imost_imaging::lab::rgb_to_lab(image);
        if c.sigma > 0.0 {
            for plane in &mut lab {
                *plane = imost_imaging::blur::gaussian(plane, w, h, c.sigma);
            }
        }
        let (start, step) = grid(w, h, c.segments);
        let [lp, ap, bp] = &lab;
        let warm = c.warm_start.then(|| self.previous.lock().ok().and_then(|p| p.clone())).flatten();
        let mut centres: Vec<Centre> = match warm {
            Some((pw, ph, centres)) if (pw, ph) == (w, h) => centres,
            _ => (start..h)
                .step_by(step)
                .flat_map(|y| (start..w).step_by(step).map(move |x| (y, x)))
                .map(|(y, x)| Centre { y: y as f32, x: x as f32, lab: [lp[y * w + x], ap[y * w + x], bp[y * w + x]] })
                .collect(),
        };
        let inverse_m2 = 1.0 / (c.compactness * c.compactness);
        let inverse_s2 = 1.0 / (step * step) as f32;
        let radius = (c.search_radius * step as f32).ceil() as isize;
        let mut nearest = vec![0u32; w * h];
        let mut distance = vec![f32::INFINITY; w * h];
        for _ in 0..c.iterations {
            distance.fill(f32::INFINITY);
            for (k, centre) in centres.iter().enumerate() {
                let (cy, cx) = (centre.y.round() as isize, centre.x.round() as isize);
                let (y0, y1) = ((cy - radius).max(0) as usize, ((cy + radius + 1).max(0) as usize).min(h));
                let (x0, x1) = ((cx - radius).max(0) as usize, ((cx + radius + 1).max(0) as usize).min(w));
                if x0 >= x1 {
                    continue;
                }
                let [cl, ca, cb] = centre.lab;
                for y in y0..y1 {
                    let dy = centre.y - y as f32;
                    let dy2 = dy * dy * inverse_s2;
                    // Planar slices, so the row loop vectorises.
                    let span = y * w + x0..y * w + x1;
                    let colours = lp[span.clone()].iter().zip(&ap[span.clone()]).zip(&bp[span.clone()]);
                    let pixels = colours.zip(&mut distance[span.clone()]).zip(&mut nearest[span]);
                    for (x, ((((&l, &a), &b), best), label)) in (x0..).zip(pixels) {
                        let dx = centre.x - x as f32;
                        let (dl, da, db) = (l - cl, a - ca, b - cb);
                        let d = dy2 + dx * dx * inverse_s2 + (dl * dl + da * da + db * db) * inverse_m2;
                        let closer = d < *best;
                        *best = if closer { d } else { *best };
                        *label = if closer { k as u32 } else { *label };
                    }
                }
            }
            // Pixels outside every window (only with a small radius) keep their last label.
            let mut sums = vec![[0.0f64; 6]; centres.len()];
            for y in 0..h {
                let row = y * w;
                for (x, &k) in nearest[row..row + w].iter().enumerate() {
                    let s = &mut sums[k as usize];
                    s[0] += 1.0;
                    s[1] += y as f64;
                    s[2] += x as f64;
                    s[3] += f64::from(lp[row + x]);
                    s[4] += f64::from(ap[row + x]);
                    s[5] += f64::from(bp[row + x]);
                }
            }
            for (centre, s) in centres.iter_mut().zip(&sums) {
                // A centre that lost every pixel stays where it was.
                if s[0] > 0.0 {
                    let n = s[0];
                    *centre = Centre {
                        y: (s[1] / n) as f32,
                        x: (s[2] / n) as f32,
                        lab: [(s[3] / n) as f32, (s[4] / n) as f32, (s[5] / n) as f32],
                    };
                }
            }
        }
        if c.warm_start
            && let Ok(mut previous) = self.previous.lock()
        {
            *previous = Some((w, h, centres.clone()));
        }
        let min_size = (c.min_size_factor * (w * h) as f64 / centres.len().max(1) as f64) as usize;
        let (labels, count) = enforce_connectivity(&nearest, w, h, min_size);
        Ok(Superpixels { width: w, height: h, labels, count })
    }
}

/// Relabels `labels` into 4-connected pieces numbered in scan order; a piece smaller
/// than `min_size` takes the label of the last already-labelled neighbour its flood
/// fill met (scikit-image's rule). Returns the labels and their count.
pub fn enforce_connectivity(labels: &[u32], width: usize, height: usize, min_size: usize) -> (Vec<u32>, usize) {
    const NONE: u32 = u32::MAX;
    let mut out = vec![NONE; labels.len()];
    let mut queue: Vec<usize> = Vec::new();
    let mut next = 0u32;
    for start in 0..labels.len() {
        if out[start] != NONE {
            continue;
        }
        let label = labels[start];
        let mut adjacent = None;
        queue.clear();
        queue.push(start);
        out[start] = next;
        let mut head = 0;
        while head < queue.len() {
            let i = queue[head];
            head += 1;
            let (x, y) = (i % width, i / width);
            let neighbours = [
                (x + 1 < width).then(|| i + 1),
                (x > 0).then(|| i - 1),
                (y + 1 < height).then(|| i + width),
                (y > 0).then(|| i - width),
            ];
            for j in neighbours.into_iter().flatten() {
                if out[j] == NONE && labels[j] == label {
                    out[j] = next;
                    queue.push(j);
                } else if out[j] != NONE && out[j] != next {
                    adjacent = Some(out[j]);
                }
            }
        }
        match adjacent {
            Some(target) if queue.len() < min_size => queue.iter().for_each(|&i| out[i] = target),
            _ => next += 1,
        }
    }
    (out, next as usize)
}

impl Annotator for Slic {
    fn annotate(&self, image: &RgbImage, _: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if (prompts.swath.width(), prompts.swath.height()) != (w, h) {
            return Err(Error::shape(
                "footprint swath",
                format!("{w}×{h} (the image)"),
                format!("{}×{}", prompts.swath.width(), prompts.swath.height()),
            ));
        }
        if !has_positive(prompts) {
            return Ok(Mask::filled(w, h, Label::Unknown));
        }
        let superpixels = self.superpixels(image)?;
        let mut size = vec![0usize; superpixels.count];
        let mut covered = vec![0usize; superpixels.count];
        let mut hit = vec![false; superpixels.count];
        for (&label, swath) in superpixels.labels.iter().zip(prompts.swath.labels()) {
            size[label as usize] += 1;
            if *swath == Label::Traversable {
                covered[label as usize] += 1;
            }
        }
        for pixel in prompts.points.iter().filter(|p| p.positive).filter_map(|p| pixel_of(p, w, h)) {
            hit[superpixels.labels[pixel] as usize] = true;
        }
        let traversable: Vec<bool> = (0..superpixels.count)
            .map(|s| hit[s] || (covered[s] > 0 && covered[s] as f64 > self.config.min_coverage * size[s] as f64))
            .collect();
        let selected: Vec<bool> = superpixels.labels.iter().map(|&l| traversable[l as usize]).collect();
        self.config.outside.mask(w, h, &selected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::image::Rgb;

    fn slic(config: SlicConfig) -> Slic {
        Slic::new(config)
    }

    /// 60×40: a red left third, the rest grey, with a little texture.
    fn image() -> RgbImage {
        RgbImage::from_fn(60, 40, |x, y| {
            let jitter = ((x * 7 + y * 3) % 5) as u8;
            if x < 20 { Rgb([200, 30 + jitter, 30]) } else { Rgb([120 + jitter, 120, 120]) }
        })
    }

    #[test]
    fn the_grid_matches_scikit_images_regular_grid() {
        assert_eq!(grid(320, 240, 100), (13, 28));
        assert_eq!(grid(224, 224, 100), (11, 22));
        assert_eq!(grid(4, 4, 100), (0, 1), "more segments than pixels: every pixel");
    }

    #[test]
    fn superpixels_follow_colour_edges_and_are_connected() {
        let superpixels = slic(SlicConfig { segments: 24, ..Default::default() }).superpixels(&image()).unwrap();
        assert!((12..=36).contains(&superpixels.count), "{} superpixels for 24 asked", superpixels.count);
        // No superpixel straddles the red/grey edge.
        let mut colour_of = vec![None; superpixels.count];
        for y in 0..40 {
            for x in 0..60 {
                let label = superpixels.labels[y * 60 + x] as usize;
                let red = x < 20;
                assert_eq!(*colour_of[label].get_or_insert(red), red, "superpixel {label} at ({x}, {y})");
            }
        }
        // Each label is one 4-connected piece: relabelling changes nothing.
        let (again, count) = enforce_connectivity(&superpixels.labels, 60, 40, 0);
        assert_eq!((again, count), (superpixels.labels.clone(), superpixels.count));
    }

    #[test]
    fn small_pieces_merge_into_the_last_neighbour_met() {
        // Labels: a 1-pixel island of 1 inside 0s, and a 3-pixel strip of 2 at the right.
        #[rustfmt::skip]
        let labels = [
            0, 0, 0, 2,
            0, 1, 0, 2,
            0, 0, 0, 2,
        ];
        assert_eq!(enforce_connectivity(&labels, 4, 3, 2), (vec![0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1], 2));
        assert_eq!(enforce_connectivity(&labels, 4, 3, 4).1, 1, "the strip merges too");
        assert_eq!(enforce_connectivity(&labels, 4, 3, 0).1, 3);
    }

    #[test]
    fn covered_superpixels_are_traversable_and_the_rest_unknown() {
        let annotator = SlicConfig { segments: 24, ..Default::default() }
            .build(&BuildContext { seed: 0, feature_channels: 1 })
            .unwrap();
        let mut prompts = FootprintPrompts::empty(60, 40);
        for y in 30..34 {
            for x in 4..8 {
                prompts.swath.set(x, y, Label::Traversable);
            }
        }
        let mask = annotator.annotate(&image(), &FeatureMap::zeros(1, 40, 60), &prompts).unwrap();
        assert_eq!(mask.get(5, 31), Label::Traversable);
        assert!(mask.count(Label::Traversable) >= 16, "at least the swath");
        for y in 0..40 {
            for x in 20..60 {
                assert_eq!(mask.get(x, y), Label::Unknown, "grey pixel ({x}, {y}) is not under the footprint");
            }
        }
        let empty = FootprintPrompts::empty(60, 40);
        let none = annotator.annotate(&image(), &FeatureMap::zeros(1, 40, 60), &empty).unwrap();
        assert_eq!(none.count(Label::Unknown), 2400);
        let wrong = FootprintPrompts::empty(10, 10);
        assert!(annotator.annotate(&image(), &FeatureMap::zeros(1, 40, 60), &wrong).is_err());
    }

    #[test]
    fn warm_start_reuses_the_previous_centres() {
        let cold = slic(SlicConfig { segments: 24, iterations: 1, ..Default::default() });
        let warm = slic(SlicConfig { segments: 24, iterations: 1, warm_start: true, ..Default::default() });
        let first = warm.superpixels(&image()).unwrap();
        assert_eq!(first, cold.superpixels(&image()).unwrap(), "the first frame starts from the grid");
        let second = warm.superpixels(&image()).unwrap();
        let cold_two =
            slic(SlicConfig { segments: 24, iterations: 2, ..Default::default() }).superpixels(&image()).unwrap();
        assert_eq!(second, cold_two, "one warm iteration continues the previous frame's");
    }

    #[test]
    fn bad_settings_are_errors_at_their_key() {
        let ctx = BuildContext { seed: 0, feature_channels: 1 };
        let key = |c: SlicConfig| c.build(&ctx).err().map(|e| e.key);
        assert_eq!(key(SlicConfig { segments: 0, ..Default::default() }), Some("segments".into()));
        assert_eq!(key(SlicConfig { compactness: -1.0, ..Default::default() }), Some("compactness".into()));
        assert_eq!(key(SlicConfig { min_size_factor: 1.0, ..Default::default() }), Some("min_size_factor".into()));
        assert_eq!(key(SlicConfig { sigma: f32::NAN, ..Default::default() }), Some("sigma".into()));
    }
}
