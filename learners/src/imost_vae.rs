//! `imost_vae`: the paper's inference network (Sec. III-D). A VAE encoder
//! (features → hidden → latent mean and log-variance), a decoder (latent → hidden →
//! features) and a head MLP (latent → hidden → 1, sigmoid). Loss
//! w1·MSE(X, X̂) on traversable pixels + w2·BCE(Y, Ŷ) on labelled pixels +
//! w3·KL(Z ‖ Ẑ), Ẑ = enc(dec(Z)), both diagonal Gaussians in closed form.
//! Prediction is head(enc mean(x)); the reconstruction error is
//! mean((x − dec(enc mean(x)))²) per pixel. The backends implement the tensor maths;
//! this module holds the config, the initial weights and the host-drawn ε.

use imost_core::config::{BuildContext, LearnerConfig};
use imost_core::error::{require_at_least, require_non_negative, require_positive};
use imost_core::init::LinearInit;
use imost_core::{ConfigError, Label, Learner};
use rand::{Rng, RngCore};

use crate::{BackendName, Network, NetworkLearner};

/// `kind = "imost_vae"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImostVaeConfig {
    /// Inference backend: "native" (default), "candle", "burn" or "tch".
    pub backend: BackendName,
    /// Hidden width of encoder and decoder. Default 64: above the 19–90 feature channels
    /// of the embedded and STEGO features, small enough for a 5 ms step.
    pub hidden: usize,
    /// Latent size. Default 16: a bottleneck well under the input width, so the
    /// reconstruction error separates unseen (non-traversable) features.
    pub latent: usize,
    /// Hidden width of the traversability head. Default 32.
    pub head_hidden: usize,
    /// w1, weight of the reconstruction loss. Default 1.0.
    pub w_reco: f32,
    /// w2, weight of the traversability BCE. Default 1.0.
    pub w_trav: f32,
    /// w3, weight of KL(Z ‖ enc(dec(Z))). Default 0.1: a regulariser, not the objective.
    pub w_kl: f32,
    /// Weight of unknown pixels as negatives in the BCE. Default 0: the paper trains on
    /// labelled pixels only (its FastSAM masks label every pixel).
    pub unknown_weight: f32,
    /// Adam learning rate. Default 1e-3.
    pub learning_rate: f64,
    /// Stored pixels drawn per node per step. Default 512: 8 nodes give 4096 rows a step.
    pub pixels_per_node: usize,
    /// Anomaly-aware prediction: when positive, the predicted traversability p of a
    /// pixel with reconstruction error r becomes p·exp(−r / anomaly_scale), so features
    /// unlike any traversable ground seen are not called traversable. Default 0 (off,
    /// the paper's prediction).
    pub anomaly_scale: f32,
}

impl Default for ImostVaeConfig {
    fn default() -> Self {
        Self {
            backend: BackendName::NATIVE,
            hidden: 64,
            latent: 16,
            head_hidden: 32,
            w_reco: 1.0,
            w_trav: 1.0,
            w_kl: 0.1,
            unknown_weight: 0.0,
            learning_rate: 1e-3,
            pixels_per_node: 512,
            anomaly_scale: 0.0,
        }
    }
}

/// Log-variances are clamped to ±this, so exp() stays finite.
pub const LOGVAR_LIMIT: f64 = 8.0;

/// The stacks' names in the weights file, in order.
pub const STACKS: [&str; 3] = ["encoder", "decoder", "head"];

