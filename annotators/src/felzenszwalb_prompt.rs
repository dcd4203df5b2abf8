//! `felzenszwalb_prompt`: the embedded stand-in for the paper's FastSAM annotator
//! (Sec. III-B). Candidate masks come from a model-free "segment everything":
//! Felzenszwalb–Huttenlocher graph segmentation over CIELAB colour and the dense
//! features, at several scales so that masks nest coarse-to-fine the way FastSAM's
//! do; FastSAM's own point-prompt logic ([`crate::prompt`]) then turns the projected
//! footprints into the mask. No model file is involved.

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::{Annotator, ConfigError, FeatureMap, FootprintPrompts, Label, Mask, Result, RgbImage};

use crate::felzenszwalb::MultiScale;
use crate::prompt::{Candidates, Outside, has_positive, prompt_points, select};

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

#[typetag::serde(name = "felzenszwalb_prompt")]
impl AnnotatorConfig for FelzenszwalbPromptConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        self.segmentation().validate()?;
        if !(self.negative_top_fraction.is_finite() && (0.0..=1.0).contains(&self.negative_top_fraction)) {
            return Err(ConfigError::invalid(
                "negative_top_fraction",
                format!("must be in [0, 1], found {}", self.negative_top_fraction),
            ));
        }
        Ok(Box::new(FelzenszwalbPrompt { config: self.clone() }))
    }
}

imost_core::register_plugin!(
    Annotator,
    "felzenszwalb_prompt",
    "embedded point-prompt segmenter: multi-scale Felzenszwalb segments + FastSAM's point-prompt logic"
);

/// The embedded point-prompt annotator.
#[derive(Debug, Clone)]
pub struct FelzenszwalbPrompt {
    config: FelzenszwalbPromptConfig,
}

impl FelzenszwalbPrompt {
    /// Candidate masks of one image: every segment of every scale.
    pub fn candidates(&self, image: &RgbImage, features: &FeatureMap) -> Result<Candidates> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let segmentations = self.config.segmentation().segment(image, features)?;
        let mut candidates = Candidates::new(w, h);
        for (labels, count) in &segmentations {
            candidates.push_segmentation(labels, *count);
        }
        Ok(candidates)
    }
}

impl Annotator for FelzenszwalbPrompt {
    fn annotate(&self, image: &RgbImage, features: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        if !has_positive(prompts) {
            return Ok(Mask::filled(w, h, Label::Unknown));
        }
        let candidates = self.candidates(image, features)?;
        let points = prompt_points(prompts, w, h, self.config.negative_top_fraction, self.config.swath_prompts);
        self.config.outside.mask(w, h, &select(&candidates, &points))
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

    #[test]
    fn negative_prompts_undo_a_coarse_scale_that_swallows_the_image() {
        let image = two_region_image();
        let features = FeatureMap::zeros(1, 24, 32);
        let mut prompts = FootprintPrompts::empty(32, 24);
        prompts.points.push(PromptPoint { x: 16.0, y: 20.0, positive: true });
        // The second scale merges everything into one segment holding the footprint.
        let coarse = FelzenszwalbPromptConfig { scales: vec![0.5, 1000.0], ..Default::default() };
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
