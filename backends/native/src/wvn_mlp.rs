//! `wvn_mlp` on the native backend: WVN's MLP (defined in `imost_learners::wvn_mlp`)
//! with its loss's gradient written out by hand.
//!
//! out = mlp(x); p = σ(out₀) is traversability, out₁.. reconstructs x. Loss
//! w_trav·mean_rows w·(p − t)² + w_reco·Σ_pos mean_j (out₁.. − x)² / P, where the
//! weights w come from the reconstruction error on the host (no gradient through them).

use imost_core::{Error, FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss};
use imost_learners::weights::WeightStack;
use imost_learners::{Network, OptimiserState, WvnMlpConfig, wvn_mlp};
use ndarray::{Array2, ArrayView2, s};
use rand::RngCore;

use crate::adam::Adam;
use crate::dense::{Dense, infer_columns, mean_square_columns};

/// WVN's MLP learner on the native backend.
#[derive(Debug)]
pub struct WvnMlp {
    config: WvnMlpConfig,
    inputs: usize,
    mlp: Dense,
    optimiser: Adam,
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// Column 0 through the sigmoid, and each row's mean squared error of columns 1.. against `x`.
fn split_output(out: &Array2<f32>, x: ArrayView2<f32>) -> (Vec<f32>, Vec<f32>) {
    let trav = out.column(0).iter().map(|&v| sigmoid(v)).collect();
    let d = x.ncols() as f32;
    let reco = out
        .slice(s![.., 1..])
        .rows()
        .into_iter()
        .zip(x.rows())
        .map(|(o, x)| o.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum::<f32>() / d)
        .collect();
    (trav, reco)
}

impl WvnMlp {
    /// A learner for `inputs` feature channels, initialised from `seed`.
    pub fn new(config: WvnMlpConfig, inputs: usize, seed: u64) -> imost_core::Result<Self> {
        let mlp = Dense::new(wvn_mlp::STACK, &config.initial_weights(inputs, seed))?;
        let optimiser = Adam::new(&[&mlp], config.learning_rate);
        Ok(Self { config, inputs, mlp, optimiser })
    }

    fn rows<'a>(&self, values: &'a [f32], n: usize) -> imost_core::Result<ArrayView2<'a, f32>> {
        ArrayView2::from_shape((n, self.inputs), values)
            .map_err(|e| Error::shape("feature rows", format!("{n} × {}", self.inputs), e.to_string()))
    }

    /// The step's maths on a drawn batch (every random draw made already).
    fn step_on(&mut self, batch: &[&ImageNode], pixels: &PixelBatch) -> imost_core::Result<TrainReport> {
        let d = self.inputs;
        let n = pixels.rows();
        let x = self.rows(&pixels.features, n)?;
        let trace = self.mlp.forward_train(x);
        let (trav, reco) = split_output(&trace.output, x);
        let weights = wvn_mlp::negative_weights(&reco, &pixels.labels);
        let target = pixels.indicator(|l| l == Label::Traversable);
        let loss_trav =
            trav.iter().zip(&target).zip(&weights).map(|((p, t), w)| (p - t) * (p - t) * w).sum::<f32>() / n as f32;
        let positives = pixels.positives();
        let loss_reco = if positives == 0 {
            0.0
        } else {
            reco.iter().zip(&target).map(|(r, t)| r * t).sum::<f32>() / positives as f32
        };
        let (w_trav, w_reco) = (self.config.w_trav, self.config.w_reco);
        let loss_value = check_loss(w_trav * loss_trav + w_reco * loss_reco)?;

        // ∂/∂out₀ = w_trav·w·2(p − t)·p(1 − p)/n; ∂/∂out₁.. = w_reco·t·2(out − x)/(d·P).
        let mut grad = Array2::zeros(trace.output.raw_dim());
        let c_trav = w_trav * 2.0 / n as f32;
        let c_reco = if positives == 0 { 0.0 } else { w_reco * 2.0 / (d as f32 * positives as f32) };
        for (i, mut row) in grad.rows_mut().into_iter().enumerate() {
            let p = trav[i];
            row[0] = c_trav * weights[i] * (p - target[i]) * p * (1.0 - p);
            if target[i] > 0.0 {
                for j in 0..d {
                    row[1 + j] = c_reco * (trace.output[[i, 1 + j]] - x[[i, j]]);
                }
            }
        }
        let mut grads = [self.mlp.zeros_like()];
        self.mlp.accumulate(x, &trace, grad, &mut grads[0]);
        self.optimiser.step(&mut [&mut self.mlp], &grads);
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("trav", loss_trav), ("reco", loss_reco)],
            node_losses: pixels.node_losses(batch, &reco),
        })
    }
}

impl Network for WvnMlp {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        let pixels = PixelBatch::draw(batch, self.inputs, self.config.pixels_per_node, rng)?;
        imost_kernels::on_pool(|| self.step_on(batch, &pixels))
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        infer_columns(features, self.inputs, |x| {
            let out = self.mlp.forward_columns(x);
            let trav = out.row(0).iter().map(|&v| sigmoid(v)).collect();
            (trav, mean_square_columns(out.slice(s![1.., ..]), x))
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.mlp]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.mlp]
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
        for d in [3, 32, 90] {
            let learner = WvnMlp::new(WvnMlpConfig::default(), d, 3).expect("a learner");
            let (height, width) = (37, 41);
            let data = (0..d * height * width).map(|i| (i as f32 * 0.37).sin()).collect();
            let map = FeatureMap::new(d, height, width, data).expect("d × 37 × 41");
            let rows = map.to_pixel_major();
            let x = ArrayView2::from_shape((height * width, d), &rows).expect("rows");
            let by_rows = split_output(&learner.mlp.forward(x), x);
            assert_eq!(learner.infer(&map).expect("inference"), by_rows, "d = {d}");
        }
    }
}
