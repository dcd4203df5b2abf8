//! The `Refiner` contract: the learner's per-pixel prediction made consistent with the
//! image, the step between the inference network and the traversability map a planner
//! reads.

use std::any::Any;

use crate::error::Result;
use crate::features::FeatureMap;
use crate::mask::ScoreMap;
use image::RgbImage;

/// What a refiner derives from one image before any prediction (its segments, say),
/// so an image scored again after every stage of a continual evaluation is analysed once.
pub type RefineGuide = Box<dyn Any + Send + Sync>;

/// Turns a learner's per-pixel traversability into the final prediction, guided by the
/// image (an optional step, `[refiner]` in a variant's TOML).
///
/// ## Design
/// Split in two so the image analysis ([`guide`](Self::guide)) is paid once per image and
/// the cheap part ([`refine`](Self::refine)) once per prediction. A refiner downcasts the
/// guide it made; a guide from another refiner is an error, not a panic.
pub trait Refiner: Send + Sync + std::fmt::Debug {
    /// What refining predictions on `image` needs, from the image and its features.
    fn guide(&self, image: &RgbImage, features: &FeatureMap) -> Result<RefineGuide>;

    /// The refined prediction, from the learner's `scores` on the image `guide` came from.
    fn refine(&self, guide: &RefineGuide, scores: &ScoreMap) -> Result<ScoreMap>;
}
