//! `segment_mean`: a [`Refiner`] that makes the prediction constant on image segments.
//! Each pixel's traversability becomes the mean prediction over its Felzenszwalb
//! segment, averaged over a few scales, so a prediction follows the image's regions the
//! way the annotator's masks do (the paper's SSA idea, Sec. III-B, applied at
//! inference; WVN likewise predicts per SLIC segment). Pixel-level features that flicker
//! on the grout between tiles or the seams between planks stop cutting holes into
//! ground that is one region.

use imost_core::config::{BuildContext, RefinerConfig};
use imost_core::{ConfigError, Error, FeatureMap, RefineGuide, Refiner, Result, RgbImage, ScoreMap};

use crate::felzenszwalb::MultiScale;

/// `kind = "segment_mean"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentMeanConfig {
    /// Felzenszwalb scales (k) over colour in units of 100 Lab, one segmentation each;
    /// the refined score is the mean over them. Default [1, 4]: between the annotator's
    /// fine and coarse scales.
    pub scales: Vec<f32>,
    /// Segments smaller than this fraction of the image are merged into a neighbour.
    /// Default 0.002, as the annotator.
    pub min_segment_fraction: f64,
    /// Weight of the dense feature channels beside colour. Default 0 (colour only).
    pub feature_weight: f32,
    /// Gaussian blur of the colour planes before segmenting, pixels. Default 0.8.
    pub colour_sigma: f32,
}

impl Default for SegmentMeanConfig {
    fn default() -> Self {
        Self { scales: vec![1.0, 4.0], min_segment_fraction: 0.002, feature_weight: 0.0, colour_sigma: 0.8 }
    }
}

impl SegmentMeanConfig {
    fn segmentation(&self) -> MultiScale<'_> {
        MultiScale {
            scales: &self.scales,
            min_segment_fraction: self.min_segment_fraction,
            feature_weight: self.feature_weight,
            colour_sigma: self.colour_sigma,
        }
    }
}

#[imost_core::plugin("segment_mean", "prediction averaged over Felzenszwalb segments of the image, at a few scales")]
impl RefinerConfig for SegmentMeanConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Refiner>, ConfigError> {
        self.segmentation().validate()?;
        Ok(Box::new(SegmentMean { config: self.clone() }))
    }
}

/// The segment-mean refiner.
#[derive(Debug, Clone)]
pub struct SegmentMean {
    config: SegmentMeanConfig,
}

/// One image's segmentations: a label per pixel and the label count, per scale.
#[derive(Debug, Clone)]
struct Segmentations {
    pixels: usize,
    layers: Vec<(Vec<u32>, usize)>,
}

impl Refiner for SegmentMean {
    fn guide(&self, image: &RgbImage, features: &FeatureMap) -> Result<RefineGuide> {
        let pixels = image.width() as usize * image.height() as usize;
        let layers = self.config.segmentation().segment(image, features)?;
        Ok(Box::new(Segmentations { pixels, layers }))
    }

    fn refine(&self, guide: &RefineGuide, scores: &ScoreMap) -> Result<ScoreMap> {
        let segmentations = guide
            .downcast_ref::<Segmentations>()
            .ok_or_else(|| Error::InvalidInput("segment_mean was given another refiner's guide".into()))?;
        let values = scores.values();
        if values.len() != segmentations.pixels {
            return Err(Error::shape("prediction", format!("{} pixels", segmentations.pixels), values.len()));
        }
        let mut refined = vec![0.0f32; values.len()];
        for (labels, count) in &segmentations.layers {
            let mut sums = vec![(0.0f64, 0u32); *count];
            for (&label, &value) in labels.iter().zip(values) {
                let slot = &mut sums[label as usize];
                slot.0 += f64::from(value);
                slot.1 += 1;
            }
            for (out, &label) in refined.iter_mut().zip(labels) {
                let (sum, n) = sums[label as usize];
                *out += (sum / f64::from(n)) as f32;
            }
        }
        let layers = segmentations.layers.len() as f32;
        refined.iter_mut().for_each(|v| *v /= layers);
        ScoreMap::new(scores.width(), scores.height(), refined)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::image::Rgb;

    /// Left half dark, right half bright; 16×8.
    fn halves() -> RgbImage {
        RgbImage::from_fn(16, 8, |x, _| if x < 8 { Rgb([30, 30, 30]) } else { Rgb([220, 220, 200]) })
    }

    fn refiner(scales: Vec<f32>) -> Box<dyn Refiner> {
        // No blur: the two halves stay two segments, the border included.
        SegmentMeanConfig { scales, min_segment_fraction: 0.0, colour_sigma: 0.0, ..Default::default() }
            .build(&BuildContext { seed: 0, feature_channels: 1 })
            .expect("valid config")
    }

    #[test]
    fn scores_become_their_segments_means() {
        let image = halves();
        let features = FeatureMap::new(1, 8, 16, vec![0.0; 128]).expect("map");
        // Noisy scores: left around 0.2 with one 0.9 outlier, right around 0.8 with a 0.1 hole.
        let mut values: Vec<f32> = (0..128).map(|i| if i % 16 < 8 { 0.2 } else { 0.8 }).collect();
        values[3] = 0.9;
        values[40] = 0.1;
        let scores = ScoreMap::new(16, 8, values.clone()).expect("scores");
        let refiner = refiner(vec![1.0, 2.0]);
        let guide = refiner.guide(&image, &features).expect("guide");
        let refined = refiner.refine(&guide, &scores).expect("refined");
        let left_mean = values.iter().enumerate().filter(|(i, _)| i % 16 < 8).map(|(_, v)| v).sum::<f32>() / 64.0;
        let right_mean = values.iter().enumerate().filter(|(i, _)| i % 16 >= 8).map(|(_, v)| v).sum::<f32>() / 64.0;
        for (i, &v) in refined.values().iter().enumerate() {
            let expected = if i % 16 < 8 { left_mean } else { right_mean };
            assert!((v - expected).abs() < 1e-6, "pixel {i}: {v} vs {expected}");
        }
        assert!(refined.values()[40] > 0.5 && refined.values()[3] < 0.5, "the outliers follow their regions");
    }

    #[test]
    fn bad_configs_and_foreign_guides_are_errors() {
        let ctx = BuildContext { seed: 0, feature_channels: 1 };
        let key = |c: SegmentMeanConfig| c.build(&ctx).err().map(|e| e.key);
        assert_eq!(key(SegmentMeanConfig { scales: vec![], ..Default::default() }), Some("scales".into()));
        assert_eq!(key(SegmentMeanConfig { scales: vec![1.0, -2.0], ..Default::default() }), Some("scales[1]".into()));
        assert_eq!(
            key(SegmentMeanConfig { colour_sigma: f32::NAN, ..Default::default() }),
            Some("colour_sigma".into())
        );
        let foreign: RefineGuide = Box::new(3u8);
        let scores = ScoreMap::new(16, 8, vec![0.5; 128]).expect("scores");
        assert!(refiner(vec![1.0]).refine(&foreign, &scores).is_err());
        let guide = refiner(vec![1.0]).guide(&halves(), &FeatureMap::new(1, 8, 16, vec![0.0; 128]).expect("map"));
        let small = ScoreMap::new(4, 4, vec![0.5; 16]).expect("scores");
        assert!(refiner(vec![1.0]).refine(&guide.expect("guide"), &small).is_err());
    }
}
