//! The `ground_truth` annotator: a ceiling, not a method. It labels each train frame
//! with the walk's own exact mask (simulated walks carry one), so that a run with it
//! measures what the features, learner and memory make of perfect labels (issue 29's
//! `oracle-labels`), apart from what the annotator loses.

use imost_core::config::{AnnotatorConfig, BuildContext};
use imost_core::{Annotator, ConfigError, Error, FeatureMap, FootprintPrompts, Mask, Result, RgbImage};

/// `kind = "ground_truth"`; it has no parameters.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruthAnnotatorConfig {}

#[imost_core::plugin(
    "ground_truth",
    "a ceiling: each train frame's exact mask from the walk (simulated walks carry them); errors on a frame without one"
)]
impl AnnotatorConfig for GroundTruthAnnotatorConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Annotator>, ConfigError> {
        Ok(Box::new(GroundTruthAnnotator))
    }
}

/// Returns the frame's ground-truth mask as its annotation.
#[derive(Debug, Clone, Copy, Default)]
pub struct GroundTruthAnnotator;

impl Annotator for GroundTruthAnnotator {
    fn annotate(&self, _: &RgbImage, _: &FeatureMap, _: &FootprintPrompts) -> Result<Mask> {
        Err(Error::InvalidInput(
            "the `ground_truth` annotator needs the frame's ground-truth mask, and none was given".to_owned(),
        ))
    }

    fn annotate_with_truth(
        &self,
        image: &RgbImage,
        _: &FeatureMap,
        _: &FootprintPrompts,
        truth: Option<&Mask>,
    ) -> Result<Mask> {
        let truth = truth.ok_or_else(|| {
            Error::InvalidInput(
                "the `ground_truth` annotator (a ceiling) needs a ground-truth mask on every train frame, \
                 and this frame has none (a recorded walk has none: use a simulated walk)"
                    .to_owned(),
            )
        })?;
        let size = (image.width() as usize, image.height() as usize);
        if (truth.width(), truth.height()) != size {
            return Err(Error::shape(
                "ground-truth mask",
                format!("{}×{} (the image)", size.0, size.1),
                format!("{}×{}", truth.width(), truth.height()),
            ));
        }
        Ok(truth.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::Label;

    #[test]
    fn the_annotation_is_the_truth_and_no_truth_is_an_error() {
        let (image, features, prompts) =
            (RgbImage::new(4, 3), FeatureMap::zeros(1, 3, 4), FootprintPrompts::empty(4, 3));
        let mut truth = Mask::filled(4, 3, Label::NotTraversable);
        truth.set(2, 1, Label::Traversable);
        let mask = GroundTruthAnnotator.annotate_with_truth(&image, &features, &prompts, Some(&truth)).unwrap();
        assert_eq!(mask, truth);
        let message = GroundTruthAnnotator.annotate_with_truth(&image, &features, &prompts, None).unwrap_err();
        assert!(message.to_string().contains("needs a ground-truth mask"), "{message}");
        assert!(GroundTruthAnnotator.annotate(&image, &features, &prompts).is_err());
        let small = Mask::filled(3, 3, Label::Traversable);
        assert!(GroundTruthAnnotator.annotate_with_truth(&image, &features, &prompts, Some(&small)).is_err());
    }
}
