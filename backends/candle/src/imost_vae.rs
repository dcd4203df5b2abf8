//! `imost_vae` on candle: the paper's VAE + head (defined in `imost_learners::imost_vae`).

use candle_core::{D, Device, Tensor};
use imost_core::{FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss, infer_chunked};
use imost_learners::imost_vae::{LOGVAR_LIMIT, STACKS, draw_eps};
use imost_learners::weights::WeightStack;
use imost_learners::{ImostVaeConfig, Network, OptimiserState};
use rand::RngCore;

use crate::Result;
use crate::adam::Adam;
use crate::mlp::Mlp;

/// The IMOST VAE learner on candle.
#[derive(Debug)]
pub struct ImostVae {
    config: ImostVaeConfig,
    inputs: usize,
    encoder: Mlp,
    decoder: Mlp,
    head: Mlp,
    optimiser: Adam,
    device: Device,
}

impl ImostVae {
    /// A learner for `inputs` channels, initialised from `seed`.
    pub fn new(config: ImostVaeConfig, inputs: usize, seed: u64) -> Result<Self> {
        let device = Device::Cpu;
        let [encoder, decoder, head] = config.initial_weights(inputs, seed);
        let encoder = Mlp::new(STACKS[0], &encoder, &device)?;
        let decoder = Mlp::new(STACKS[1], &decoder, &device)?;
        let head = Mlp::new(STACKS[2], &head, &device)?;
        let mut vars = encoder.vars();
        vars.extend(decoder.vars());
        vars.extend(head.vars());
        let optimiser = Adam::new(vars, config.learning_rate)?;
        Ok(Self { config, inputs, encoder, decoder, head, optimiser, device })
    }

    /// Latent mean and log-variance of rows `x`.
    fn encode(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let out = self.encoder.forward(x)?;
        let l = self.config.latent;
        let logvar = out.narrow(1, l, l)?.clamp(-LOGVAR_LIMIT, LOGVAR_LIMIT)?;
        Ok((out.narrow(1, 0, l)?, logvar))
    }

    fn train(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport> {
        let (d, l) = (self.inputs, self.config.latent);
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = Tensor::from_slice(&pixels.features, (rows, d), &self.device)?;
        let (mu, logvar) = self.encode(&x)?;
        let eps = Tensor::from_vec(draw_eps(rng, rows, l), (rows, l), &self.device)?;
        let z = (&mu + ((&logvar * 0.5)?.exp()? * eps)?)?;
        let x_hat = self.decoder.forward(&z)?;

        let positive = Tensor::from_vec(pixels.indicator(|l| l == Label::Traversable), rows, &self.device)?;
        let positives = pixels.positives();
        let reco_rows = (&x_hat - &x)?.sqr()?.mean(D::Minus1)?;
        let loss_reco = if positives > 0 {
            ((&reco_rows * &positive)?.sum_all()? / positives as f64)?
        } else {
            Tensor::new(0f32, &self.device)?
        };

        let weights = self.config.bce_weights(&pixels.labels);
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

        // KL(Z ‖ Ẑ) with Ẑ = enc(dec(Z)): Σ_latent ½(log σ̂² − log σ²) + (σ² + (μ − μ̂)²)/(2σ̂²) − ½.
        let (mu_hat, logvar_hat) = self.encode(&x_hat)?;
        let kl = (((&logvar_hat - &logvar)? * 0.5)?
            + ((logvar.exp()? + (&mu - &mu_hat)?.sqr()?)? / (logvar_hat.exp()? * 2.0)?)?)?
            .affine(1.0, -0.5)?
            .sum(D::Minus1)?
            .mean_all()?;

        let loss = (((&loss_reco * f64::from(self.config.w_reco))? + (&loss_trav * f64::from(self.config.w_trav))?)?
            + (&kl * f64::from(self.config.w_kl))?)?;
        let loss_value = check_loss(loss.to_scalar::<f32>()?)?;
        self.optimiser.backward_step(&loss)?;
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![
                ("reco", loss_reco.to_scalar::<f32>()?),
                ("trav", loss_trav.to_scalar::<f32>()?),
                ("kl", kl.to_scalar::<f32>()?),
            ],
            node_losses: pixels.node_losses(batch, &reco_rows.to_vec1::<f32>()?),
        })
    }
}

impl Network for ImostVae {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        self.train(batch, rng).map_err(Into::into)
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        infer_chunked(features, self.inputs, |rows, n| {
            let pass = || -> Result<(Vec<f32>, Vec<f32>)> {
                let x = Tensor::from_slice(rows, (n, self.inputs), &self.device)?;
                let (mu, _) = self.encode(&x)?;
                let trav = candle_nn::ops::sigmoid(&self.head.forward(&mu)?.squeeze(1)?)?.to_vec1::<f32>()?;
                let reco = (self.decoder.forward(&mu)? - x)?.sqr()?.mean(D::Minus1)?.to_vec1::<f32>()?;
                Ok((trav, reco))
            };
            pass().map_err(Into::into)
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.encoder, &self.decoder, &self.head]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.encoder, &mut self.decoder, &mut self.head]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(OptimiserState { moments: self.optimiser.moments()?, steps: self.optimiser.steps() }))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.optimiser.restore(&state.moments, state.steps).map_err(Into::into)
    }
}
