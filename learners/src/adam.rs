//! The optimiser every backend uses: Adam (Kingma & Ba 2015) without weight decay,
//! with the same constants everywhere, so the backends' loss curves can agree; and the
//! checkpoint file that keeps its state beside the weights.

use std::collections::HashMap;
use std::path::Path;

use crate::weights::{NamedTensor, WeightStack};

/// First-moment decay.
pub const BETA1: f64 = 0.9;
/// Second-moment decay.
pub const BETA2: f64 = 0.999;
/// Added to √v̂ (PyTorch's placement and value; burn's default differs, so it is set).
pub const EPSILON: f64 = 1e-8;

/// Name of the `kind` ("m" or "v") moment of the optimiser's `i`-th variable in a
/// checkpoint, variables in the order of the stacks' tensors.
pub fn moment_name(kind: &str, i: usize) -> String {
    format!("adam.{kind}.{i}")
}

const STEPS_KEY: &str = "adam.steps";

/// Writes a checkpoint file: the weights of `stacks`, Adam's `moments` and its step count.
pub fn save_checkpoint(
    stacks: &[&dyn WeightStack],
    moments: Vec<NamedTensor>,
    steps: u64,
    path: &Path,
) -> imost_core::Result<()> {
    let mut tensors = Vec::new();
    for stack in stacks {
        tensors.extend(stack.export()?);
    }
    tensors.extend(moments);
    let metadata = HashMap::from([(STEPS_KEY.to_owned(), steps.to_string())]);
    crate::weights::save_with_metadata(&tensors, Some(metadata), path)
}

/// Reads what [`save_checkpoint`] wrote: restores `stacks` and returns the moments (of
/// the shapes in `expected_moments`) and the step count; another shape or a missing
/// step count is refused before any stack changes.
pub fn load_checkpoint(
    stacks: &mut [&mut dyn WeightStack],
    expected_moments: &[NamedTensor],
    path: &Path,
) -> imost_core::Result<(Vec<NamedTensor>, u64)> {
    let steps: u64 = crate::weights::read_metadata(path)?
        .get(STEPS_KEY)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| imost_core::Error::parse(path, None, Some(STEPS_KEY), "missing or not a count"))?;
    let moments = crate::weights::load(expected_moments, path)?;
    crate::weights::load_stacks(stacks, path)?;
    Ok((moments, steps))
}
