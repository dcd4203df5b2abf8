//! The image node N(F, M, V) that memories store (paper Sec. III-C).
//!
//! V = [μ(F[M]), σ(F[M])] is computed from the full feature map; F and M themselves are
//! kept as a seeded, stratified subsample of pixels so a node costs kilobytes, not the
//! megabytes of a full C×H×W map.

use rand::RngCore;

use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::geometry::Pose;
use crate::mask::{Label, Mask};

/// Identifies a node for its whole life in a memory: the index of its frame.
pub type NodeId = u64;

/// V = [μ, σ]: per-channel mean and (population) standard deviation of the features of
/// the node's traversable pixels.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NodeStats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    /// How many traversable pixels the statistics summarise (0: mean and std are zero).
    pub pixel_count: usize,
}

impl NodeStats {
    /// Statistics of `features` over the pixels `mask` marks traversable.
    pub fn of_traversable(features: &FeatureMap, mask: &Mask) -> Result<Self> {
        check_same_size(features, mask)?;
        let channels = features.channels();
        let selected: Vec<usize> =
            mask.labels().iter().enumerate().filter(|(_, l)| **l == Label::Traversable).map(|(i, _)| i).collect();
        let mut mean = vec![0.0f32; channels];
        let mut std = vec![0.0f32; channels];
        if !selected.is_empty() {
            let n = selected.len() as f64;
            for c in 0..channels {
                let plane = features.channel(c);
                // Two passes in f64: exact enough for 10^6 pixels, no catastrophic cancellation.
                let mu = selected.iter().map(|&i| f64::from(plane[i])).sum::<f64>() / n;
                let var = selected.iter().map(|&i| (f64::from(plane[i]) - mu).powi(2)).sum::<f64>() / n;
                mean[c] = mu as f32;
                std[c] = var.sqrt() as f32;
            }
        }
        Ok(Self { mean, std, pixel_count: selected.len() })
    }
}

/// A subsample of a node's pixels: features (pixel-major, n×C) and their labels.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelSamples {
    channels: usize,
    features: Vec<f32>,
    labels: Vec<Label>,
}

impl PixelSamples {
    /// Draws up to `count` pixels without replacement, stratified: half from the
    /// traversable pixels and half from the rest, topping up from whichever group has
    /// more when the other runs short.
    pub fn draw(features: &FeatureMap, mask: &Mask, count: usize, rng: &mut dyn RngCore) -> Result<Self> {
        check_same_size(features, mask)?;
        let (positives, others): (Vec<usize>, Vec<usize>) =
            (0..mask.labels().len()).partition(|&i| mask.labels()[i] == Label::Traversable);
        let take_pos = (count / 2).max(count.saturating_sub(others.len())).min(positives.len());
        let take_other = (count - take_pos).min(others.len());
        let mut chosen = Vec::with_capacity(take_pos + take_other);
        for i in rand::seq::index::sample(rng, positives.len(), take_pos) {
            chosen.push(positives[i]);
        }
        for i in rand::seq::index::sample(rng, others.len(), take_other) {
            chosen.push(others[i]);
        }
        let channels = features.channels();
        let mut data = vec![0.0; chosen.len() * channels];
        for (row, &pixel) in chosen.iter().enumerate() {
            features.pixel_into(pixel, &mut data[row * channels..(row + 1) * channels]);
        }
        let labels = chosen.iter().map(|&p| mask.labels()[p]).collect();
        Ok(Self { channels, features: data, labels })
    }

