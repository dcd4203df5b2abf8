//! Both learners on libtorch: linear stacks in a `VarStore`, and torch's Adam update
//! written over their tensors so its state can be checkpointed.

use imost_core::init::LinearInit;
use imost_core::{FeatureMap, ImageNode, Label, TrainReport};
use imost_learners::batch::{PixelBatch, check_loss, infer_chunked};
use imost_learners::imost_vae::{LOGVAR_LIMIT, STACKS, draw_eps};
use imost_learners::weights::{NamedTensor, WeightStack};
use imost_learners::{ImostVaeConfig, Network, OptimiserState, WvnMlpConfig, adam, wvn_mlp};
use rand::RngCore;
use tch::nn;
use tch::{Device, Kind, Tensor};

fn backend_error(e: tch::TchError) -> imost_core::Error {
    imost_core::Error::Backend { backend: "tch", message: e.to_string() }
}

fn matrix(values: &[f32], rows: usize, columns: usize) -> Tensor {
    Tensor::from_slice(values).view([rows as i64, columns as i64])
}

fn host(tensor: &Tensor) -> imost_core::Result<Vec<f32>> {
    Vec::<f32>::try_from(tensor.flatten(0, -1)).map_err(backend_error)
}

fn scalar(tensor: &Tensor) -> imost_core::Result<f32> {
    Ok(host(tensor)?[0])
}

/// Linear layers with ReLU between them (none after the last), held in a `VarStore`.
struct Mlp {
    name: &'static str,
    /// (weight out×in, bias out).
    layers: Vec<(Tensor, Tensor)>,
}

impl Mlp {
    fn new(name: &'static str, init: &[LinearInit], root: &nn::Path<'_>) -> Self {
        let stack = root / name;
        let layers = init
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let layer = &stack / format!("layer{i}");
                (
                    layer.var_copy("weight", &matrix(&l.weight, l.outputs, l.inputs)),
                    layer.var_copy("bias", &Tensor::from_slice(&l.bias)),
                )
            })
            .collect();
        Self { name, layers }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = x.shallow_clone();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(&w.tr()) + b;
            if i + 1 < self.layers.len() {
                h = h.relu();
            }
        }
        h
    }
}

impl WeightStack for Mlp {
    fn export(&self) -> imost_core::Result<Vec<NamedTensor>> {
        let layers = self
            .layers
            .iter()
            .map(|(w, b)| {
                let size = w.size();
                Ok(LinearInit { inputs: size[1] as usize, outputs: size[0] as usize, weight: host(w)?, bias: host(b)? })
            })
            .collect::<imost_core::Result<Vec<_>>>()?;
        Ok(imost_learners::weights::stack_tensors(self.name, &layers))
    }

    fn import(&mut self, tensors: &[NamedTensor]) -> imost_core::Result<()> {
        let layers = imost_learners::weights::stack_layers(self.name, tensors);
        tch::no_grad(|| {
            for ((w, b), l) in self.layers.iter_mut().zip(layers) {
                w.copy_(&matrix(&l.weight, l.outputs, l.inputs));
                b.copy_(&Tensor::from_slice(&l.bias));
            }
        });
        Ok(())
    }
}

/// Adam over the stacks' parameters, in their order, with its state in reach (torch's own
/// keeps it inside libtorch): the update of torch's Adam without weight decay
/// (θ −= lr/(1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε)), plus the moments and step count a
/// checkpoint saves and a resumed run restores.
struct Adam {
    /// Shallow clones of the parameters: updating them updates the stacks.
    parameters: Vec<Tensor>,
    moments: Vec<(Tensor, Tensor)>,
    steps: u64,
    learning_rate: f64,
}

impl Adam {
    fn new(stacks: &[&Mlp], learning_rate: f64) -> Self {
        let parameters: Vec<Tensor> = stacks
            .iter()
            .flat_map(|m| m.layers.iter().flat_map(|(w, b)| [w.shallow_clone(), b.shallow_clone()]))
            .collect();
        let moments = parameters.iter().map(|p| (p.zeros_like(), p.zeros_like())).collect();
        Self { parameters, moments, steps: 0, learning_rate }
    }

