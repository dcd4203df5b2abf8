//! `wvn_mlp`: WVN's learner (Frey et al. 2023), REFERENCE.md: MLP
//! Linear(d,256)–ReLU–Linear(256,32)–ReLU–Linear(32,1+d); output 0 through a sigmoid is
//! traversability, the rest reconstructs the input. Loss
//! w_trav·L_trav + w_reco·(mean reconstruction loss of the traversable samples), where
//! unlabelled samples enter L_trav as negatives weighted by (1 − confidence), and
//! confidence = 1 − clip((r − μ)/(2σ), 0, 1) from the reconstruction error r, with μ, σ
//! over the traversable samples of the batch.

use std::path::Path;

use candle_core::{D, DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use imost_core::config::{BuildContext, LearnerConfig};
use imost_core::error::{require_at_least, require_positive};
use imost_core::{ConfigError, FeatureMap, ImageNode, Label, Learner, ScoreMap, TrainReport};
use rand::RngCore;

use crate::Result;
use crate::batch::PixelBatch;
use crate::mlp::Mlp;

/// `kind = "wvn_mlp"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WvnMlpConfig {
    /// Inference backend. Default "candle" (the only one in this build).
    pub backend: String,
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
            backend: "candle".into(),
            hidden: vec![256, 32],
            learning_rate: 1e-3,
            w_trav: 0.03,
            w_reco: 0.5,
            pixels_per_node: 256,
        }
    }
}

#[typetag::serde(name = "wvn_mlp")]
impl LearnerConfig for WvnMlpConfig {
    fn build(&self, ctx: &BuildContext) -> std::result::Result<Box<dyn imost_core::Learner>, ConfigError> {
        crate::check_backend(&self.backend)?;
        require_positive("learning_rate", self.learning_rate)?;
        require_positive("w_trav", f64::from(self.w_trav))?;
        if !(self.w_reco.is_finite() && self.w_reco >= 0.0) {
            return Err(ConfigError::invalid("w_reco", format!("must be zero or positive, found {}", self.w_reco)));
        }
        require_at_least("pixels_per_node", self.pixels_per_node, 1)?;
        if let Some(i) = self.hidden.iter().position(|&h| h == 0) {
            return Err(ConfigError::invalid(format!("hidden[{i}]"), "widths must be at least 1, found 0"));
        }
        require_at_least("feature channels", ctx.feature_channels, 1)?;
        WvnMlp::new(self.clone(), ctx.feature_channels, ctx.seed)
            .map(|l| Box::new(l) as Box<dyn imost_core::Learner>)
            .map_err(|e| ConfigError::invalid("", format!("cannot build the learner: {e}")))
    }
}

imost_core::register_plugin!(
    Learner,
    "wvn_mlp",
    "WVN's MLP d–256–32–(1+d): traversability + reconstruction with confidence-weighted negatives"
);

/// WVN's MLP learner on candle.
#[derive(Debug)]
pub struct WvnMlp {
    config: WvnMlpConfig,
    inputs: usize,
    mlp: Mlp,
    optimiser: AdamW,
    device: Device,
}

impl WvnMlp {
    /// A learner for `inputs` feature channels, initialised from `seed`.
    pub fn new(config: WvnMlpConfig, inputs: usize, seed: u64) -> Result<Self> {
        let device = Device::Cpu;
        let mut widths = vec![inputs];
        widths.extend(&config.hidden);
        widths.push(1 + inputs);
        let mlp = Mlp::new("mlp", &imost_core::init::mlp(seed, "learner.wvn_mlp", &widths), &device)?;
        let optimiser =
            AdamW::new(mlp.vars(), ParamsAdamW { lr: config.learning_rate, weight_decay: 0.0, ..Default::default() })?;
        Ok(Self { config, inputs, mlp, optimiser, device })
    }

