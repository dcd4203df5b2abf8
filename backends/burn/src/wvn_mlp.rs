//! `wvn_mlp` on burn: WVN's MLP (defined in `imost_learners::wvn_mlp`).

use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};
use imost_core::{FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss, infer_chunked};
use imost_learners::weights::WeightStack;
use imost_learners::{Network, OptimiserState, WvnMlpConfig, wvn_mlp};
use rand::RngCore;

use crate::mlp::{AdamStepper, Mlp};
use crate::{host, matrix, training_device, vector};

/// WVN's MLP learner on burn.
pub struct WvnMlp {
    config: WvnMlpConfig,
    inputs: usize,
    mlp: Mlp,
    adam: AdamStepper,
    device: Device,
}

impl std::fmt::Debug for WvnMlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WvnMlp").field("config", &self.config).field("inputs", &self.inputs).finish_non_exhaustive()
    }
}

/// Columns 0 (logit) and 1.. (reconstruction) of the network output.
fn split(out: Tensor<2>, x: Tensor<2>, d: usize) -> (Tensor<1>, Tensor<1>) {
    let trav = sigmoid(out.clone().narrow(1, 0, 1)).squeeze_dim::<1>(1);
    let reco = (out.narrow(1, 1, d) - x).square().mean_dim(1).squeeze_dim::<1>(1);
    (trav, reco)
}

impl WvnMlp {
    /// A learner for `inputs` feature channels, initialised from `seed`.
    pub fn new(config: WvnMlpConfig, inputs: usize, seed: u64) -> Self {
        let device = training_device();
        let mlp = Mlp::new(wvn_mlp::STACK, &config.initial_weights(inputs, seed), &device);
        let adam = AdamStepper::new(config.learning_rate, mlp.parameter_count());
        Self { config, inputs, mlp, adam, device }
    }
}

impl Network for WvnMlp {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        let d = self.inputs;
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = matrix(pixels.features.clone(), rows, d, &self.device);
        let (trav, reco) = split(self.mlp.forward(x.clone()), x, d);
        let reco_values = host(reco.clone())?;
        let weights = vector(wvn_mlp::negative_weights(&reco_values, &pixels.labels), &self.device);
        let target = vector(pixels.indicator(|l| l == Label::Traversable), &self.device);
        let loss_trav = ((trav - target.clone()).square() * weights).mean();
        let positives = pixels.positives();
        let loss_reco = if positives == 0 {
            Tensor::<1>::zeros([1], &self.device)
        } else {
            (reco * target).sum().div_scalar(positives as f64)
        };
        let loss = loss_trav.clone().mul_scalar(f64::from(self.config.w_trav))
            + loss_reco.clone().mul_scalar(f64::from(self.config.w_reco));
        let loss_value = check_loss(host(loss.clone())?[0])?;
        self.adam.step(&loss, &mut [&mut self.mlp]);
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("trav", host(loss_trav)?[0]), ("reco", host(loss_reco)?[0])],
            node_losses: pixels.node_losses(batch, &reco_values),
        })
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        let frozen = self.mlp.frozen();
        let device = self.device.clone().inner();
        infer_chunked(features, self.inputs, |rows, n| {
            let x = matrix(rows.to_vec(), n, self.inputs, &device);
            let (trav, reco) = split(frozen.forward(x.clone()), x, self.inputs);
            Ok((host(trav)?, host(reco)?))
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.mlp]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.mlp]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(self.adam.state(&[&self.mlp])?))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.adam.restore(state)
    }
}