    /// Back-propagates `loss` and applies one update.
    fn backward_step(&mut self, loss: &Tensor) -> imost_core::Result<()> {
        for p in &mut self.parameters {
            p.zero_grad();
        }
        loss.backward();
        self.steps += 1;
        let t = self.steps as i32;
        let (correction1, correction2) = (1.0 - adam::BETA1.powi(t), 1.0 - adam::BETA2.powi(t));
        tch::no_grad(|| {
            for (p, (m, v)) in self.parameters.iter_mut().zip(&mut self.moments) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                *m = &*m * adam::BETA1 + &g * (1.0 - adam::BETA1);
                *v = &*v * adam::BETA2 + g.square() * (1.0 - adam::BETA2);
                let denominator = v.sqrt() / correction2.sqrt() + adam::EPSILON;
                let update = &*m / denominator * (self.learning_rate / correction1);
                // In place; the returned tensor is `p` itself.
                let _ = p.f_sub_(&update).map_err(backend_error)?;
            }
            Ok(())
        })
    }

    fn state(&self) -> imost_core::Result<OptimiserState> {
        let mut moments = Vec::new();
        for (i, (m, v)) in self.moments.iter().enumerate() {
            for (kind, tensor) in [("m", m), ("v", v)] {
                let shape = tensor.size().iter().map(|&d| d as usize).collect();
                moments.push(NamedTensor { name: adam::moment_name(kind, i), shape, values: host(tensor)? });
            }
        }
        Ok(OptimiserState { moments, steps: self.steps })
    }

    fn restore(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        for (i, (m, v)) in self.moments.iter_mut().enumerate() {
            for (kind, tensor) in [("m", m), ("v", v)] {
                let name = adam::moment_name(kind, i);
                let Some(t) = state.moments.iter().find(|t| t.name == name) else {
                    return Err(imost_core::Error::InvalidInput(format!("the checkpoint has no `{name}`")));
                };
                let shape: Vec<i64> = t.shape.iter().map(|&d| d as i64).collect();
                *tensor = Tensor::from_slice(&t.values).view(shape.as_slice());
            }
        }
        self.steps = state.steps;
        Ok(())
    }
}

/// Mean over columns, one value per row.
fn row_mean(t: &Tensor) -> Tensor {
    t.mean_dim(Some(&[1i64][..]), false, Kind::Float)
}

/// WVN's MLP learner on libtorch.
pub struct WvnMlp {
    config: WvnMlpConfig,
    inputs: usize,
    // Owns the variables the optimiser updates.
    _vs: nn::VarStore,
    mlp: Mlp,
    optimiser: Adam,
}

impl std::fmt::Debug for WvnMlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WvnMlp").field("config", &self.config).field("inputs", &self.inputs).finish_non_exhaustive()
    }
}

impl WvnMlp {
    pub fn new(config: WvnMlpConfig, inputs: usize, seed: u64) -> imost_core::Result<Self> {
        let vs = nn::VarStore::new(Device::Cpu);
        let mlp = Mlp::new(wvn_mlp::STACK, &config.initial_weights(inputs, seed), &vs.root());
        let optimiser = Adam::new(&[&mlp], config.learning_rate);
        Ok(Self { config, inputs, _vs: vs, mlp, optimiser })
    }

    /// (traversability, reconstruction error) per row of `x`.
    fn split(&self, out: &Tensor, x: &Tensor) -> (Tensor, Tensor) {
        let trav = out.narrow(1, 0, 1).squeeze_dim(1).sigmoid();
        let reco = row_mean(&(out.narrow(1, 1, self.inputs as i64) - x).square());
        (trav, reco)
    }
}

impl Network for WvnMlp {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        let d = self.inputs;
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = matrix(&pixels.features, rows, d);
        let (trav, reco) = self.split(&self.mlp.forward(&x), &x);
        let reco_values = host(&reco)?;
        let weights = Tensor::from_slice(&wvn_mlp::negative_weights(&reco_values, &pixels.labels));
        let target = Tensor::from_slice(&pixels.indicator(|l| l == Label::Traversable));
        let loss_trav = ((trav - &target).square() * weights).mean(Kind::Float);
        let positives = pixels.positives();
        let loss_reco =
            if positives == 0 { Tensor::from(0f32) } else { (reco * &target).sum(Kind::Float) / positives as f64 };
        let loss = &loss_trav * f64::from(self.config.w_trav) + &loss_reco * f64::from(self.config.w_reco);
        let loss_value = check_loss(scalar(&loss)?)?;
        self.optimiser.backward_step(&loss)?;
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("trav", scalar(&loss_trav)?), ("reco", scalar(&loss_reco)?)],
            node_losses: pixels.node_losses(batch, &reco_values),
        })
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        infer_chunked(features, self.inputs, |rows, n| {
            tch::no_grad(|| {
                let x = matrix(rows, n, self.inputs);
                let (trav, reco) = self.split(&self.mlp.forward(&x), &x);
                Ok((host(&trav)?, host(&reco)?))
            })
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.mlp]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.mlp]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(self.optimiser.state()?))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.optimiser.restore(state)
    }
}

/// The IMOST VAE learner on libtorch.
pub struct ImostVae {
    config: ImostVaeConfig,
    inputs: usize,
    _vs: nn::VarStore,
    encoder: Mlp,
    decoder: Mlp,
    head: Mlp,
    optimiser: Adam,
}

impl std::fmt::Debug for ImostVae {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImostVae").field("config", &self.config).field("inputs", &self.inputs).finish_non_exhaustive()
    }
}

