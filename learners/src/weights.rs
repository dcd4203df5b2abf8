//! The learners' weights file: safetensors, one f32 tensor per linear layer weight
//! (`{stack}.layer{i}.weight`, out × in) and bias (`.bias`), the same for every backend,
//! so weights trained on one backend load on another.

use std::collections::HashMap;
use std::path::Path;

use imost_core::Error;
use imost_core::init::LinearInit;
use safetensors::tensor::{Dtype, TensorView};

pub use imost_core::NamedTensor;

/// The tensors of a stack of linear layers, in file order.
pub fn stack_tensors(stack: &str, layers: &[LinearInit]) -> Vec<NamedTensor> {
    layers
        .iter()
        .enumerate()
        .flat_map(|(i, l)| {
            [
                NamedTensor {
                    name: format!("{stack}.layer{i}.weight"),
                    shape: vec![l.outputs, l.inputs],
                    values: l.weight.clone(),
                },
                NamedTensor { name: format!("{stack}.layer{i}.bias"), shape: vec![l.outputs], values: l.bias.clone() },
            ]
        })
        .collect()
}

/// Rebuilds the layers of `stack` from `tensors` (as [`load`] returns them).
pub fn stack_layers(stack: &str, tensors: &[NamedTensor]) -> Vec<LinearInit> {
    let find = |name: String| tensors.iter().find(|t| t.name == name);
    (0..)
        .map_while(|i| {
            let weight = find(format!("{stack}.layer{i}.weight"))?;
            let bias = find(format!("{stack}.layer{i}.bias"))?;
            Some(LinearInit {
                inputs: weight.shape[1],
                outputs: weight.shape[0],
                weight: weight.values.clone(),
                bias: bias.values.clone(),
            })
        })
        .collect()
}

/// A backend's stack of layers as the weights file sees it.
pub trait WeightStack {
    /// Its tensors on the host, in the file layout.
    fn export(&self) -> imost_core::Result<Vec<NamedTensor>>;

    /// Replaces its weights by `tensors`, already checked against [`export`](Self::export)'s shapes.
    fn import(&mut self, tensors: &[NamedTensor]) -> imost_core::Result<()>;
}

/// Writes the weights of `stacks` to one file.
pub fn save_stacks(stacks: &[&dyn WeightStack], path: &Path) -> imost_core::Result<()> {
    save(&export_stacks(stacks)?, path)
}

/// Restores weights written by any backend into `stacks`; a missing tensor or another
/// shape is refused before any stack changes.
pub fn load_stacks(stacks: &mut [&mut dyn WeightStack], path: &Path) -> imost_core::Result<()> {
    let mut expected = Vec::new();
    for stack in stacks.iter() {
        expected.extend(stack.export()?);
    }
    let loaded = load(&expected, path)?;
    for stack in stacks.iter_mut() {
        stack.import(&loaded)?;
    }
    Ok(())
}

/// The weights of `stacks`, in file order.
pub fn export_stacks(stacks: &[&dyn WeightStack]) -> imost_core::Result<Vec<NamedTensor>> {
    let mut tensors = Vec::new();
    for stack in stacks {
        tensors.extend(stack.export()?);
    }
    Ok(tensors)
}

/// Puts `tensors` (as [`export_stacks`] gives them) into `stacks`; a missing, extra or
/// reshaped tensor, or a non-finite value, is refused before any stack changes.
pub fn import_stacks(stacks: &mut [&mut dyn WeightStack], tensors: &[NamedTensor]) -> imost_core::Result<()> {
    let mut expected = Vec::new();
    for stack in stacks.iter() {
        expected.extend(stack.export()?);
    }
    if expected.len() != tensors.len() {
        return Err(Error::shape("learner weights", format!("{} tensors", expected.len()), tensors.len()));
    }
    for (want, given) in expected.iter().zip(tensors) {
        if want.name != given.name || want.shape != given.shape || given.values.len() != want.values.len() {
            return Err(Error::shape(
                format!("learner tensor `{}`", want.name),
                format!("{:?}", want.shape),
                format!("`{}` {:?}", given.name, given.shape),
            ));
        }
        if let Some(bad) = given.values.iter().find(|v| !v.is_finite()) {
            return Err(Error::InvalidInput(format!("learner tensor `{}` holds a non-finite value {bad}", given.name)));
        }
    }
    for stack in stacks.iter_mut() {
        stack.import(tensors)?;
    }
    Ok(())
}

