//! `imost_vae` on the native backend: the paper's VAE + head (Sec. III-D, defined in
//! `imost_learners::imost_vae`) with its loss's gradient written out by hand.
//!
//! Forward, for rows x: (μ, log σ²) = enc(x) (log σ² clamped), z = μ + σ·ε,
//! x̂ = dec(z), s = head(z), (μ̂, log σ̂²) = enc(x̂). Loss
//! w₁·Σ_pos mean_j (x̂ − x)² / P + w₂·Σ w·BCE(s, y) / Σ w + w₃·mean_rows KL, with
//! KL = Σ_latent ½(log σ̂² − log σ²) + (σ² + (μ − μ̂)²)/(2σ̂²) − ½.
//! Backward runs the chain rule through the second encoder pass into x̂, the decoder and
//! the head into z, and the reparameterisation into the first encoder pass; the encoder's
//! gradients from both passes add up.

use imost_core::{Error, FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss};
use imost_learners::imost_vae::{LOGVAR_LIMIT, STACKS, draw_eps};
use imost_learners::weights::WeightStack;
use imost_learners::{ImostVaeConfig, Network, OptimiserState};
use ndarray::{Array2, ArrayView2, ShapeBuilder, Zip, s};
use rand::RngCore;

use crate::adam::Adam;
use crate::dense::{Dense, infer_columns, mean_square_columns};

/// The IMOST VAE learner on the native backend.
#[derive(Debug)]
pub struct ImostVae {
    config: ImostVaeConfig,
    inputs: usize,
    encoder: Dense,
    decoder: Dense,
    head: Dense,
    optimiser: Adam,
}

/// Clamped log-variances, and the clamp's derivative (1 inside, ½ on the bound as
/// candle splits a tie, 0 outside).
fn clamp_logvar(raw: ArrayView2<f32>) -> (Array2<f32>, Array2<f32>) {
    let limit = LOGVAR_LIMIT as f32;
    let clamped = raw.mapv(|v| v.clamp(-limit, limit));
    let pass = raw.mapv(|v| {
        if v.abs() < limit {
            1.0
        } else if v.abs() == limit {
            0.5
        } else {
            0.0
        }
    });
    (clamped, pass)
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

fn rows_view<'a>(values: &'a [f32], rows: usize, d: usize) -> imost_core::Result<ArrayView2<'a, f32>> {
    ArrayView2::from_shape((rows, d), values)
        .map_err(|e| Error::shape("feature rows", format!("{rows} × {d}"), e.to_string()))
}

/// Per-row mean of squares of `diff`.
fn mean_square_rows(diff: &Array2<f32>) -> Vec<f32> {
    let d = diff.ncols() as f32;
    diff.rows().into_iter().map(|r| r.iter().map(|v| v * v).sum::<f32>() / d).collect()
}

impl ImostVae {
    /// A learner for `inputs` channels, initialised from `seed`.
    pub fn new(config: ImostVaeConfig, inputs: usize, seed: u64) -> imost_core::Result<Self> {
        let [encoder, decoder, head] = config.initial_weights(inputs, seed);
        let encoder = Dense::new(STACKS[0], &encoder)?;
        let decoder = Dense::new(STACKS[1], &decoder)?;
        let head = Dense::new(STACKS[2], &head)?;
        let optimiser = Adam::new(&[&encoder, &decoder, &head], config.learning_rate);
        Ok(Self { config, inputs, encoder, decoder, head, optimiser })
    }

