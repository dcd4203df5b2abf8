//! `felzenszwalb_prompt`: the embedded stand-in for the paper's FastSAM annotator
//! (Sec. III-B). Candidate masks come from a model-free "segment everything":
//! Felzenszwalb–Huttenlocher graph segmentation over CIELAB colour and the dense
//! features, at several scales so that masks nest coarse-to-fine the way FastSAM's
//! do; FastSAM's own point-prompt logic ([`crate::prompt`]) then turns the projected
//! footprints into the mask. No model file is involved.

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::error::require_non_negative;
use imost_core::{Annotator, ConfigError, FeatureMap, FootprintPrompts, Label, Mask, Result, RgbImage};

use crate::felzenszwalb::{MultiScale, Segmentation};
use crate::growth::{Growth, grow, prune};
use crate::prompt::{Candidates, Outside, has_positive, pixel_of, prompt_points, select};

/// `kind = "felzenszwalb_prompt"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FelzenszwalbPromptConfig {
    /// Felzenszwalb scales (k), one segmentation each; larger gives larger segments.
    /// Default [0.5, 2, 8] over colour in units of 100 Lab.
    pub scales: Vec<f32>,
    /// Segments smaller than this fraction of the image are merged into a neighbour.
    /// Default 0.002 (150 px at 320×240).
    pub min_segment_fraction: f64,
    /// Weight of the dense feature channels beside colour (0 = colour only). Default 0.25
    /// (0 and 0.25 tie on the five-scene walk; 0.5 and 1 lose 1–5 IoU points).
    pub feature_weight: f32,
    /// Gaussian blur of the colour planes before segmenting, pixels. Default 0.8, as
    /// Felzenszwalb–Huttenlocher.
    pub colour_sigma: f32,
    /// Adds negative prompts on a grid over this top fraction of the image (sky,
    /// walls); 0 turns them off. Default 0.
    pub negative_top_fraction: f64,
    /// Extra positive prompts taken evenly from the footprint swath's pixels (the ground
    /// between consecutive foot centres), beside the foot centres themselves. Default 32;
    /// 0 prompts with the foot centres only, as the paper does.
    pub swath_prompts: usize,
    /// Pixels outside the prompted union: `not_traversable` (default; FastSAM's masks
    /// label every pixel, as in the paper) or `unknown`.
    pub outside: Outside,
    /// Growth across segment borders ([`crate::growth`]): a segment of the finest scale
    /// that borders the prompted mask and whose mean colour and features lie within this
    /// distance (units of 100 Lab, features weighted as in segmentation) of a prompted
    /// segment's is added. 0 turns it off (the paper's selection). Default 0.1, chosen on
    /// the validation family: annotation IoU +0.035 (real), final IoU unchanged; 0.2
    /// starts to take in lookalike ground (IoU −0.040).
    pub grow_distance: f32,
    /// Weight of lightness in that distance, so a shadow on the prompted material can
    /// join it. Default 0.5.
    pub grow_lightness_weight: f32,
    /// Pruning before growth ([`crate::growth::prune`]): a selected segment of the
    /// finest scale that holds no positive prompt is dropped when its mean lies further
    /// than this distance (the growth's units and lightness weight) from every prompted
    /// segment's, so a coarse candidate spanning the path and the ground beside it keeps
    /// only what looks walked. 0 turns it off (the paper's selection). Default 0.
    pub prune_distance: f32,
}

impl Default for FelzenszwalbPromptConfig {
    fn default() -> Self {
        Self {
            scales: vec![0.5, 2.0, 8.0],
            min_segment_fraction: 0.002,
            feature_weight: 0.25,
            colour_sigma: 0.8,
            negative_top_fraction: 0.0,
            swath_prompts: 32,
            outside: Outside::NotTraversable,
            grow_distance: 0.1,
            grow_lightness_weight: 0.5,
            prune_distance: 0.0,
        }
    }
}

impl FelzenszwalbPromptConfig {
    fn segmentation(&self) -> MultiScale<'_> {
        MultiScale {
            scales: &self.scales,
            min_segment_fraction: self.min_segment_fraction,
            feature_weight: self.feature_weight,
            colour_sigma: self.colour_sigma,
        }
    }
}

