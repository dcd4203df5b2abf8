//! `imost_vae` on burn: the paper's VAE + head (defined in `imost_learners::imost_vae`).

use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};
use imost_core::{FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss, infer_chunked};
use imost_learners::imost_vae::{LOGVAR_LIMIT, STACKS, draw_eps};
use imost_learners::weights::WeightStack;
use imost_learners::{ImostVaeConfig, Network, OptimiserState};
use rand::RngCore;

use crate::mlp::{AdamStepper, Mlp};
use crate::{host, matrix, training_device, vector};

/// The IMOST VAE learner on burn.
pub struct ImostVae {
    config: ImostVaeConfig,
    inputs: usize,
    encoder: Mlp,
    decoder: Mlp,
    head: Mlp,
    adam: AdamStepper,
    device: Device,
}

impl std::fmt::Debug for ImostVae {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImostVae").field("config", &self.config).field("inputs", &self.inputs).finish_non_exhaustive()
    }
}

/// Latent mean and clamped log-variance from the encoder's output.
fn split_latent(out: Tensor<2>, latent: usize) -> (Tensor<2>, Tensor<2>) {
    let logvar = out.clone().narrow(1, latent, latent).clamp(-LOGVAR_LIMIT, LOGVAR_LIMIT);
    (out.narrow(1, 0, latent), logvar)
}

impl ImostVae {
    /// A learner for `inputs` channels, initialised from `seed`.
    pub fn new(config: ImostVaeConfig, inputs: usize, seed: u64) -> Self {
        let device = training_device();
        let [encoder, decoder, head] = config.initial_weights(inputs, seed);
        let encoder = Mlp::new(STACKS[0], &encoder, &device);
        let decoder = Mlp::new(STACKS[1], &decoder, &device);
        let head = Mlp::new(STACKS[2], &head, &device);
        let parameters = encoder.parameter_count() + decoder.parameter_count() + head.parameter_count();
        let adam = AdamStepper::new(config.learning_rate, parameters);
        Self { config, inputs, encoder, decoder, head, adam, device }
    }
}

impl Network for ImostVae {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        let (d, l) = (self.inputs, self.config.latent);
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = matrix(pixels.features.clone(), rows, d, &self.device);
        let (mu, logvar) = split_latent(self.encoder.forward(x.clone()), l);
        let eps = matrix(draw_eps(rng, rows, l), rows, l, &self.device);
        let z = mu.clone() + logvar.clone().mul_scalar(0.5).exp() * eps;
        let x_hat = self.decoder.forward(z.clone());

        let positive = vector(pixels.indicator(|l| l == Label::Traversable), &self.device);
        let positives = pixels.positives();
        let reco_rows = (x_hat.clone() - x).square().mean_dim(1).squeeze_dim::<1>(1);
        let loss_reco = if positives > 0 {
            (reco_rows.clone() * positive.clone()).sum().div_scalar(positives as f64)
        } else {
            Tensor::<1>::zeros([1], &self.device)
        };

        let weights = self.config.bce_weights(&pixels.labels);
        let weight_sum: f32 = weights.iter().sum();
        let weights = vector(weights, &self.device);
        let logits = self.head.forward(z).squeeze_dim::<1>(1);
        // Stable BCE with logits: max(s, 0) − s·y + log(1 + e^−|s|).
        let bce = relu(logits.clone()) - logits.clone() * positive + logits.abs().neg().exp().add_scalar(1.0).log();
        let loss_trav = if weight_sum > 0.0 {
            (bce * weights).sum().div_scalar(f64::from(weight_sum))
        } else {
            Tensor::<1>::zeros([1], &self.device)
        };

        // KL(Z ‖ Ẑ) with Ẑ = enc(dec(Z)): Σ_latent ½(log σ̂² − log σ²) + (σ² + (μ − μ̂)²)/(2σ̂²) − ½.
        let (mu_hat, logvar_hat) = split_latent(self.encoder.forward(x_hat), l);
        let kl = ((logvar_hat.clone() - logvar.clone()).mul_scalar(0.5)
            + (logvar.exp() + (mu - mu_hat).square()) / logvar_hat.exp().mul_scalar(2.0))
        .add_scalar(-0.5)
        .sum_dim(1)
        .mean();

        let loss = loss_reco.clone().mul_scalar(f64::from(self.config.w_reco))
            + loss_trav.clone().mul_scalar(f64::from(self.config.w_trav))
            + kl.clone().mul_scalar(f64::from(self.config.w_kl));
        let loss_value = check_loss(host(loss.clone())?[0])?;
        let reco_values = host(reco_rows)?;
        self.adam.step(&loss, &mut [&mut self.encoder, &mut self.decoder, &mut self.head]);
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("reco", host(loss_reco)?[0]), ("trav", host(loss_trav)?[0]), ("kl", host(kl)?[0])],
            node_losses: pixels.node_losses(batch, &reco_values),
        })
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        let (encoder, decoder, head) = (self.encoder.frozen(), self.decoder.frozen(), self.head.frozen());
        let device = self.device.clone().inner();
        infer_chunked(features, self.inputs, |rows, n| {
            let x = matrix(rows.to_vec(), n, self.inputs, &device);
            let (mu, _) = split_latent(encoder.forward(x.clone()), self.config.latent);
            let trav = sigmoid(head.forward(mu.clone())).squeeze_dim::<1>(1);
            let reco = (decoder.forward(mu) - x).square().mean_dim(1).squeeze_dim::<1>(1);
            Ok((host(trav)?, host(reco)?))
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.encoder, &self.decoder, &self.head]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.encoder, &mut self.decoder, &mut self.head]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(self.adam.state(&[&self.encoder, &self.decoder, &self.head])?))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.adam.restore(state)
    }
}
