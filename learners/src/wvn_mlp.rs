//! `wvn_mlp`: WVN's learner (Frey et al. 2023), REFERENCE.md: MLP
//! Linear(d,256)–ReLU–Linear(256,32)–ReLU–Linear(32,1+d); output 0 through a sigmoid is
//! traversability, the rest reconstructs the input. Loss
//! w_trav·L_trav + w_reco·(mean reconstruction loss of the traversable samples), where
//! unlabelled samples enter L_trav as negatives weighted by (1 − confidence), and
//! confidence = 1 − clip((r − μ)/(2σ), 0, 1) from the reconstruction error r, with μ, σ
//! over the traversable samples of the batch. The backends implement the tensor maths;
//! this module holds the config, the initial weights and the host-side confidence.

use imost_core::config::{BuildContext, LearnerConfig};
use imost_core::error::{require_at_least, require_non_negative, require_positive};
use imost_core::init::LinearInit;
use imost_core::{ConfigError, Label, Learner};

use crate::{BackendName, Network, NetworkLearner};

/// `kind = "wvn_mlp"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WvnMlpConfig {
    /// Inference backend: "native" (default), "candle", "burn" or "tch".
    pub backend: BackendName,
    /// Hidden widths. Default [256, 32], WVN's.
    pub hidden: Vec<usize>,
    /// Adam learning rate. Default 1e-3, WVN's.
    pub learning_rate: f64,
    /// Weight of the traversability loss. Default 0.03, WVN's.
    pub w_trav: f32,
    /// Weight of the reconstruction loss. Default 0.5, WVN's.
    pub w_reco: f32,
    /// Stored pixels drawn per node per step. Default 256: 8 nodes give 2048 rows a step.
    pub pixels_per_node: usize,
}

impl Default for WvnMlpConfig {
    fn default() -> Self {
        Self {
            backend: BackendName::NATIVE,
            hidden: vec![256, 32],
            learning_rate: 1e-3,
            w_trav: 0.03,
            w_reco: 0.5,
            pixels_per_node: 256,
        }
    }
}

/// The single stack's name in the weights file.
pub const STACK: &str = "mlp";

impl WvnMlpConfig {
    /// Checks every parameter, naming the key at fault.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_positive("learning_rate", self.learning_rate)?;
        require_positive("w_trav", f64::from(self.w_trav))?;
        require_non_negative("w_reco", f64::from(self.w_reco))?;
        require_at_least("pixels_per_node", self.pixels_per_node, 1)?;
        if let Some(i) = self.hidden.iter().position(|&h| h == 0) {
            return Err(ConfigError::invalid(format!("hidden[{i}]"), "widths must be at least 1, found 0"));
        }
        Ok(())
    }

    /// A backend's `network` of this config as its learner (WVN gates nothing).
    pub fn learner<N: Network + 'static>(&self, network: N, backend: &'static str) -> Box<dyn Learner> {
        Box::new(NetworkLearner::new(network, backend, 0.0))
    }

    /// Initial weights for `inputs` channels, the same on every backend.
    pub fn initial_weights(&self, inputs: usize, seed: u64) -> Vec<LinearInit> {
        let mut widths = vec![inputs];
        widths.extend(&self.hidden);
        widths.push(1 + inputs);
        imost_core::init::mlp(seed, "learner.wvn_mlp", &widths)
    }
}

#[imost_core::plugin(
    "wvn_mlp",
    "WVN's MLP d–256–32–(1+d): traversability + reconstruction with confidence-weighted negatives"
)]
impl LearnerConfig for WvnMlpConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Learner>, ConfigError> {
        self.validate()?;
        require_at_least("feature channels", ctx.feature_channels, 1)?;
        crate::build("wvn_mlp", &self.backend, self, ctx.feature_channels, ctx.seed)
    }
}

/// Per-row weights of the traversability loss: 1 for labelled rows, and for unknown
/// rows (WVN's negatives) clip((r − μ)/(2σ), 0, 1) = 1 − confidence, where μ, σ are the
/// mean and standard deviation of `reconstruction` over the traversable rows.
pub fn negative_weights(reconstruction: &[f32], labels: &[Label]) -> Vec<f32> {
    let positives: Vec<f64> = reconstruction
        .iter()
        .zip(labels)
        .filter(|(_, l)| **l == Label::Traversable)
        .map(|(&r, _)| f64::from(r))
        .collect();
    let n = positives.len() as f64;
    let mu = positives.iter().sum::<f64>() / n.max(1.0);
    let sigma = (positives.iter().map(|r| (r - mu).powi(2)).sum::<f64>() / n.max(1.0)).sqrt();
    reconstruction
        .iter()
        .zip(labels)
        .map(|(&r, &label)| {
            if label != Label::Unknown || positives.is_empty() || sigma <= 0.0 {
                1.0
            } else {
                ((f64::from(r) - mu) / (2.0 * sigma)).clamp(0.0, 1.0) as f32
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn negatives_are_weighted_by_how_badly_they_reconstruct() {
        use Label::*;
        // Traversable errors 1 and 3: μ = 2, σ = 1.
        let w = negative_weights(
            &[1.0, 3.0, 2.0, 3.0, 10.0, 0.0],
            &[Traversable, Traversable, Unknown, Unknown, Unknown, NotTraversable],
        );
        assert_eq!(w, vec![1.0, 1.0, 0.0, 0.5, 1.0, 1.0]);
    }

    #[test]
    fn config_errors_name_their_key() {
        let bad = |config: WvnMlpConfig| config.validate().err().map(|e| e.key);
        assert_eq!(bad(WvnMlpConfig { learning_rate: -1.0, ..Default::default() }), Some("learning_rate".into()));
        assert_eq!(bad(WvnMlpConfig { hidden: vec![8, 0], ..Default::default() }), Some("hidden[1]".into()));
        assert_eq!(bad(WvnMlpConfig { pixels_per_node: 0, ..Default::default() }), Some("pixels_per_node".into()));
        assert_eq!(bad(WvnMlpConfig::default()), None);
    }

    #[test]
    fn initial_weights_have_wvn_widths() {
        let layers = WvnMlpConfig::default().initial_weights(90, 0);
        let widths: Vec<(usize, usize)> = layers.iter().map(|l| (l.inputs, l.outputs)).collect();
        assert_eq!(widths, vec![(90, 256), (256, 32), (32, 91)]);
    }
}
