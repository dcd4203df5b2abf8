//! The `Annotator` contract: footprint prompts grown into a traversability mask.

use crate::error::Result;
use crate::features::FeatureMap;
use crate::footprint::FootprintPrompts;
use crate::mask::Mask;
use image::RgbImage;

/// Grows sparse footprint supervision into a per-pixel mask (the paper's SSA module,
/// Sec. III-B, and the SLIC / KNN labelers it is compared with).
///
/// ## Design
/// An annotator sees the image, the dense features and the prompts, so colour-based
/// (SLIC), feature-based (KNN) and promptable (FastSAM) annotators share one signature.
/// Pixels it has no opinion on are [`Label::Unknown`](crate::Label::Unknown).
///
/// ## Example
/// ```
/// use imost_core::{Annotator, FeatureMap, FootprintPrompts, Label, Mask, RgbImage, Result};
///
/// /// Marks every pixel within 2 px of a positive prompt traversable.
/// struct Disc;
/// impl Annotator for Disc {
///     fn annotate(&self, image: &RgbImage, _: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask> {
///         let (w, h) = (image.width() as usize, image.height() as usize);
///         let mut mask = Mask::filled(w, h, Label::Unknown);
///         for p in prompts.points.iter().filter(|p| p.positive) {
///             for y in 0..h {
///                 for x in 0..w {
///                     if (x as f64 + 0.5 - p.x).hypot(y as f64 + 0.5 - p.y) <= 2.0 {
///                         mask.set(x, y, Label::Traversable);
///                     }
///                 }
///             }
///         }
///         Ok(mask)
///     }
/// }
/// let mut prompts = FootprintPrompts::empty(8, 8);
/// prompts.points.push(imost_core::footprint::PromptPoint { x: 4.0, y: 4.0, positive: true });
/// let mask = Disc.annotate(&RgbImage::new(8, 8), &FeatureMap::zeros(1, 8, 8), &prompts).unwrap();
/// assert_eq!(mask.get(4, 4), Label::Traversable);
/// assert_eq!(mask.get(0, 0), Label::Unknown);
/// ```
pub trait Annotator: Send + Sync {
    /// The traversability mask of one train image.
    fn annotate(&self, image: &RgbImage, features: &FeatureMap, prompts: &FootprintPrompts) -> Result<Mask>;

    /// The same, with the frame's ground-truth mask at hand where the walk has one. The
    /// pipeline calls this; every method ignores `truth` (the default), and only a
    /// ceiling that measures what perfect labels give (`ground_truth`) reads it.
    fn annotate_with_truth(
        &self,
        image: &RgbImage,
        features: &FeatureMap,
        prompts: &FootprintPrompts,
        _truth: Option<&Mask>,
    ) -> Result<Mask> {
        self.annotate(image, features, prompts)
    }
}