fn write_error(path: &Path, message: String) -> Error {
    Error::Parse { path: path.to_owned(), line: None, column: None, message }
}

/// Writes `tensors` to `path` (little-endian f32).
pub fn save(tensors: &[NamedTensor], path: &Path) -> imost_core::Result<()> {
    save_with_metadata(tensors, None, path)
}

/// [`save`] with string metadata in the file's header (a checkpoint's step count).
pub fn save_with_metadata(
    tensors: &[NamedTensor],
    metadata: Option<HashMap<String, String>>,
    path: &Path,
) -> imost_core::Result<()> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|t| (t.name.clone(), t.values.iter().flat_map(|v| v.to_le_bytes()).collect(), t.shape.clone()))
        .collect();
    let views = bytes
        .iter()
        .map(|(name, data, shape)| {
            TensorView::new(Dtype::F32, shape.clone(), data)
                .map(|view| (name.clone(), view))
                .map_err(|e| write_error(path, format!("cannot write tensor `{name}`: {e}")))
        })
        .collect::<imost_core::Result<Vec<_>>>()?;
    safetensors::serialize_to_file(views, metadata, path)
        .map_err(|e| write_error(path, format!("cannot write weights: {e}")))
}

/// Reads the tensors named in `expected` from `path`, refusing a missing tensor, another
/// shape or another dtype; the caller applies them only when all are good.
pub fn load(expected: &[NamedTensor], path: &Path) -> imost_core::Result<Vec<NamedTensor>> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_owned(), source })?;
    let file = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| write_error(path, format!("not a safetensors weights file: {e}")))?;
    let available: HashMap<String, TensorView<'_>> = file.tensors().into_iter().collect();
    expected
        .iter()
        .map(|want| {
            let view = available
                .get(&want.name)
                .ok_or_else(|| write_error(path, format!("tensor `{}` is missing", want.name)))?;
            if view.shape() != want.shape.as_slice() || view.dtype() != Dtype::F32 {
                return Err(Error::shape(
                    format!("{} tensor `{}`", path.display(), want.name),
                    format!("{:?} F32", want.shape),
                    format!("{:?} {:?}", view.shape(), view.dtype()),
                ));
            }
            let values: Vec<f32> =
                view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
                return Err(write_error(path, format!("tensor `{}` holds a non-finite value {bad}", want.name)));
            }
            Ok(NamedTensor { name: want.name.clone(), shape: want.shape.clone(), values })
        })
        .collect()
}

/// The string metadata of a file [`save_with_metadata`] wrote.
pub fn read_metadata(path: &Path) -> imost_core::Result<HashMap<String, String>> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_owned(), source })?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| write_error(path, format!("not a safetensors file: {e}")))?;
    Ok(header.metadata().clone().unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_other_shapes() {
        let layers = imost_core::init::mlp(3, "t", &[3, 4, 2]);
        let tensors = stack_tensors("mlp", &layers);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        save(&tensors, &path).unwrap();
        let loaded = load(&tensors, &path).unwrap();
        assert_eq!(loaded, tensors);
        assert_eq!(stack_layers("mlp", &loaded), layers);
        let wider = stack_tensors("mlp", &imost_core::init::mlp(3, "t", &[4, 4, 2]));
        let message = load(&wider, &path).unwrap_err().to_string();
        assert!(message.contains("[4, 4]") && message.contains("[4, 3]"), "{message}");
        let other = stack_tensors("head", &layers);
        assert!(load(&other, &path).unwrap_err().to_string().contains("`head.layer0.weight` is missing"));
        std::fs::write(&path, b"garbage").unwrap();
        assert!(load(&tensors, &path).unwrap_err().to_string().contains("not a safetensors"));
    }
}