#[imost_core::plugin(
    "felzenszwalb_prompt",
    "embedded point-prompt segmenter: multi-scale Felzenszwalb segments + FastSAM's point-prompt logic"
)]
impl AnnotatorConfig for FelzenszwalbPromptConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        self.segmentation().validate()?;
        if !(self.negative_top_fraction.is_finite() && (0.0..=1.0).contains(&self.negative_top_fraction)) {
            return Err(ConfigError::invalid(
                "negative_top_fraction",
                format!("must be in [0, 1], found {}", self.negative_top_fraction),
            ));
        }
        require_non_negative("grow_distance", f64::from(self.grow_distance))?;
        require_non_negative("grow_lightness_weight", f64::from(self.grow_lightness_weight))?;
        require_non_negative("prune_distance", f64::from(self.prune_distance))?;
        Ok(Box::new(FelzenszwalbPrompt { config: self.clone() }))
    }
}

/// The embedded point-prompt annotator.
#[derive(Debug, Clone)]
pub struct FelzenszwalbPrompt {
    config: FelzenszwalbPromptConfig,
}

impl FelzenszwalbPrompt {
    /// Candidate masks of one image: every segment of every scale.
    pub fn candidates(&self, image: &RgbImage, features: &FeatureMap) -> Result<Candidates> {
        let segmentations = self.config.segmentation().segment(image, features)?;
        Ok(candidates_of(image, &segmentations))
    }
}

fn candidates_of(image: &RgbImage, segmentations: &[Segmentation]) -> Candidates {
    let mut candidates = Candidates::new(image.width() as usize, image.height() as usize);
    for (labels, count) in segmentations {
        candidates.push_segmentation(labels, *count);
    }
    candidates
}

