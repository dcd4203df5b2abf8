//! `imost_vae`: the paper's inference network (Sec. III-D) on candle. A VAE encoder
//! (features → hidden → latent mean and log-variance), a decoder (latent → hidden →
//! features) and a head MLP (latent → hidden → 1, sigmoid). Loss
//! w1·MSE(X, X̂) on traversable pixels + w2·BCE(Y, Ŷ) on labelled pixels +
//! w3·KL(Z ‖ Ẑ), Ẑ = enc(dec(Z)), both diagonal Gaussians in closed form.
//! Prediction is head(enc mean(x)); the reconstruction error is
//! mean((x − dec(enc mean(x)))²) per pixel.

use std::path::Path;

use candle_core::{D, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use imost_core::config::{BuildContext, LearnerConfig};
use imost_core::error::{require_at_least, require_positive};
use imost_core::{ConfigError, FeatureMap, ImageNode, Label, Learner, ScoreMap, TrainReport};
use rand::{Rng, RngCore};

use crate::Result;
use crate::batch::PixelBatch;
use crate::mlp::Mlp;

/// `kind = "imost_vae"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImostVaeConfig {
    /// Inference backend. Default "candle".
    pub backend: String,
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
}

impl Default for ImostVaeConfig {
    fn default() -> Self {
        Self {
            backend: "candle".into(),
            hidden: 64,
            latent: 16,
            head_hidden: 32,
            w_reco: 1.0,
            w_trav: 1.0,
            w_kl: 0.1,
            unknown_weight: 0.0,
            learning_rate: 1e-3,
            pixels_per_node: 512,
        }
    }
}

#[typetag::serde(name = "imost_vae")]
impl LearnerConfig for ImostVaeConfig {
    fn build(&self, ctx: &BuildContext) -> std::result::Result<Box<dyn Learner>, ConfigError> {
        crate::check_backend(&self.backend)?;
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
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfigError::invalid(key, format!("must be zero or positive, found {value}")));
            }
        }
        require_at_least("feature channels", ctx.feature_channels, 1)?;
        ImostVae::new(self.clone(), ctx.feature_channels, ctx.seed)
            .map(|l| Box::new(l) as Box<dyn Learner>)
            .map_err(|e| ConfigError::invalid("", format!("cannot build the learner: {e}")))
    }
}

imost_core::register_plugin!(
    Learner,
    "imost_vae",
    "the paper's VAE + MLP head: reconstruction on traversable pixels, BCE on labelled ones, KL(Z‖enc(dec(Z)))"
);

/// Log-variances are clamped to ±this, so exp() stays finite.
const LOGVAR_LIMIT: f64 = 8.0;

/// The IMOST VAE learner on candle.
#[derive(Debug)]
pub struct ImostVae {
    config: ImostVaeConfig,
    inputs: usize,
    encoder: Mlp,
    decoder: Mlp,
    head: Mlp,
    optimiser: AdamW,
    device: Device,
}

impl ImostVae {
    /// A learner for `inputs` channels, initialised from `seed`.
    pub fn new(config: ImostVaeConfig, inputs: usize, seed: u64) -> Result<Self> {
        let device = Device::Cpu;
        let (h, l) = (config.hidden, config.latent);
        let encoder =
            Mlp::new("encoder", &imost_core::init::mlp(seed, "learner.vae.encoder", &[inputs, h, 2 * l]), &device)?;
        let decoder =
            Mlp::new("decoder", &imost_core::init::mlp(seed, "learner.vae.decoder", &[l, h, inputs]), &device)?;
        let head =
            Mlp::new("head", &imost_core::init::mlp(seed, "learner.vae.head", &[l, config.head_hidden, 1]), &device)?;
        let mut vars = encoder.vars();
        vars.extend(decoder.vars());
        vars.extend(head.vars());
        let optimiser =
            AdamW::new(vars, ParamsAdamW { lr: config.learning_rate, weight_decay: 0.0, ..Default::default() })?;
        Ok(Self { config, inputs, encoder, decoder, head, optimiser, device })
    }

    /// Latent mean and log-variance of rows `x`.
    fn encode(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let out = self.encoder.forward(x)?;
        let l = self.config.latent;
        let logvar = out.narrow(1, l, l)?.clamp(-LOGVAR_LIMIT, LOGVAR_LIMIT)?;
        Ok((out.narrow(1, 0, l)?, logvar))
    }