impl ImostVae {
    pub fn new(config: ImostVaeConfig, inputs: usize, seed: u64) -> imost_core::Result<Self> {
        let vs = nn::VarStore::new(Device::Cpu);
        let [encoder, decoder, head] = config.initial_weights(inputs, seed);
        let root = vs.root();
        let encoder = Mlp::new(STACKS[0], &encoder, &root);
        let decoder = Mlp::new(STACKS[1], &decoder, &root);
        let head = Mlp::new(STACKS[2], &head, &root);
        let optimiser = Adam::new(&[&encoder, &decoder, &head], config.learning_rate);
        Ok(Self { config, inputs, _vs: vs, encoder, decoder, head, optimiser })
    }

    fn encode(&self, x: &Tensor) -> (Tensor, Tensor) {
        let out = self.encoder.forward(x);
        let l = self.config.latent as i64;
        (out.narrow(1, 0, l), out.narrow(1, l, l).clamp(-LOGVAR_LIMIT, LOGVAR_LIMIT))
    }
}

impl Network for ImostVae {
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> imost_core::Result<TrainReport> {
        let (d, l) = (self.inputs, self.config.latent);
        let pixels = PixelBatch::draw(batch, d, self.config.pixels_per_node, rng)?;
        let rows = pixels.rows();
        let x = matrix(&pixels.features, rows, d);
        let (mu, logvar) = self.encode(&x);
        let eps = matrix(&draw_eps(rng, rows, l), rows, l);
        let z = &mu + (&logvar * 0.5).exp() * eps;
        let x_hat = self.decoder.forward(&z);

        let positive = Tensor::from_slice(&pixels.indicator(|l| l == Label::Traversable));
        let positives = pixels.positives();
        let reco_rows = row_mean(&(&x_hat - &x).square());
        let loss_reco = if positives > 0 {
            (&reco_rows * &positive).sum(Kind::Float) / positives as f64
        } else {
            Tensor::from(0f32)
        };

        let weights = self.config.bce_weights(&pixels.labels);
        let weight_sum: f32 = weights.iter().sum();
        let weights = Tensor::from_slice(&weights);
        let logits = self.head.forward(&z).squeeze_dim(1);
        // Stable BCE with logits: max(s, 0) − s·y + log(1 + e^−|s|).
        let bce = logits.relu() - &logits * &positive + (logits.abs().neg().exp() + 1.0).log();
        let loss_trav = if weight_sum > 0.0 {
            (bce * weights).sum(Kind::Float) / f64::from(weight_sum)
        } else {
            Tensor::from(0f32)
        };

        // KL(Z ‖ Ẑ) with Ẑ = enc(dec(Z)): Σ_latent ½(log σ̂² − log σ²) + (σ² + (μ − μ̂)²)/(2σ̂²) − ½.
        let (mu_hat, logvar_hat) = self.encode(&x_hat);
        let kl = ((&logvar_hat - &logvar) * 0.5 + (logvar.exp() + (&mu - &mu_hat).square()) / (logvar_hat.exp() * 2.0)
            - 0.5)
            .sum_dim_intlist(Some(&[1i64][..]), false, Kind::Float)
            .mean(Kind::Float);

        let loss = &loss_reco * f64::from(self.config.w_reco)
            + &loss_trav * f64::from(self.config.w_trav)
            + &kl * f64::from(self.config.w_kl);
        let loss_value = check_loss(scalar(&loss)?)?;
        let reco_values = host(&reco_rows)?;
        self.optimiser.backward_step(&loss)?;
        Ok(TrainReport {
            loss: loss_value,
            terms: vec![("reco", scalar(&loss_reco)?), ("trav", scalar(&loss_trav)?), ("kl", scalar(&kl)?)],
            node_losses: pixels.node_losses(batch, &reco_values),
        })
    }

    fn infer(&self, features: &FeatureMap) -> imost_core::Result<(Vec<f32>, Vec<f32>)> {
        infer_chunked(features, self.inputs, |rows, n| {
            tch::no_grad(|| {
                let x = matrix(rows, n, self.inputs);
                let (mu, _) = self.encode(&x);
                let trav = self.head.forward(&mu).squeeze_dim(1).sigmoid();
                let reco = row_mean(&(self.decoder.forward(&mu) - &x).square());
                Ok((host(&trav)?, host(&reco)?))
            })
        })
    }

    fn stacks(&self) -> Vec<&dyn WeightStack> {
        vec![&self.encoder, &self.decoder, &self.head]
    }

    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
        vec![&mut self.encoder, &mut self.decoder, &mut self.head]
    }

    fn optimiser_state(&self) -> imost_core::Result<Option<OptimiserState>> {
        Ok(Some(self.optimiser.state()?))
    }

    fn restore_optimiser(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        self.optimiser.restore(state)
    }
}

imost_learners::register_network!("wvn_mlp", "tch", WvnMlpConfig, |config, inputs, seed| {
    Ok(config.learner(WvnMlp::new(config.clone(), inputs, seed)?, "tch"))
});
imost_learners::register_network!("imost_vae", "tch", ImostVaeConfig, |config, inputs, seed| {
    Ok(config.learner(ImostVae::new(config.clone(), inputs, seed)?, "tch"))
});
