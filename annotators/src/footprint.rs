//! The `footprint` annotator: exactly the projected swath is traversable, the rest unknown.
//! The sparsest honest supervision, and the reference the denser annotators are judged by.

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::{Annotator, ConfigError, FeatureMap, FootprintPrompts, Mask, Result, RgbImage};

/// `kind = "footprint"`; it has no parameters (the swath width comes from the walk).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FootprintAnnotatorConfig {}

#[imost_core::plugin(
    "footprint",
    "the projected footprint swath is traversable, everything else unknown (WVN's raw supervision)"
)]
impl AnnotatorConfig for FootprintAnnotatorConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        Ok(Box::new(FootprintAnnotator))
    }
}

/// Labels the footprint swath traversable and leaves every other pixel unknown.
#[derive(Debug, Clone, Copy, Default)]
pub struct FootprintAnnotator;

impl Annotator for FootprintAnnotator {
    fn annotate(&self, image: &RgbImage, _: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        if (prompts.swath.width(), prompts.swath.height()) != (width, height) {
            return Err(imost_core::Error::shape(
                "footprint swath",
                format!("{width}×{height} (the image)"),
                format!("{}×{}", prompts.swath.width(), prompts.swath.height()),
            ));
        }
        Ok(prompts.swath.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::Label;

    #[test]
    fn the_mask_is_the_swath() {
        let mut prompts = FootprintPrompts::empty(4, 3);
        prompts.swath.set(1, 2, Label::Traversable);
        let mask = FootprintAnnotator.annotate(&RgbImage::new(4, 3), &FeatureMap::zeros(1, 3, 4), &prompts).unwrap();
        assert_eq!(mask.count(Label::Traversable), 1);
        assert_eq!(mask.get(1, 2), Label::Traversable);
        assert_eq!(mask.count(Label::Unknown), 11);
        assert!(FootprintAnnotator.annotate(&RgbImage::new(5, 3), &FeatureMap::zeros(1, 3, 5), &prompts).is_err());
    }
}