    /// The step's maths on a drawn batch and its ε (every random draw made already).
    fn step_on(&mut self, batch: &[&ImageNode], pixels: &PixelBatch, eps: Vec<f32>) -> imost_core::Result<TrainReport> {
        let (d, l, config) = (self.inputs, self.config.latent, &self.config);
        let n = pixels.rows();
        let x = rows_view(&pixels.features, n, d)?;

        // Forward.
        let enc = self.encoder.forward_train(x);
        let mu = enc.output.slice(s![.., ..l]);
        let (logvar, logvar_pass) = clamp_logvar(enc.output.slice(s![.., l..]));
        let eps =
            Array2::from_shape_vec((n, l), eps).map_err(|e| Error::shape("ε", format!("{n} × {l}"), e.to_string()))?;
        let sigma = logvar.mapv(|v| (v * 0.5).exp());
        let z = Zip::from(&mu).and(&sigma).and(&eps).map_collect(|&m, &s, &e| m + s * e);
        let dec = self.decoder.forward_train(z.view());
        let x_hat = &dec.output;
        let diff = x_hat - &x;
        let reco_rows = mean_square_rows(&diff);
        let positive = pixels.indicator(|label| label == Label::Traversable);
        let positives = pixels.positives();
        let loss_reco = if positives > 0 {
            reco_rows.iter().zip(&positive).map(|(r, p)| r * p).sum::<f32>() / positives as f32
        } else {
            0.0
        };

        let weights = config.bce_weights(&pixels.labels);
        let weight_sum: f32 = weights.iter().sum();
        let head = self.head.forward_train(z.view());
        let logits = head.output.column(0);
        let loss_trav = if weight_sum > 0.0 {
            // Stable BCE with logits: max(s, 0) − s·y + log(1 + e^−|s|).
            let bce = logits.iter().zip(&positive).map(|(&s, &y)| s.max(0.0) - s * y + (-s.abs()).exp().ln_1p());
            bce.zip(&weights).map(|(b, w)| b * w).sum::<f32>() / weight_sum
        } else {
            0.0
        };

        let enc_hat = self.encoder.forward_train(x_hat.view());
        let mu_hat = enc_hat.output.slice(s![.., ..l]);
        let (logvar_hat, logvar_hat_pass) = clamp_logvar(enc_hat.output.slice(s![.., l..]));
        let var = logvar.mapv(f32::exp);
        let var_hat = logvar_hat.mapv(f32::exp);
        let mu_gap = &mu - &mu_hat;
        let mut kl_sum = 0.0f32;
        Zip::from(&logvar).and(&logvar_hat).and(&var).and(&var_hat).and(&mu_gap).for_each(|&lv, &lvh, &a, &b, &g| {
            kl_sum += 0.5 * (lvh - lv) + (a + g * g) / (2.0 * b) - 0.5;
        });
        let kl = kl_sum / n as f32;

        let loss = config.w_reco * loss_reco + config.w_trav * loss_trav + config.w_kl * kl;
        let loss_value = check_loss(loss)?;

        // Backward.
        let mut grads = [self.encoder.zeros_like(), self.decoder.zeros_like(), self.head.zeros_like()];
        let c_kl = config.w_kl / n as f32;
        // The second encoder pass: ∂KL/∂μ̂ = −(μ − μ̂)/σ̂², ∂KL/∂log σ̂² = ½ − (σ² + (μ − μ̂)²)/(2σ̂²).
        // Each element in one pass, its operations in the order of the array expressions
        // they replace, and the gradient column-major as `concatenate` made it (the bias
        // gradient's sum runs along that layout), so the bits are the same.
        let mut grad_enc_hat = Array2::zeros((n, 2 * l).f());
        Zip::from(grad_enc_hat.slice_mut(s![.., ..l])).and(&mu_gap).and(&var_hat).for_each(|out, &g, &b| {
            *out = -(g / b) * c_kl;
        });
        Zip::from(grad_enc_hat.slice_mut(s![.., l..]))
            .and(&var)
            .and(&mu_gap)
            .and(&var_hat)
            .and(&logvar_hat_pass)
            .for_each(|out, &a, &g, &b, &pass| *out = (0.5 - (a + g * g) / (b * 2.0)) * c_kl * pass);
        let mut grad_x_hat = self.encoder.backward(x_hat.view(), &enc_hat, grad_enc_hat, &mut grads[0]);
        if positives > 0 {
            let c = config.w_reco * 2.0 / (d as f32 * positives as f32);
            for ((mut g, dr), &p) in grad_x_hat.rows_mut().into_iter().zip(diff.rows()).zip(&positive) {
                if p > 0.0 {
                    g.zip_mut_with(&dr, |g, &e| *g += c * e);
                }
            }
        }
        let mut grad_z = self.decoder.backward(z.view(), &dec, grad_x_hat, &mut grads[1]);
        if weight_sum > 0.0 {
            let c = config.w_trav / weight_sum;
            let grad_logits =
                Array2::from_shape_fn((n, 1), |(i, _)| c * weights[i] * (sigmoid(logits[i]) - positive[i]));
            grad_z += &self.head.backward(z.view(), &head, grad_logits, &mut grads[2]);
        }
        // z = μ + σ·ε, σ = e^{½ log σ²}; plus KL's direct terms ∂/∂μ = (μ − μ̂)/σ̂²,
        // ∂/∂log σ² = −½ + σ²/(2σ̂²).
        let mut grad_enc = Array2::zeros((n, 2 * l).f());
        Zip::from(grad_enc.slice_mut(s![.., ..l])).and(&grad_z).and(&mu_gap).and(&var_hat).for_each(
            |out, &gz, &g, &b| {
                *out = gz + g / b * c_kl;
            },
        );
        // In two passes (a `Zip` takes six arrays), the sum's first term kept in f32 as
        // the array expression kept it.
        let mut grad_logvar = grad_enc.slice_mut(s![.., l..]);
        Zip::from(&mut grad_logvar).and(&grad_z).and(&eps).and(&sigma).for_each(|out, &gz, &e, &sg| {
            *out = gz * e * sg * 0.5;
        });
        Zip::from(&mut grad_logvar).and(&var).and(&var_hat).and(&logvar_pass).for_each(|out, &a, &b, &pass| {
            *out = (*out + (a / b * 0.5 - 0.5) * c_kl) * pass;
        });
        self.encoder.accumulate(x, &enc, grad_enc, &mut grads[0]);
        self.optimiser.step(&mut [&mut self.encoder, &mut self.decoder, &mut self.head], &grads);

        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("reco", loss_reco), ("trav", loss_trav), ("kl", kl)],
            node_losses: pixels.node_losses(batch, &reco_rows),
        })
    }
}

