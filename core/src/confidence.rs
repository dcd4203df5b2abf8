//! Confidence from the learner's reconstruction error (issue 18, WVN's rule).
//!
//! The VAE learns to reconstruct traversable features only (paper Sec. III-D), so a
//! pixel it reconstructs badly is unlike any ground the robot walked on. The error r is
//! calibrated online on the memory's own traversable pixels: with μ and σ of r there,
//! confidence = 1 − clip((r − μ − s·σ) / (k·σ), 0, 1), s = 0 being WVN's rule. A pixel as
//! familiar as the ground walked on scores 1; one s + k standard deviations worse, or
//! more, scores 0. Because μ and σ come
//! from the run itself, k means the same on every walk, extractor and backend, where an
//! absolute scale does not.

use rand::RngCore;

use crate::error::{ConfigError, Result, require_at_least, require_non_negative, require_positive};
use crate::features::FeatureMap;
use crate::learner::Learner;
use crate::mask::{Label, ScoreMap};
use crate::memory::Memory;

/// The `[confidence]` table of a variant.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConfidenceConfig {
    /// Width of the fall from 1 to 0, in standard deviations of r on the memory's
    /// traversable pixels. Default 2, WVN's.
    pub k: f64,
    /// Standard deviations of r above its mean where the fall starts, so that most of
    /// the ground walked on keeps confidence 1. Default 0, WVN's.
    pub start: f64,
    /// Report traversability × confidence as the prediction (the gated map) instead of
    /// the learner's traversability. Default false: the paper's prediction; the other
    /// map is reported beside it either way.
    pub gate: bool,
    /// Memory nodes drawn (with the memory's own sampling, from a generator of its own)
    /// to calibrate on. Default 32.
    pub calibration_nodes: usize,
}

impl Default for ConfidenceConfig {
    fn default() -> Self {
        Self { k: 2.0, start: 0.0, gate: false, calibration_nodes: 32 }
    }
}

/// Where confidence falls from 1 to 0: from μ + start·σ over k·σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    pub start: f64,
    pub k: f64,
}

impl ConfidenceConfig {
    pub fn ramp(&self) -> Ramp {
        Ramp { start: self.start, k: self.k }
    }

    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        require_positive("k", self.k)?;
        require_non_negative("start", self.start)?;
        require_at_least("calibration_nodes", self.calibration_nodes, 1)
    }
}

/// μ and σ of the reconstruction error over the traversable pixels calibrated on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    pub mean: f64,
    pub std: f64,
    /// Pixels the statistics are over.
    pub pixels: u64,
}

impl Calibration {
    /// The statistics of `errors`; `None` when there are none or one is not finite.
    pub fn of(errors: &[f32]) -> Option<Self> {
        if errors.is_empty() || errors.iter().any(|r| !r.is_finite()) {
            return None;
        }
        let n = errors.len() as f64;
        let mean = errors.iter().map(|&r| f64::from(r)).sum::<f64>() / n;
        let var = errors.iter().map(|&r| (f64::from(r) - mean).powi(2)).sum::<f64>() / n;
        Some(Self { mean, std: var.sqrt(), pixels: errors.len() as u64 })
    }

    /// Confidence of a pixel with reconstruction error `r`, in [0, 1]. A σ of 0 (every
    /// calibration pixel reconstructed alike) makes it a step at μ.
    pub fn confidence(&self, r: f32, ramp: Ramp) -> f32 {
        let excess = f64::from(r) - self.mean - ramp.start * self.std;
        let spread = ramp.k * self.std;
        let scaled = if spread > 0.0 {
            excess / spread
        } else if excess > 0.0 {
            1.0
        } else {
            0.0
        };
        (1.0 - scaled.clamp(0.0, 1.0)) as f32
    }

    /// The confidence map of a reconstruction-error map.
    pub fn confidence_map(&self, errors: &ScoreMap, ramp: Ramp) -> Result<ScoreMap> {
        let values = errors.values().iter().map(|&r| self.confidence(r, ramp)).collect();
        ScoreMap::new(errors.width(), errors.height(), values)
    }
}

/// Calibrates on the traversable pixels of `nodes` memory nodes: the learner's
/// reconstruction error of each stored traversable pixel. `None` while the memory is
/// empty or holds no traversable pixel.
pub fn calibrate(
    memory: &dyn Memory,
    learner: &dyn Learner,
    nodes: usize,
    rng: &mut dyn RngCore,
) -> Result<Option<Calibration>> {
    let batch = memory.sample(nodes, rng);
    let Some(channels) = batch.first().map(|n| n.samples.channels()) else {
        return Ok(None);
    };
    // The traversable samples' rows, as one 1 × n map.
    let mut rows: Vec<&[f32]> = Vec::new();
    for node in &batch {
        let samples = &node.samples;
        if samples.channels() != channels {
            return Err(crate::Error::shape("calibration nodes", channels, samples.channels()));
        }
        let features = samples.features();
        for (i, label) in samples.labels().iter().enumerate() {
            if *label == Label::Traversable {
                rows.push(&features[i * channels..(i + 1) * channels]);
            }
        }
    }
    if rows.is_empty() {
        return Ok(None);
    }
    let map = FeatureMap::from_pixel_rows(channels, rows.into_iter())?;
    let errors = learner.reconstruction_error(&map)?;
    Ok(Calibration::of(errors.values()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_falls_from_one_at_the_mean_to_zero_k_sigmas_above() {
        let calibration = Calibration::of(&[1.0, 3.0]).unwrap();
        assert_eq!((calibration.mean, calibration.std, calibration.pixels), (2.0, 1.0, 2));
        let k = Ramp { start: 0.0, k: 2.0 };
        assert_eq!(calibration.confidence(0.5, k), 1.0, "better reconstructed than the ground walked on");
        assert_eq!(calibration.confidence(2.0, k), 1.0);
        assert!((calibration.confidence(3.0, k) - 0.5).abs() < 1e-6);
        assert_eq!(calibration.confidence(4.0, k), 0.0);
        assert_eq!(calibration.confidence(40.0, k), 0.0);
        // A smaller k is stricter.
        assert!(calibration.confidence(3.0, Ramp { k: 1.0, ..k }) < calibration.confidence(3.0, k));
        // A start of one σ shifts the fall: 1 up to μ + σ, 0.5 at μ + 2σ.
        let late = Ramp { start: 1.0, ..k };
        assert_eq!(calibration.confidence(3.0, late), 1.0);
        assert!((calibration.confidence(4.0, late) - 0.5).abs() < 1e-6);
        assert_eq!(calibration.confidence(5.0, late), 0.0);
        let flat = Calibration::of(&[2.0, 2.0]).unwrap();
        assert_eq!((flat.confidence(2.0, k), flat.confidence(2.1, k)), (1.0, 0.0));
    }

    #[test]
    fn nothing_to_calibrate_on_is_none() {
        assert_eq!(Calibration::of(&[]), None);
        assert_eq!(Calibration::of(&[1.0, f32::NAN]), None);
    }

    #[test]
    fn absurd_settings_name_their_key() {
        let key = |config: ConfidenceConfig| config.validate().err().map(|e| e.key);
        assert_eq!(key(ConfidenceConfig { k: 0.0, ..Default::default() }), Some("k".into()));
        assert_eq!(key(ConfidenceConfig { start: -1.0, ..Default::default() }), Some("start".into()));
        assert_eq!(
            key(ConfidenceConfig { calibration_nodes: 0, ..Default::default() }),
            Some("calibration_nodes".into())
        );
        assert_eq!(key(ConfidenceConfig::default()), None);
    }
}
