//! A stack of linear layers on candle, initialised from [`imost_core::init`] so every
//! backend starts from the same parameters.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};

use crate::Result;

/// Linear layers with ReLU between them (none after the last).
#[derive(Debug)]
pub struct Mlp {
    /// (weight out×in, bias out) per layer.
    layers: Vec<(Var, Var)>,
}

impl Mlp {
    /// Builds the layers from seeded initial values.
    pub fn new(init: &[imost_core::init::LinearInit], device: &Device) -> Result<Self> {
        let layers = init
            .iter()
            .map(|l| {
                Ok((
                    Var::from_vec(l.weight.clone(), (l.outputs, l.inputs), device)?,
                    Var::from_vec(l.bias.clone(), l.outputs, device)?,
                ))
            })
            .collect::<Result<_>>()?;
        Ok(Self { layers })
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

    fn named(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            out.insert(format!("layer{i}.weight"), w.as_tensor().clone());
            out.insert(format!("layer{i}.bias"), b.as_tensor().clone());
        }
        out
    }

    /// Writes the weights as safetensors.
    pub fn save(&self, path: &Path) -> imost_core::Result<()> {
        candle_core::safetensors::save(&self.named(), path).map_err(|e| imost_core::Error::Parse {
            path: path.to_owned(),
            line: None,
            column: None,
            message: format!("cannot write weights: {e}"),
        })
    }

    /// Restores weights written by [`save`](Self::save); refuses missing tensors and
    /// tensors of another shape, leaving the current weights untouched.
    pub fn load(&self, path: &Path, device: &Device) -> imost_core::Result<()> {
        let fail =
            |message: String| imost_core::Error::Parse { path: path.to_owned(), line: None, column: None, message };
        let tensors =
            candle_core::safetensors::load(path, device).map_err(|e| fail(format!("cannot read weights: {e}")))?;
        let mut staged = Vec::new();
        for (name, current) in self.named() {
            let loaded = tensors.get(&name).ok_or_else(|| fail(format!("tensor `{name}` is missing")))?;
            if loaded.dims() != current.dims() || loaded.dtype() != DType::F32 {
                return Err(imost_core::Error::shape(
                    format!("{} tensor `{name}`", path.display()),
                    format!("{:?} f32", current.dims()),
                    format!("{:?} {:?}", loaded.dims(), loaded.dtype()),
                ));
            }
            staged.push((name, loaded.clone()));
        }
        for (i, (w, b)) in self.layers.iter().enumerate() {
            for (var, name) in [(w, format!("layer{i}.weight")), (b, format!("layer{i}.bias"))] {
                if let Some((_, t)) = staged.iter().find(|(n, _)| *n == name) {
                    var.set(t).map_err(|e| fail(format!("cannot set `{name}`: {e}")))?;
                }
            }
        }
        Ok(())
    }
}
