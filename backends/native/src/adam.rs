//! Adam over the layers of a learner's networks, in place: the same update as the
//! candle backend's (β₁, β₂ and ε from `imost_learners::adam`, no weight decay), with
//! its moments and step count for checkpoints.

use imost_learners::adam::{self, BETA1, BETA2, EPSILON};
use imost_learners::weights::NamedTensor;

use crate::dense::{Dense, Layer};

/// Adam's state for a fixed list of networks: a first and second moment per parameter.
#[derive(Debug, Clone)]
pub struct Adam {
    m: Vec<Vec<Layer>>,
    v: Vec<Vec<Layer>>,
    step: u64,
    learning_rate: f64,
}

impl Adam {
    pub fn new(networks: &[&Dense], learning_rate: f64) -> Self {
        Self {
            m: networks.iter().map(|n| n.zeros_like()).collect(),
            v: networks.iter().map(|n| n.zeros_like()).collect(),
            step: 0,
            learning_rate,
        }
    }

    /// One update of `networks` (in the order given to [`Self::new`]) by `grads`.
    pub fn step(&mut self, networks: &mut [&mut Dense], grads: &[Vec<Layer>]) {
        self.step += 1;
        let step = i32::try_from(self.step).unwrap_or(i32::MAX);
        let scale_m = (1.0 / (1.0 - BETA1.powi(step))) as f32;
        let scale_v = (1.0 / (1.0 - BETA2.powi(step))) as f32;
        let (beta1, beta2, lr, eps) = (BETA1 as f32, BETA2 as f32, self.learning_rate as f32, EPSILON as f32);
        let layers = networks.iter_mut().flat_map(|n| n.layers.iter_mut());
        let moments = self.m.iter_mut().flatten().zip(self.v.iter_mut().flatten());
        for ((layer, g), (m, v)) in layers.zip(grads.iter().flatten()).zip(moments) {
            for (((theta, g), m), v) in
                layer.parameters_mut().into_iter().zip(g.parameters()).zip(m.parameters_mut()).zip(v.parameters_mut())
            {
                for (((theta, &g), m), v) in theta.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                    *m = *m * beta1 + g * (1.0 - beta1);
                    *v = *v * beta2 + g * g * (1.0 - beta2);
                    *theta -= (*m * scale_m) / ((*v * scale_v).sqrt() + eps) * lr;
                }
            }
        }
    }

    /// The moments as named tensors (`adam.m.{i}`, `adam.v.{i}`, variables in the order
    /// of the networks' tensors: each layer's weight, then its bias).
    pub fn moments(&self) -> Vec<NamedTensor> {
        let mut out = Vec::new();
        let mut i = 0;
        for (m, v) in self.m.iter().flatten().zip(self.v.iter().flatten()) {
            for (m_part, v_part, shape) in [
                (m.parameters()[0], v.parameters()[0], m.weight.shape().to_vec()),
                (m.parameters()[1], v.parameters()[1], m.bias.shape().to_vec()),
            ] {
                for (kind, values) in [("m", m_part), ("v", v_part)] {
                    out.push(NamedTensor {
                        name: adam::moment_name(kind, i),
                        shape: shape.clone(),
                        values: values.to_vec(),
                    });
                }
                i += 1;
            }
        }
        out
    }

    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Restores what [`Self::moments`] and [`Self::steps`] returned (shapes already
    /// checked by the loader against [`Self::moments`]).
    pub fn restore(&mut self, moments: &[NamedTensor], steps: u64) -> imost_core::Result<()> {
        let mut i = 0;
        for (m, v) in self.m.iter_mut().flatten().zip(self.v.iter_mut().flatten()) {
            for (m_part, v_part) in m.parameters_mut().into_iter().zip(v.parameters_mut()) {
                for (kind, slot) in [("m", m_part), ("v", v_part)] {
                    let name = adam::moment_name(kind, i);
                    let found = moments
                        .iter()
                        .find(|t| t.name == name)
                        .ok_or_else(|| imost_core::Error::InvalidInput(format!("the checkpoint has no `{name}`")))?;
                    if slot.len() != found.values.len() {
                        return Err(imost_core::Error::shape(name, slot.len(), found.values.len()));
                    }
                    slot.copy_from_slice(&found.values);
                }
                i += 1;
            }
        }
        self.step = steps;
        Ok(())
    }
}