impl Annotator for FelzenszwalbPrompt {
    fn annotate(&self, image: &RgbImage, features: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if !has_positive(prompts) {
            return Ok(Mask::filled(w, h, Label::Unknown));
        }
        let (values, segmentations) = self.config.segmentation().segment_with_values(image, features)?;
        let candidates = candidates_of(image, &segmentations);
        let points = prompt_points(prompts, w, h, self.config.negative_top_fraction, self.config.swath_prompts);
        let mut selected = select(&candidates, &points);
        let growth =
            Growth { distance: self.config.grow_distance, lightness_weight: self.config.grow_lightness_weight };
        // The finest scale: its segments follow the materials' borders most closely.
        if let Some((labels, count)) = self
            .config
            .scales
            .iter()
            .zip(&segmentations)
            .min_by(|a, b| a.0.total_cmp(b.0))
            .map(|(_, segmentation)| segmentation)
        {
            let view = values.view();
            let prompted: Vec<usize> = points.iter().filter(|p| p.positive).filter_map(|p| pixel_of(p, w, h)).collect();
            let pruning = Growth { distance: self.config.prune_distance, ..growth };
            prune(&mut selected, labels, *count, &view, &prompted, pruning);
            grow(&mut selected, labels, *count, &view, growth);
        }
        self.config.outside.mask(w, h, &selected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::footprint::PromptPoint;
    use imost_core::image::Rgb;

    /// A 32×24 image: grey ground in the bottom half, green above.
    fn two_region_image() -> RgbImage {
        RgbImage::from_fn(32, 24, |x, y| {
            let jitter = ((x * 7 + y * 13) % 5) as u8;
            if y >= 12 { Rgb([120 + jitter, 120, 120]) } else { Rgb([40, 160 + jitter, 50]) }
        })
    }

    fn annotator(config: FelzenszwalbPromptConfig) -> Box<dyn Annotator> {
        config.build(&BuildContext { seed: 0, feature_channels: 1 }).unwrap()
    }

    #[test]
    fn a_footprint_on_the_ground_selects_the_ground() {
        let image = two_region_image();
        let features = FeatureMap::zeros(1, 24, 32);
        let mut prompts = FootprintPrompts::empty(32, 24);
        prompts.points.push(PromptPoint { x: 16.0, y: 20.0, positive: true });
        let mask = annotator(FelzenszwalbPromptConfig::default()).annotate(&image, &features, &prompts).unwrap();
        // The blurred boundary rows (11–12) may go either way.
        for y in (0..24).filter(|y| !(10..=13).contains(y)) {
            for x in 0..32 {
                let expected = if y >= 12 { Label::Traversable } else { Label::NotTraversable };
                assert_eq!(mask.get(x, y), expected, "pixel ({x}, {y})");
            }
        }
        let no_prompt = FootprintPrompts::empty(32, 24);
        let mask = annotator(FelzenszwalbPromptConfig::default()).annotate(&image, &features, &no_prompt).unwrap();
        assert_eq!(mask.count(Label::Unknown), 32 * 24, "no footprint, no opinion");
    }

    /// The two-region image with a footprint on the ground, and a config whose second
    /// scale merges everything into one segment holding the footprint. Growth is off: the
    /// blurred boundary slivers that segment leaves selected would count as selected
    /// segments and grow the sky back (growth.rs's sources are the selection's segments,
    /// not only those holding a prompt).
    fn swallowed() -> (RgbImage, FeatureMap, FootprintPrompts, FelzenszwalbPromptConfig) {
        let mut prompts = FootprintPrompts::empty(32, 24);
        prompts.points.push(PromptPoint { x: 16.0, y: 20.0, positive: true });
        let coarse = FelzenszwalbPromptConfig { scales: vec![0.5, 1000.0], grow_distance: 0.0, ..Default::default() };
        (two_region_image(), FeatureMap::zeros(1, 24, 32), prompts, coarse)
    }

    #[test]
    fn negative_prompts_undo_a_coarse_scale_that_swallows_the_image() {
        let (image, features, prompts, coarse) = swallowed();
        let plain = annotator(coarse.clone()).annotate(&image, &features, &prompts).unwrap();
        assert_eq!(plain.count(Label::Traversable), 32 * 24);
        // With negatives in the top rows, the fine top segment holds only negatives and,
        // being smaller, is written after the whole-image one: the sky is cleared again.
        let guarded = FelzenszwalbPromptConfig { negative_top_fraction: 0.2, ..coarse };
        let mask = annotator(guarded).annotate(&image, &features, &prompts).unwrap();
        let traversable = mask.count(Label::Traversable);
        assert!(
            (32 * 12..=32 * 14).contains(&traversable),
            "the ground and at most the blurred boundary: {traversable}"
        );
        assert_eq!(mask.get(16, 20), Label::Traversable);
        assert!((0..10).all(|y| mask.get(16, y) == Label::NotTraversable));
    }

    #[test]
    fn pruning_keeps_of_a_swallowing_coarse_segment_what_looks_walked() {
        let (image, features, prompts, coarse) = swallowed();
        let pruned = FelzenszwalbPromptConfig { prune_distance: 0.1, ..coarse.clone() };
        let plain = annotator(coarse).annotate(&image, &features, &prompts).unwrap();
        assert_eq!(plain.count(Label::Traversable), 32 * 24);
        let mask = annotator(pruned).annotate(&image, &features, &prompts).unwrap();
        let traversable = mask.count(Label::Traversable);
        assert!(
            (32 * 10..=32 * 14).contains(&traversable),
            "the ground and at most the blurred boundary: {traversable}"
        );
        assert!((0..10).all(|y| (0..32).all(|x| mask.get(x, y) == Label::NotTraversable)), "the green is cleared");
        assert!((14..24).all(|y| (0..32).all(|x| mask.get(x, y) == Label::Traversable)), "the ground stays");
    }

    /// A 64×48 plaza: sky above row 12, below it a checkerboard of 8×8 light and dark
    /// tiles; the robot's swath is a strip four pixels wide up the middle column of tiles.
    fn plaza() -> (RgbImage, FootprintPrompts) {
        let image = RgbImage::from_fn(64, 48, |x, y| {
            let jitter = ((x * 7 + y * 13) % 5) as u8;
            if y < 12 {
                Rgb([110 + jitter, 150, 225])
            } else if ((x / 8) + (y / 8)) % 2 == 0 {
                Rgb([200 + jitter, 200, 195])
            } else {
                Rgb([70 + jitter, 70, 75])
            }
        });
        let mut prompts = FootprintPrompts::empty(64, 48);
        for y in 16..48 {
            for x in 34..38 {
                prompts.swath.set(x, y, Label::Traversable);
            }
        }
        prompts.points.push(PromptPoint { x: 36.0, y: 44.0, positive: true });
        (image, prompts)
    }

    #[test]
    fn growth_spreads_a_walked_strip_over_the_whole_checkerboard_and_not_into_the_sky() {
        let (image, prompts) = plaza();
        let features = FeatureMap::zeros(1, 48, 64);
        let ground = 64 * 36;
        let paper = FelzenszwalbPromptConfig { grow_distance: 0.0, ..Default::default() };
        let plain = annotator(paper).annotate(&image, &features, &prompts).unwrap();
        // Without growth only the tiles the strip touches are selected.
        let selected = plain.count(Label::Traversable);
        assert!(selected < ground / 2, "the paper's selection keeps the walked tiles only: {selected}");
        assert_eq!(plain.get(4, 44), Label::NotTraversable, "a tile far from the strip");
        let grown = FelzenszwalbPromptConfig { grow_distance: 0.1, ..Default::default() };
        let mask = annotator(grown).annotate(&image, &features, &prompts).unwrap();
        let traversable = mask.count(Label::Traversable);
        assert!(traversable >= ground - 64 * 2, "the whole plaza, less the blurred horizon: {traversable}");
        assert!((0..10).all(|y| (0..64).all(|x| mask.get(x, y) == Label::NotTraversable)), "the sky stays out");
        // Walked on one dark tile only, no other tile joins: its neighbours are all light,
        // and the dark tiles meet only at corners.
        let mut one_tile = FootprintPrompts::empty(64, 48);
        one_tile.points.push(PromptPoint { x: 36.0, y: 44.0, positive: true });
        let annotate = |config: FelzenszwalbPromptConfig| {
            annotator(config).annotate(&image, &features, &one_tile).unwrap().count(Label::Traversable)
        };
        let plain = annotate(FelzenszwalbPromptConfig { swath_prompts: 0, grow_distance: 0.0, ..Default::default() });
        assert!((32..=80).contains(&plain), "the walked tile, less its blurred borders: {plain}");
        let grown = FelzenszwalbPromptConfig { swath_prompts: 0, grow_distance: 0.1, ..Default::default() };
        let mask = annotator(grown).annotate(&image, &features, &one_tile).unwrap();
        // The blurred border slivers of the tile may join it; no light tile does.
        assert!(mask.count(Label::Traversable) < 64 * 3, "{}", mask.count(Label::Traversable));
        for (x, y) in [(28, 44), (44, 44), (36, 36)] {
            assert_eq!(mask.get(x, y), Label::NotTraversable, "light tile at ({x}, {y})");
        }
    }

    #[test]
    fn bad_config_and_input_are_errors() {
        let ctx = BuildContext { seed: 0, feature_channels: 1 };
        let key = |c: FelzenszwalbPromptConfig| c.build(&ctx).err().map(|e| e.key);
        assert_eq!(key(FelzenszwalbPromptConfig { scales: vec![], ..Default::default() }), Some("scales".into()));
        assert_eq!(
            key(FelzenszwalbPromptConfig { scales: vec![1.0, -1.0], ..Default::default() }),
            Some("scales[1]".into())
        );
        assert_eq!(
            key(FelzenszwalbPromptConfig { min_segment_fraction: 0.9, ..Default::default() }),
            Some("min_segment_fraction".into())
        );
        assert_eq!(
            key(FelzenszwalbPromptConfig { grow_distance: f32::NAN, ..Default::default() }),
            Some("grow_distance".into())
        );
        assert_eq!(
            key(FelzenszwalbPromptConfig { grow_lightness_weight: -1.0, ..Default::default() }),
            Some("grow_lightness_weight".into())
        );
        assert_eq!(
            key(FelzenszwalbPromptConfig { prune_distance: f32::INFINITY, ..Default::default() }),
            Some("prune_distance".into())
        );
        let mut prompts = FootprintPrompts::empty(32, 24);
        prompts.points.push(PromptPoint { x: 1.0, y: 1.0, positive: true });
        let wrong = FeatureMap::zeros(1, 10, 10);
        let message = annotator(FelzenszwalbPromptConfig::default())
            .annotate(&two_region_image(), &wrong, &prompts)
            .unwrap_err()
            .to_string();
        assert!(message.contains("32×24"), "{message}");
    }
}
