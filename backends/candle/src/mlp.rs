//! A stack of linear layers on candle, initialised from [`imost_core::init`] so every
//! backend starts from the same parameters, and weights files holding several stacks.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};

use crate::Result;

/// Linear layers with ReLU between them (none after the last).
#[derive(Debug)]
pub struct Mlp {
    /// Prefix of its tensors' names in a weights file.
    name: String,
    /// (weight out×in, bias out) per layer.
    layers: Vec<(Var, Var)>,
}

impl Mlp {
    /// Builds the layers from seeded initial values; `name` prefixes the tensor names.
    pub fn new(name: &str, init: &[imost_core::init::LinearInit], device: &Device) -> Result<Self> {
        let layers = init
            .iter()
            .map(|l| {
                Ok((
                    Var::from_vec(l.weight.clone(), (l.outputs, l.inputs), device)?,
                    Var::from_vec(l.bias.clone(), l.outputs, device)?,
                ))
            })
            .collect::<Result<_>>()?;
        Ok(Self { name: name.to_owned(), layers })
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

    /// Its variables by tensor name (`{name}.layer{i}.weight`, `.bias`).
    fn named(&self) -> Vec<(String, &Var)> {
        let mut out = Vec::new();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            out.push((format!("{}.layer{i}.weight", self.name), w));
            out.push((format!("{}.layer{i}.bias", self.name), b));
        }
        out
    }
}

/// Writes the weights of `mlps` to one safetensors file.
pub fn save(mlps: &[&Mlp], path: &Path) -> imost_core::Result<()> {
    let tensors: HashMap<String, Tensor> =
        mlps.iter().flat_map(|m| m.named()).map(|(name, var)| (name, var.as_tensor().clone())).collect();
    candle_core::safetensors::save(&tensors, path).map_err(|e| imost_core::Error::Parse {
        path: path.to_owned(),
        line: None,
        column: None,
        message: format!("cannot write weights: {e}"),
    })
}

/// Restores weights written by [`save`]; refuses missing tensors and tensors of another
/// shape, leaving the current weights untouched.
pub fn load(mlps: &[&Mlp], path: &Path, device: &Device) -> imost_core::Result<()> {
    let fail = |message: String| imost_core::Error::Parse { path: path.to_owned(), line: None, column: None, message };
    let tensors =
        candle_core::safetensors::load(path, device).map_err(|e| fail(format!("cannot read weights: {e}")))?;
    let mut staged = Vec::new();
    for (name, var) in mlps.iter().flat_map(|m| m.named()) {
        let loaded = tensors.get(&name).ok_or_else(|| fail(format!("tensor `{name}` is missing")))?;
        if loaded.dims() != var.as_tensor().dims() || loaded.dtype() != DType::F32 {
            return Err(imost_core::Error::shape(
                format!("{} tensor `{name}`", path.display()),
                format!("{:?} f32", var.as_tensor().dims()),
                format!("{:?} {:?}", loaded.dims(), loaded.dtype()),
            ));
        }
        staged.push((var, loaded.clone(), name));
    }
    for (var, tensor, name) in staged {
        var.set(&tensor).map_err(|e| fail(format!("cannot set `{name}`: {e}")))?;
    }
    Ok(())
}