    fn infer(&self, features: &FeatureMap) -> Result<(Vec<f32>, Vec<f32>)> {
        crate::batch::infer_chunked(features, self.inputs, &self.device, |x| {
            let (mu, _) = self.encode(x)?;
            let trav = candle_nn::ops::sigmoid(&self.head.forward(&mu)?.squeeze(1)?)?.to_vec1::<f32>()?;
            let reco = (self.decoder.forward(&mu)? - x)?.sqr()?.mean(D::Minus1)?.to_vec1::<f32>()?;
            Ok((trav, reco))
        })
    }

    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport> {
        let (d, l) = (self.inputs, self.config.latent);
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = Tensor::from_slice(&pixels.features, (rows, d), &self.device)?;
        let (mu, logvar) = self.encode(&x)?;
        // Reparameterisation with ε drawn from the step's seeded RNG (Box–Muller).
        let eps: Vec<f32> = (0..rows * l)
            .map(|_| {
                let (u1, u2): (f32, f32) = (rng.random_range(f32::EPSILON..1.0), rng.random_range(0.0..1.0));
                (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
            })
            .collect();
        let eps = Tensor::from_vec(eps, (rows, l), &self.device)?;
        let z = (&mu + ((&logvar * 0.5)?.exp()? * eps)?)?;
        let x_hat = self.decoder.forward(&z)?;

        let positive = Tensor::from_vec(pixels.indicator(|l| l == Label::Traversable), rows, &self.device)?;
        let positives = pixels.labels.iter().filter(|&&l| l == Label::Traversable).count();
        let reco_rows = (&x_hat - &x)?.sqr()?.mean(D::Minus1)?;
        let loss_reco = if positives > 0 {
            ((&reco_rows * &positive)?.sum_all()? / positives as f64)?
        } else {
            Tensor::new(0f32, &self.device)?
        };

        // BCE on labelled rows (unknown rows as weighted negatives when configured).
        let unknown = self.config.unknown_weight;
        let weights: Vec<f32> =
            pixels.labels.iter().map(|&l| if l == Label::Unknown { unknown } else { 1.0 }).collect();
        let weight_sum: f32 = weights.iter().sum();
        let weights = Tensor::from_vec(weights, rows, &self.device)?;
        let logits = self.head.forward(&z)?.squeeze(1)?;
        // Stable BCE with logits: max(s, 0) − s·y + log(1 + e^−|s|).
        let bce = ((logits.relu()? - (&logits * &positive)?)? + ((logits.abs()?.neg()?.exp()? + 1.0)?.log()?))?;
        let loss_trav = if weight_sum > 0.0 {
            ((bce * &weights)?.sum_all()? / f64::from(weight_sum))?
        } else {
            Tensor::new(0f32, &self.device)?
        };

        // KL(Z ‖ Ẑ) with Ẑ = enc(dec(Z)): Σ_latent log(σ̂/σ) + (σ² + (μ − μ̂)²)/(2σ̂²) − ½.
        let (mu_hat, logvar_hat) = self.encode(&x_hat)?;
        let kl = (((&logvar_hat - &logvar)? * 0.5)?
            + ((logvar.exp()? + (&mu - &mu_hat)?.sqr()?)? / (logvar_hat.exp()? * 2.0)?)?)?
            .affine(1.0, -0.5)?
            .sum(D::Minus1)?
            .mean_all()?;

        let loss = (((&loss_reco * f64::from(self.config.w_reco))? + (&loss_trav * f64::from(self.config.w_trav))?)?
            + (&kl * f64::from(self.config.w_kl))?)?;
        let loss_value = loss.to_scalar::<f32>()?;
        if !loss_value.is_finite() {
            return Err(
                imost_core::Error::InvalidInput(format!("training loss is {loss_value}; refusing the update")).into()
            );
        }
        self.optimiser.backward_step(&loss)?;
        let node_losses = pixels.node_losses(batch, &reco_rows.to_vec1::<f32>()?);
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![
                ("reco", loss_reco.to_scalar::<f32>()?),
                ("trav", loss_trav.to_scalar::<f32>()?),
                ("kl", kl.to_scalar::<f32>()?),
            ],
            node_losses,
        })
    }
}