    /// Runs the network over all pixels; returns (traversability, reconstruction error).
    fn infer(&self, features: &FeatureMap) -> Result<(Vec<f32>, Vec<f32>)> {
        crate::batch::infer_chunked(features, self.inputs, &self.device, |x| {
            let out = self.mlp.forward(x)?;
            let trav = candle_nn::ops::sigmoid(&out.narrow(1, 0, 1)?.squeeze(1)?)?.to_vec1::<f32>()?;
            Ok((trav, reconstruction_error(&out, x)?.to_vec1::<f32>()?))
        })
    }

    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport> {
        let d = self.inputs;
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let target = pixels.indicator(|l| l == Label::Traversable);
        let positive: Vec<bool> = pixels.labels.iter().map(|&l| l == Label::Traversable).collect();
        let labelled: Vec<bool> = pixels.labels.iter().map(|&l| l != Label::Unknown).collect();
        let x = Tensor::from_slice(&pixels.features, (rows, d), &self.device)?;
        let out = self.mlp.forward(&x)?;
        let trav = candle_nn::ops::sigmoid(&out.narrow(1, 0, 1)?.squeeze(1)?)?;
        let reco_raw = reconstruction_error(&out, &x)?;
        let reco_values = reco_raw.to_vec1::<f32>()?;

        // Confidence from the traversable samples' reconstruction error (no gradient).
        let positives: Vec<f32> = reco_values.iter().zip(&positive).filter(|(_, p)| **p).map(|(r, _)| *r).collect();
        let (mu, sigma) = mean_std(&positives);
        let weights: Vec<f32> = reco_values
            .iter()
            .zip(&labelled)
            .map(|(&r, &is_labelled)| {
                if is_labelled || positives.is_empty() || sigma <= 0.0 {
                    1.0
                } else {
                    ((r - mu) / (2.0 * sigma)).clamp(0.0, 1.0)
                }
            })
            .collect();
        let weights = Tensor::from_vec(weights, rows, &self.device)?;
        let target = Tensor::from_vec(target, rows, &self.device)?;
        let loss_trav = ((trav - &target)?.sqr()? * weights)?.mean_all()?;
        // The target is 1 exactly on the traversable rows: it masks the reconstruction too.
        let loss_reco = if positives.is_empty() {
            Tensor::zeros((), DType::F32, &self.device)?
        } else {
            ((&reco_raw * &target)?.sum_all()? / positives.len() as f64)?
        };
        let loss = ((&loss_trav * f64::from(self.config.w_trav))? + (&loss_reco * f64::from(self.config.w_reco))?)?;
        let loss_value = loss.to_scalar::<f32>()?;
        if !loss_value.is_finite() {
            return Err(
                imost_core::Error::InvalidInput(format!("training loss is {loss_value}; refusing the update")).into()
            );
        }
        self.optimiser.backward_step(&loss)?;

        let node_losses = pixels.node_losses(batch, &reco_values);
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("trav", loss_trav.to_scalar::<f32>()?), ("reco", loss_reco.to_scalar::<f32>()?)],
            node_losses,
        })
    }
}

/// Mean squared reconstruction error per row: columns 1.. of `out` against `x`.
fn reconstruction_error(out: &Tensor, x: &Tensor) -> Result<Tensor> {
    let d = x.dim(1)?;
    Ok((out.narrow(1, 1, d)? - x)?.sqr()?.mean(D::Minus1)?)
}

fn mean_std(values: &[f32]) -> (f32, f32) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = values.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
    (mean as f32, var.sqrt() as f32)
}