impl ImostVaeConfig {
    /// Checks every parameter, naming the key at fault.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require_positive("learning_rate", self.learning_rate)?;
        for (key, value) in [("hidden", self.hidden), ("latent", self.latent), ("head_hidden", self.head_hidden)] {
            require_at_least(key, value, 1)?;
        }
        require_at_least("pixels_per_node", self.pixels_per_node, 1)?;
        for (key, value) in [
            ("w_reco", self.w_reco),
            ("w_trav", self.w_trav),
            ("w_kl", self.w_kl),
            ("unknown_weight", self.unknown_weight),
            ("anomaly_scale", self.anomaly_scale),
        ] {
            require_non_negative(key, f64::from(value))?;
        }
        Ok(())
    }

    /// A backend's `network` of this config as its learner, its predictions gated by
    /// the reconstruction error with `anomaly_scale`.
    pub fn learner<N: Network + 'static>(&self, network: N, backend: &'static str) -> Box<dyn Learner> {
        Box::new(NetworkLearner::new(network, backend, self.anomaly_scale))
    }

    /// Initial weights of encoder, decoder and head for `inputs` channels, the same on
    /// every backend.
    pub fn initial_weights(&self, inputs: usize, seed: u64) -> [Vec<LinearInit>; 3] {
        let (h, l) = (self.hidden, self.latent);
        [
            imost_core::init::mlp(seed, "learner.vae.encoder", &[inputs, h, 2 * l]),
            imost_core::init::mlp(seed, "learner.vae.decoder", &[l, h, inputs]),
            imost_core::init::mlp(seed, "learner.vae.head", &[l, self.head_hidden, 1]),
        ]
    }

    /// Per-row weights of the BCE: 1 for labelled rows, `unknown_weight` for unknown ones.
    pub fn bce_weights(&self, labels: &[Label]) -> Vec<f32> {
        labels.iter().map(|&l| if l == Label::Unknown { self.unknown_weight } else { 1.0 }).collect()
    }
}

/// Standard-normal ε for the reparameterisation, rows × latent, drawn by `rng`
/// (Box–Muller), so every backend samples the same latent codes.
pub fn draw_eps(rng: &mut dyn RngCore, rows: usize, latent: usize) -> Vec<f32> {
    (0..rows * latent)
        .map(|_| {
            let (u1, u2): (f32, f32) = (rng.random_range(f32::EPSILON..1.0), rng.random_range(0.0..1.0));
            (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
        })
        .collect()
}

#[imost_core::plugin(
    "imost_vae",
    "the paper's VAE + MLP head: reconstruction on traversable pixels, BCE on labelled ones, KL(Z‖enc(dec(Z)))"
)]
impl LearnerConfig for ImostVaeConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Learner>, ConfigError> {
        self.validate()?;
        require_at_least("feature channels", ctx.feature_channels, 1)?;
        crate::build("imost_vae", &self.backend, self, ctx.feature_channels, ctx.seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::gate_by_anomaly;

    #[test]
    fn config_errors_name_their_key() {
        let key = |c: ImostVaeConfig| c.validate().err().map(|e| e.key);
        assert_eq!(key(ImostVaeConfig { latent: 0, ..Default::default() }), Some("latent".into()));
        assert_eq!(key(ImostVaeConfig { w_kl: -1.0, ..Default::default() }), Some("w_kl".into()));
        assert_eq!(key(ImostVaeConfig { learning_rate: 0.0, ..Default::default() }), Some("learning_rate".into()));
        assert_eq!(key(ImostVaeConfig::default()), None);
    }

    #[test]
    fn the_anomaly_gate_only_lowers_poorly_reconstructed_pixels() {
        let mut p = vec![0.9, 0.9];
        gate_by_anomaly(ImostVaeConfig::default().anomaly_scale, &mut p, &[0.0, 5.0]);
        assert_eq!(p, vec![0.9, 0.9], "off by default");
        gate_by_anomaly(ImostVaeConfig { anomaly_scale: 1.0, ..Default::default() }.anomaly_scale, &mut p, &[0.0, 5.0]);
        assert_eq!(p[0], 0.9);
        assert!((p[1] - 0.9 * (-5.0f32).exp()).abs() < 1e-7);
    }

    #[test]
    fn eps_is_standard_normal_and_seeded() {
        let mut rng = imost_core::init::rng_for(0, "eps");
        let eps = draw_eps(&mut rng, 10_000, 2);
        let mean = eps.iter().sum::<f32>() / eps.len() as f32;
        let var = eps.iter().map(|e| (e - mean).powi(2)).sum::<f32>() / eps.len() as f32;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean}, var {var}");
        assert_eq!(draw_eps(&mut imost_core::init::rng_for(0, "eps"), 10_000, 2), eps);
    }
}