impl Learner for ImostVae {
    fn train_step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        self.step(batch, rng).map_err(Into::into)
    }

    fn predict(&self, features: &FeatureMap) -> imost_core::Result<ScoreMap> {
        let (trav, _) = self.infer(features)?;
        ScoreMap::new(features.width(), features.height(), trav)
    }

    fn reconstruction_error(&self, features: &FeatureMap) -> imost_core::Result<ScoreMap> {
        let (_, reco) = self.infer(features)?;
        ScoreMap::new(features.width(), features.height(), reco)
    }

    fn save(&self, path: &Path) -> imost_core::Result<()> {
        crate::mlp::save(&[&self.encoder, &self.decoder, &self.head], path)
    }

    fn load(&mut self, path: &Path) -> imost_core::Result<()> {
        crate::mlp::load(&[&self.encoder, &self.decoder, &self.head], path, &self.device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{toy_node, two_pixel_map};
    use imost_core::init::rng_for;

    fn learner(seed: u64) -> ImostVae {
        ImostVae::new(ImostVaeConfig { learning_rate: 5e-3, ..Default::default() }, 2, seed).unwrap()
    }

    #[test]
    fn loss_falls_and_the_toy_problem_is_learnt() {
        let nodes: Vec<ImageNode> = (0..4).map(toy_node).collect();
        let batch: Vec<&ImageNode> = nodes.iter().collect();
        let mut model = learner(0);
        let mut rng = rng_for(0, "steps");
        let first = model.train_step(&batch, &mut rng).unwrap();
        let mut last = first.clone();
        for _ in 0..300 {
            last = model.train_step(&batch, &mut rng).unwrap();
        }
        assert!(last.loss < 0.5 * first.loss, "loss {} → {}", first.loss, last.loss);
        assert_eq!(last.terms.iter().map(|t| t.0).collect::<Vec<_>>(), vec!["reco", "trav", "kl"]);
        let scores = model.predict(&two_pixel_map()).unwrap();
        assert!(scores.values()[0] > 0.8 && scores.values()[1] < 0.2, "{:?}", scores.values());
        // Only traversable features are reconstructed: features far from them are anomalies.
        let probe = FeatureMap::new(2, 1, 2, vec![1.0, 4.0, 0.0, -3.0]).unwrap();
        let reco = model.reconstruction_error(&probe).unwrap();
        assert!(reco.values()[0] < 0.05 && reco.values()[1] > 10.0 * reco.values()[0], "{:?}", reco.values());
        assert!(last.node_losses.iter().all(|(_, l)| l.is_finite()));
    }

    #[test]
    fn same_seed_same_model_and_save_load_round_trips() {
        let nodes: Vec<ImageNode> = (0..2).map(toy_node).collect();
        let batch: Vec<&ImageNode> = nodes.iter().collect();
        let run = || {
            let mut model = learner(5);
            let mut rng = rng_for(5, "steps");
            let report = (0..5).map(|_| model.train_step(&batch, &mut rng).unwrap()).last().unwrap();
            (report, model)
        };
        let ((a, model_a), (b, _)) = (run(), run());
        assert_eq!(a, b);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("vae.safetensors");
        model_a.save(&path).unwrap();
        let mut fresh = learner(9);
        fresh.load(&path).unwrap();
        assert_eq!(fresh.predict(&two_pixel_map()).unwrap(), model_a.predict(&two_pixel_map()).unwrap());
        let mut other = ImostVae::new(ImostVaeConfig::default(), 3, 0).unwrap();
        assert!(other.load(&path).unwrap_err().to_string().contains("expected"));
    }

    #[test]
    fn bad_input_and_config_are_errors() {
        let model = learner(0);
        assert!(model.predict(&FeatureMap::new(2, 1, 1, vec![f32::NAN, 0.0]).unwrap()).is_err());
        assert!(model.predict(&FeatureMap::zeros(3, 1, 1)).is_err());
        let ctx = BuildContext { seed: 0, feature_channels: 4 };
        let key = |c: ImostVaeConfig| c.build(&ctx).err().map(|e| e.key);
        assert_eq!(key(ImostVaeConfig { latent: 0, ..Default::default() }), Some("latent".into()));
        assert_eq!(key(ImostVaeConfig { w_kl: -1.0, ..Default::default() }), Some("w_kl".into()));
        assert_eq!(key(ImostVaeConfig { learning_rate: 0.0, ..Default::default() }), Some("learning_rate".into()));
    }
}