    /// Wraps pixel-major features and labels; fails when their lengths disagree.
    pub fn new(channels: usize, features: Vec<f32>, labels: Vec<Label>) -> Result<Self> {
        if features.len() != labels.len() * channels {
            return Err(Error::shape(
                "pixel samples",
                format!("{} labels × {channels} channels", labels.len()),
                format!("{} feature values", features.len()),
            ));
        }
        Ok(Self { channels, features, labels })
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    pub fn len(&self) -> usize {
        self.labels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Pixel-major features, `len() × channels()`.
    pub fn features(&self) -> &[f32] {
        &self.features
    }

    pub fn labels(&self) -> &[Label] {
        &self.labels
    }

    /// Heap bytes held.
    pub fn bytes(&self) -> usize {
        self.features.len() * std::mem::size_of::<f32>() + self.labels.len()
    }
}

/// One image as a memory stores it: N(F, M, V) plus where and when it was seen.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImageNode {
    pub id: NodeId,
    /// Scene label from the walk (informational: memories must not use it).
    pub scene: String,
    pub world_from_base: Pose,
    /// Path length travelled since the start of the walk, metres.
    pub travel_m: f64,
    pub stats: NodeStats,
    pub samples: PixelSamples,
}

impl ImageNode {
    /// Approximate heap bytes this node holds.
    pub fn bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.scene.len()
            + (self.stats.mean.len() + self.stats.std.len()) * std::mem::size_of::<f32>()
            + self.samples.bytes()
    }
}

fn check_same_size(features: &FeatureMap, mask: &Mask) -> Result<()> {
    if features.width() != mask.width() || features.height() != mask.height() {
        return Err(Error::shape(
            "node (features vs mask)",
            format!("{}×{}", features.width(), features.height()),
            format!("{}×{}", mask.width(), mask.height()),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn toy() -> (FeatureMap, Mask) {
        // 2 channels on a 2×2 image; pixels 0 and 3 traversable.
        let features = FeatureMap::new(2, 2, 2, vec![1.0, 2.0, 3.0, 5.0, 10.0, 0.0, 0.0, 20.0]).unwrap();
        let mask = Mask::new(2, 2, vec![Label::Traversable, Label::Unknown, Label::NotTraversable, Label::Traversable])
            .unwrap();
        (features, mask)
    }

    #[test]
    fn stats_are_mean_and_population_std_of_traversable_pixels() {
        let (features, mask) = toy();
        let stats = NodeStats::of_traversable(&features, &mask).unwrap();
        // channel 0: {1, 5} → μ 3, σ 2; channel 1: {10, 20} → μ 15, σ 5.
        assert_eq!(stats.mean, vec![3.0, 15.0]);
        assert_eq!(stats.std, vec![2.0, 5.0]);
        assert_eq!(stats.pixel_count, 2);
    }

    #[test]
    fn empty_mask_gives_zero_stats() {
        let (features, _) = toy();
        let mask = Mask::filled(2, 2, Label::Unknown);
        let stats = NodeStats::of_traversable(&features, &mask).unwrap();
        assert_eq!(stats.pixel_count, 0);
        assert_eq!(stats.mean, vec![0.0, 0.0]);
    }

    #[test]
    fn samples_are_stratified_and_carry_their_features() {
        let (features, mask) = toy();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let samples = PixelSamples::draw(&features, &mask, 2, &mut rng).unwrap();
        assert_eq!(samples.len(), 2);
        let positives = samples.labels().iter().filter(|l| **l == Label::Traversable).count();
        assert_eq!(positives, 1);
        for (row, label) in samples.labels().iter().enumerate() {
            let f = &samples.features()[row * 2..row * 2 + 2];
            let expected: &[&[f32]] = match label {
                Label::Traversable => &[&[1.0, 10.0], &[5.0, 20.0]],
                Label::Unknown => &[&[2.0, 0.0]],
                Label::NotTraversable => &[&[3.0, 0.0]],
            };
            assert!(expected.contains(&f), "{f:?} is not a pixel labelled {label:?}");
        }
        // Asking for more than exists takes everything once.
        let all = PixelSamples::draw(&features, &mask, 10, &mut rng).unwrap();
        assert_eq!(all.len(), 4);
    }

    #[test]
    fn mismatched_mask_is_a_shape_error() {
        let (features, _) = toy();
        let mask = Mask::filled(3, 2, Label::Unknown);
        assert!(matches!(NodeStats::of_traversable(&features, &mask), Err(Error::Shape { .. })));
    }
}
