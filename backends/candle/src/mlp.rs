//! A stack of linear layers on candle, built from the initial weights
//! `imost-learners` draws, and its tensors for the shared weights file.

use candle_core::{Device, Tensor, Var};
use imost_core::init::LinearInit;
use imost_learners::weights::{NamedTensor, WeightStack};

use crate::Result;

/// Linear layers with ReLU between them (none after the last).
#[derive(Debug)]
pub struct Mlp {
    /// Prefix of its tensors' names in a weights file.
    name: &'static str,
    /// (weight out×in, bias out) per layer.
    layers: Vec<(Var, Var)>,
}

impl Mlp {
    pub fn new(name: &'static str, init: &[LinearInit], device: &Device) -> Result<Self> {
        let layers = init
            .iter()
            .map(|l| {
                Ok((
                    Var::from_vec(l.weight.clone(), (l.outputs, l.inputs), device)?,
                    Var::from_vec(l.bias.clone(), l.outputs, device)?,
                ))
            })
            .collect::<Result<_>>()?;
        Ok(Self { name, layers })
    }

    /// Every trainable variable, for the optimiser.
    pub fn vars(&self) -> Vec<Var> {
        self.layers.iter().flat_map(|(w, b)| [w.clone(), b.clone()]).collect()
    }

    /// `x` is rows × inputs.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(&w.as_tensor().t()?)?.broadcast_add(b.as_tensor())?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            }
        }
        Ok(h)
    }
}

impl WeightStack for Mlp {
    fn export(&self) -> imost_core::Result<Vec<NamedTensor>> {
        let layers = self
            .layers
            .iter()
            .map(|(w, b)| {
                let (outputs, inputs) = w.as_tensor().dims2()?;
                Ok(LinearInit {
                    inputs,
                    outputs,
                    weight: w.as_tensor().flatten_all()?.to_vec1()?,
                    bias: b.as_tensor().to_vec1()?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(imost_learners::weights::stack_tensors(self.name, &layers))
    }

    fn import(&mut self, tensors: &[NamedTensor]) -> imost_core::Result<()> {
        let layers = imost_learners::weights::stack_layers(self.name, tensors);
        let set = || -> Result<()> {
            for ((w, b), l) in self.layers.iter().zip(layers) {
                w.set(&Tensor::from_vec(l.weight, (l.outputs, l.inputs), w.device())?)?;
                b.set(&Tensor::from_vec(l.bias, l.outputs, b.device())?)?;
            }
            Ok(())
        };
        set().map_err(Into::into)
    }
}
