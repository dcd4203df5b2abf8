//! A stack of linear layers on candle, built from the initial weights
//! `imost-learners` draws, and its tensors for the shared weights file.

use candle_core::{Device, Tensor, Var};
use imost_core::init::LinearInit;
use imost_learners::weights::NamedTensor;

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

    /// Its weights on the host, in the shared file layout.
    pub fn export(&self) -> Result<Vec<NamedTensor>> {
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

    /// Sets its weights from tensors already checked against [`export`](Self::export)'s shapes.
    pub fn import(&self, tensors: &[NamedTensor]) -> Result<()> {
        let layers = imost_learners::weights::stack_layers(self.name, tensors);
        for ((w, b), l) in self.layers.iter().zip(layers) {
            w.set(&Tensor::from_vec(l.weight, (l.outputs, l.inputs), w.device())?)?;
            b.set(&Tensor::from_vec(l.bias, l.outputs, b.device())?)?;
        }
        Ok(())
    }
}

/// Writes the weights of `mlps` to one file.
pub fn save(mlps: &[&Mlp], path: &std::path::Path) -> imost_core::Result<()> {
    let mut tensors = Vec::new();
    for mlp in mlps {
        tensors.extend(mlp.export()?);
    }
    imost_learners::weights::save(&tensors, path)
}

/// Restores weights written by any backend; refuses missing tensors and other shapes,
/// leaving the current weights untouched.
pub fn load(mlps: &[&Mlp], path: &std::path::Path) -> imost_core::Result<()> {
    let mut expected = Vec::new();
    for mlp in mlps {
        expected.extend(mlp.export()?);
    }
    let loaded = imost_learners::weights::load(&expected, path)?;
    for mlp in mlps {
        mlp.import(&loaded)?;
    }
    Ok(())
}
