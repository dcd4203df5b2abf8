//! The `FeatureExtractor` contract: image in, dense per-pixel features out.

use crate::error::Result;
use crate::features::FeatureMap;
use image::RgbImage;

/// Turns an RGB image into a dense C×H×W feature map at image resolution.
///
/// ## Design
/// Extractors are stateless per call (`&self`) so the online loop and evaluation can
/// share one; the channel count is fixed at build time so learners can be sized before
/// the first frame arrives.
///
/// ## Example
/// ```
/// use imost_core::{FeatureExtractor, FeatureMap, RgbImage, Result};
///
/// /// Mean intensity as a one-channel feature.
/// struct Gray;
/// impl FeatureExtractor for Gray {
///     fn channels(&self) -> usize { 1 }
///     fn extract(&self, image: &RgbImage) -> Result<FeatureMap> {
///         let data = image.pixels().map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 765.0).collect();
///         FeatureMap::new(1, image.height() as usize, image.width() as usize, data)
///     }
/// }
/// let map = Gray.extract(&RgbImage::from_pixel(4, 3, image::Rgb([255, 255, 255]))).unwrap();
/// assert_eq!((map.channels(), map.height(), map.width()), (1, 3, 4));
/// assert_eq!(map.data()[0], 1.0);
/// ```
pub trait FeatureExtractor: Send + Sync {
    /// Channels of every map this extractor returns.
    fn channels(&self) -> usize;

    /// Features of `image`, one vector per pixel.
    fn extract(&self, image: &RgbImage) -> Result<FeatureMap>;
}