impl Learner for WvnMlp {
    fn train_step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        if batch.is_empty() {
            return Err(imost_core::Error::InvalidInput("training batch is empty".into()));
        }
        self.step(batch, rng).map_err(Into::into)
    }

    fn predict(&self, features: &FeatureMap) -> imost_core::Result<ScoreMap> {
        let (trav, _) = self.infer(features).map_err(imost_core::Error::from)?;
        ScoreMap::new(features.width(), features.height(), trav)
    }

    fn reconstruction_error(&self, features: &FeatureMap) -> imost_core::Result<ScoreMap> {
        let (_, reco) = self.infer(features).map_err(imost_core::Error::from)?;
        ScoreMap::new(features.width(), features.height(), reco)
    }

    fn save(&self, path: &Path) -> imost_core::Result<()> {
        crate::mlp::save(&[&self.mlp], path)
    }

    fn load(&mut self, path: &Path) -> imost_core::Result<()> {
        crate::mlp::load(&[&self.mlp], path, &self.device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{toy_node, two_pixel_map};
    use imost_core::init::rng_for;
    use imost_core::node::PixelSamples;

    fn learner(seed: u64) -> WvnMlp {
        WvnMlp::new(WvnMlpConfig { learning_rate: 1e-2, ..Default::default() }, 2, seed).unwrap()
    }

    #[test]
    fn loss_falls_and_the_toy_problem_is_learnt() {
        let nodes: Vec<ImageNode> = (0..4).map(toy_node).collect();
        let batch: Vec<&ImageNode> = nodes.iter().collect();
        let mut model = learner(0);
        let mut rng = rng_for(0, "steps");
        let first = model.train_step(&batch, &mut rng).unwrap().loss;
        let mut last = first;
        for _ in 0..300 {
            last = model.train_step(&batch, &mut rng).unwrap().loss;
        }
        assert!(last < 0.5 * first, "loss {first} → {last}");
        let scores = model.predict(&two_pixel_map()).unwrap();
        assert!(scores.values()[0] > 0.7 && scores.values()[1] < 0.3, "{:?}", scores.values());
        let reco = model.reconstruction_error(&two_pixel_map()).unwrap();
        assert!(reco.values()[0] < reco.values()[1], "traversable features reconstruct better: {:?}", reco.values());
    }

    #[test]
    fn same_seed_same_model_and_node_losses_are_reported() {
        let nodes: Vec<ImageNode> = (0..2).map(toy_node).collect();
        let batch: Vec<&ImageNode> = nodes.iter().collect();
        let run = || {
            let mut model = learner(5);
            let mut rng = rng_for(5, "steps");
            let report = (0..5).map(|_| model.train_step(&batch, &mut rng).unwrap()).last().unwrap();
            (report, model.predict(&two_pixel_map()).unwrap())
        };
        let (a, pa) = run();
        let (b, pb) = run();
        assert_eq!(a, b);
        assert_eq!(pa, pb);
        assert_eq!(a.node_losses.iter().map(|(id, _)| *id).collect::<Vec<_>>(), vec![0, 1]);
        assert!(a.node_losses.iter().all(|(_, l)| l.is_finite() && *l >= 0.0));
    }

    #[test]
    fn save_load_round_trips_and_refuses_other_shapes() {
        let nodes = [toy_node(0)];
        let batch: Vec<&ImageNode> = nodes.iter().collect();
        let mut trained = learner(1);
        let mut rng = rng_for(1, "steps");
        for _ in 0..20 {
            trained.train_step(&batch, &mut rng).unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        trained.save(&path).unwrap();
        let mut fresh = learner(2);
        assert_ne!(fresh.predict(&two_pixel_map()).unwrap(), trained.predict(&two_pixel_map()).unwrap());
        fresh.load(&path).unwrap();
        assert_eq!(fresh.predict(&two_pixel_map()).unwrap(), trained.predict(&two_pixel_map()).unwrap());

        let mut wider = WvnMlp::new(WvnMlpConfig::default(), 3, 0).unwrap();
        let before = wider.predict(&FeatureMap::zeros(3, 1, 1)).unwrap();
        let message = wider.load(&path).unwrap_err().to_string();
        assert!(message.contains("expected") && message.contains("found"), "{message}");
        assert_eq!(wider.predict(&FeatureMap::zeros(3, 1, 1)).unwrap(), before, "a refused load changes nothing");
    }

    #[test]
    fn nan_input_and_wrong_channels_are_errors() {
        let model = learner(0);
        let nan = FeatureMap::new(2, 1, 1, vec![f32::NAN, 0.0]).unwrap();
        assert!(model.predict(&nan).unwrap_err().to_string().contains("non-finite"));
        assert!(model.predict(&FeatureMap::zeros(3, 1, 1)).unwrap_err().to_string().contains("expected 2 channels"));
        let mut node = toy_node(0);
        let mut features = node.samples.features().to_vec();
        features[0] = f32::NAN;
        node.samples = PixelSamples::new(2, features, node.samples.labels().to_vec()).unwrap();
        let mut model = WvnMlp::new(WvnMlpConfig { pixels_per_node: 1000, ..Default::default() }, 2, 0).unwrap();
        assert!(model.train_step(&[&node], &mut rng_for(0, "x")).is_err());
    }

    #[test]
    fn config_errors_name_their_key() {
        let ctx = BuildContext { seed: 0, feature_channels: 4 };
        let bad = |config: WvnMlpConfig| config.build(&ctx).err().map(|e| e.key);
        assert_eq!(bad(WvnMlpConfig { learning_rate: -1.0, ..Default::default() }), Some("learning_rate".into()));
        assert_eq!(bad(WvnMlpConfig { hidden: vec![8, 0], ..Default::default() }), Some("hidden[1]".into()));
        let message = WvnMlpConfig { backend: "tch".into(), ..Default::default() }.build(&ctx).err().unwrap().message;
        assert!(message.contains("built without the `tch` backend"), "{message}");
    }
}
