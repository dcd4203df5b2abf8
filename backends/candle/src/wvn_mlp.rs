//! `wvn_mlp` on candle: WVN's MLP (defined in `imost_learners::wvn_mlp`).

use candle_core::{D, DType, Device, Tensor};
use imost_core::{FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss, infer_chunked};
use imost_learners::weights::WeightStack;
use imost_learners::{Network, OptimiserState, WvnMlpConfig, wvn_mlp};
use rand::RngCore;

use crate::Result;
use crate::adam::Adam;
use crate::mlp::Mlp;

/// WVN's MLP learner on candle.
#[derive(Debug)]
pub struct WvnMlp {
    config: WvnMlpConfig,
    inputs: usize,
    mlp: Mlp,
    optimiser: Adam,
    device: Device,
}

impl WvnMlp {
    /// A learner for `inputs` feature channels, initialised from `seed`.
    pub fn new(config: WvnMlpConfig, inputs: usize, seed: u64) -> Result<Self> {
        let device = Device::Cpu;
        let mlp = Mlp::new(wvn_mlp::STACK, &config.initial_weights(inputs, seed), &device)?;
        let optimiser = Adam::new(mlp.vars(), config.learning_rate)?;
        Ok(Self { config, inputs, mlp, optimiser, device })
    }

    fn train(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport> {
        let d = self.inputs;
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = Tensor::from_slice(&pixels.features, (rows, d), &self.device)?;
        let out = self.mlp.forward(&x)?;
        let trav = candle_nn::ops::sigmoid(&out.narrow(1, 0, 1)?.squeeze(1)?)?;
        let reco = reconstruction_error(&out, &x)?;
        let reco_values = reco.to_vec1::<f32>()?;
        let weights = Tensor::from_vec(wvn_mlp::negative_weights(&reco_values, &pixels.labels), rows, &self.device)?;
        let target = Tensor::from_vec(pixels.indicator(|l| l == Label::Traversable), rows, &self.device)?;
        let loss_trav = ((trav - &target)?.sqr()? * weights)?.mean_all()?;
        // The target is 1 exactly on the traversable rows: it masks the reconstruction too.
        let positives = pixels.positives();
        let loss_reco = if positives == 0 {
            Tensor::zeros((), DType::F32, &self.device)?
        } else {
            ((&reco * &target)?.sum_all()? / positives as f64)?
        };
        let loss = ((&loss_trav * f64::from(self.config.w_trav))? + (&loss_reco * f64::from(self.config.w_reco))?)?;
        let loss_value = check_loss(loss.to_scalar::<f32>()?)?;
        self.optimiser.backward_step(&loss)?;
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("trav", loss_trav.to_scalar::<f32>()?), ("reco", loss_reco.to_scalar::<f32>()?)],
            node_losses: pixels.node_losses(batch, &reco_values),
        })
    }
}

/// Mean squared reconstruction error per row: columns 1.. of `out` against `x`.
fn reconstruction_error(out: &Tensor, x: &Tensor) -> Result<Tensor> {
    let d = x.dim(1)?;
    Ok((out.narrow(1, 1, d)? - x)?.sqr()?.mean(D::Minus1)?)
}

impl Network for WvnMlp {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        self.train(batch, rng).map_err(Into::into)
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        infer_chunked(features, self.inputs, |rows, n| {
            let pass = || -> Result<(Vec<f32>, Vec<f32>)> {
                let x = Tensor::from_slice(rows, (n, self.inputs), &self.device)?;
                let out = self.mlp.forward(&x)?;
                let trav = candle_nn::ops::sigmoid(&out.narrow(1, 0, 1)?.squeeze(1)?)?.to_vec1::<f32>()?;
                Ok((trav, reconstruction_error(&out, &x)?.to_vec1::<f32>()?))
            };
            pass().map_err(Into::into)
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.mlp]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.mlp]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(OptimiserState { moments: self.optimiser.moments()?, steps: self.optimiser.steps() }))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.optimiser.restore(&state.moments, state.steps).map_err(Into::into)
    }
}
