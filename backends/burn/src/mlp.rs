//! A stack of linear layers as plain burn tensors (weight out × in, bias 1 × out, the
//! shared file layout), stepped by burn's Adam one parameter at a time.

use burn::optim::{Adam, AdamConfig, AdamState, AdaptiveMomentumState, Optimizer};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use imost_core::init::LinearInit;
use imost_learners::weights::{NamedTensor, WeightStack};
use imost_learners::{OptimiserState, adam};

use crate::{host, matrix, training_device};

/// Linear layers with ReLU between them (none after the last).
pub(crate) struct Mlp {
    name: &'static str,
    /// (weight out×in, bias 1×out), requiring gradients.
    layers: Vec<(Tensor<2>, Tensor<2>)>,
    /// Where its parameters live, for re-creating them on import.
    device: Device,
}

impl Mlp {
    pub fn new(name: &'static str, init: &[LinearInit], device: &Device) -> Self {
        let layers = init
            .iter()
            .map(|l| {
                (
                    matrix(l.weight.clone(), l.outputs, l.inputs, device).require_grad(),
                    matrix(l.bias.clone(), 1, l.outputs, device).require_grad(),
                )
            })
            .collect();
        Self { name, layers, device: device.clone() }
    }

    /// `x` is rows × inputs.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = x;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.clone().transpose()) + b.clone();
            if i + 1 < self.layers.len() {
                h = relu(h);
            }
        }
        h
    }

    /// The same stack without gradient tracking, for inference.
    pub fn frozen(&self) -> Self {
        let layers =
            self.layers.iter().map(|(w, b)| (w.clone().without_autodiff(), b.clone().without_autodiff())).collect();
        Self { name: self.name, layers, device: self.device.clone() }
    }

    fn parameters_mut(&mut self) -> impl Iterator<Item = &mut Tensor<2>> {
        self.layers.iter_mut().flat_map(|(w, b)| [w, b])
    }

    pub fn parameter_count(&self) -> usize {
        self.layers.len() * 2
    }
}

impl WeightStack for Mlp {
    fn export(&self) -> imost_core::Result<Vec<NamedTensor>> {
        let layers = self
            .layers
            .iter()
            .map(|(w, b)| {
                let [outputs, inputs] = w.dims();
                Ok(LinearInit { inputs, outputs, weight: host(w.clone())?, bias: host(b.clone())? })
            })
            .collect::<imost_core::Result<Vec<_>>>()?;
        Ok(imost_learners::weights::stack_tensors(self.name, &layers))
    }

    fn import(&mut self, tensors: &[NamedTensor]) -> imost_core::Result<()> {
        let layers = imost_learners::weights::stack_layers(self.name, tensors);
        *self = Self::new(self.name, &layers, &self.device);
        Ok(())
    }
}

/// burn's Adam with the shared constants, and one state per parameter.
pub(crate) struct AdamStepper {
    adam: Adam,
    learning_rate: f64,
    states: Vec<Option<AdamState<2>>>,
    steps: u64,
}

impl AdamStepper {
    pub fn new(learning_rate: f64, parameters: usize) -> Self {
        let adam = AdamConfig::new()
            .with_beta_1(imost_learners::adam::BETA1 as f32)
            .with_beta_2(imost_learners::adam::BETA2 as f32)
            .with_epsilon(imost_learners::adam::EPSILON as f32)
            .build();
        Self { adam, learning_rate, states: vec![None; parameters], steps: 0 }
    }

    /// One update of every parameter of `mlps` from the gradients of `loss`.
    pub fn step(&mut self, loss: &Tensor<1>, mlps: &mut [&mut Mlp]) {
        let grads = loss.backward();
        let parameters = mlps.iter_mut().flat_map(|m| m.parameters_mut());
        for (parameter, state) in parameters.zip(&mut self.states) {
            if let Some(grad) = parameter.grad(&grads) {
                let (updated, next) = self.adam.step(self.learning_rate, parameter.clone().inner(), grad, state.take());
                *state = next;
                *parameter = Tensor::from_inner(updated).require_grad();
            }
        }
        self.steps += 1;
    }

    /// Adam's moments for every parameter of `mlps`, in order (zeros before a
    /// parameter's first update), and the steps taken: what a checkpoint keeps.
    pub fn state(&self, mlps: &[&Mlp]) -> imost_core::Result<OptimiserState> {
        let shapes = mlps.iter().flat_map(|m| m.layers.iter().flat_map(|(w, b)| [w.dims(), b.dims()]));
        let mut moments = Vec::new();
        for (i, (shape, state)) in shapes.zip(&self.states).enumerate() {
            let zeros = || vec![0.0; shape[0] * shape[1]];
            let (m, v) = match state {
                Some(s) => (host(s.momentum.moment_1.clone())?, host(s.momentum.moment_2.clone())?),
                None => (zeros(), zeros()),
            };
            for (kind, values) in [("m", m), ("v", v)] {
                moments.push(NamedTensor { name: adam::moment_name(kind, i), shape: shape.to_vec(), values });
            }
        }
        Ok(OptimiserState { moments, steps: self.steps })
    }

    /// Restores what [`state`](Self::state) gave (shapes checked by the loader).
    pub fn restore(&mut self, state: OptimiserState) -> imost_core::Result<()> {
        let moment = |kind: &str, i: usize| {
            let name = adam::moment_name(kind, i);
            let tensor = state
                .moments
                .iter()
                .find(|t| t.name == name)
                .ok_or_else(|| imost_core::Error::InvalidInput(format!("the checkpoint has no `{name}`")))?;
            let [rows, columns] = [tensor.shape[0], tensor.shape.get(1).copied().unwrap_or(1)];
            Ok::<_, imost_core::Error>(matrix(tensor.values.clone(), rows, columns, &training_device()).inner())
        };
        for (i, slot) in self.states.iter_mut().enumerate() {
            *slot = if state.steps == 0 {
                None
            } else {
                let momentum = AdaptiveMomentumState {
                    time: state.steps as usize,
                    moment_1: moment("m", i)?,
                    moment_2: moment("v", i)?,
                    max_moment_2: None,
                };
                Some(AdamState { momentum })
            };
        }
        self.steps = state.steps;
        Ok(())
    }
}