impl Network for ImostVae {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        let pixels = PixelBatch::draw(batch, self.inputs, self.config.pixels_per_node, rng)?;
        // ε is drawn right after the pixels, as it always was, so the maths can leave the
        // caller's thread without its generator.
        let eps = draw_eps(rng, pixels.rows(), self.config.latent);
        imost_kernels::on_pool(|| self.step_on(batch, &pixels, eps))
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        let l = self.config.latent;
        infer_columns(features, self.inputs, |x| {
            // Inference reads μ alone: the log-variance rows are not computed.
            let mu = self.encoder.forward_columns_first(x, l);
            let trav = self.head.forward_columns(mu.view()).row(0).iter().map(|&v| sigmoid(v)).collect();
            (trav, mean_square_columns(self.decoder.forward_columns(mu.view()).view(), x))
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.encoder, &self.decoder, &self.head]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.encoder, &mut self.decoder, &mut self.head]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(OptimiserState { moments: self.optimiser.moments(), steps: self.optimiser.steps() }))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.optimiser.restore(&state.moments, state.steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Inference over the map's own layout gives the bits of the row-major path it replaced.
    #[test]
    fn inference_by_columns_equals_inference_by_rows() {
        let l = ImostVaeConfig::default().latent;
        for d in [3, 32, 90] {
            let learner = ImostVae::new(ImostVaeConfig::default(), d, 5).expect("a learner");
            let (height, width) = (37, 41);
            let data = (0..d * height * width).map(|i| (i as f32 * 0.29).cos()).collect();
            let map = FeatureMap::new(d, height, width, data).expect("d × 37 × 41");
            let rows = map.to_pixel_major();
            let x = rows_view(&rows, height * width, d).expect("rows");
            let encoded = learner.encoder.forward(x);
            let mu = encoded.slice(s![.., ..l]);
            let trav: Vec<f32> = learner.head.forward(mu).column(0).iter().map(|&v| sigmoid(v)).collect();
            let reco = mean_square_rows(&(learner.decoder.forward(mu) - x));
            assert_eq!(learner.infer(&map).expect("inference"), (trav, reco), "d = {d}");
        }
    }
}
