//! The model-runner contract: a user-supplied network file (ONNX, TorchScript) run by
//! whichever inference runtime this build links, behind one small trait, so that
//! FastSAM's annotator and the ONNX feature extractors never name a runtime.

use std::fmt;
use std::path::Path;

use crate::error::{ConfigError, Error, Result};

/// A dense f32 tensor in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    /// A tensor of `shape` over `data`; the lengths must agree.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        let expected: usize = shape.iter().product();
        if expected != data.len() {
            return Err(Error::shape("tensor data", format!("{expected} values for {shape:?}"), data.len()));
        }
        Ok(Self { shape, data })
    }
}

/// A model input or output as the file declares it: `None` is a dynamic dimension.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<Option<usize>>,
}

impl TensorSpec {
    /// Whether a concrete `shape` fits this declaration.
    pub fn accepts(&self, shape: &[usize]) -> bool {
        self.shape.len() == shape.len() && self.shape.iter().zip(shape).all(|(d, s)| d.is_none_or(|d| d == *s))
    }
}

impl fmt::Display for TensorSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let dims: Vec<String> = self.shape.iter().map(|d| d.map_or("?".to_owned(), |d| d.to_string())).collect();
        write!(f, "`{}` [{}]", self.name, dims.join(", "))
    }
}

/// A readable list of a model's tensors, for error messages.
pub fn describe(specs: &[TensorSpec]) -> String {
    if specs.is_empty() {
        "none".to_owned()
    } else {
        specs.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ")
    }
}

/// A loaded network: named f32 tensors in, named f32 tensors out.
///
/// ## Design
/// Runners are shared across frames (`&self`); one that needs exclusive access to its
/// session (onnxruntime's) locks internally. Inputs and outputs are declared up front so
/// callers check a user's model once, at build time, and name the expected and found
/// shapes when it does not fit.
pub trait ModelRunner: Send + Sync + fmt::Debug {
    /// The inputs the model declares, in order.
    fn inputs(&self) -> &[TensorSpec];
    /// The outputs the model declares, in order.
    fn outputs(&self) -> &[TensorSpec];
    /// Runs the model; returns every declared output, in declaration order.
    fn run(&self, inputs: &[(&str, &Tensor)]) -> Result<Vec<Tensor>>;
}

/// The inference runtimes a model file can run on (`runtime = "..."` in TOML).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Runtime {
    /// onnxruntime through the `ort` crate (ONNX files).
    Ort,
    /// libtorch through the `tch` crate (TorchScript files).
    Tch,
}

impl Runtime {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ort => "ort",
            Self::Tch => "tch",
        }
    }
}

impl fmt::Display for Runtime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A runtime's entry in the registry: how it opens a model file.
#[derive(Debug)]
pub struct RuntimeEntry {
    pub runtime: Runtime,
    pub open: fn(&Path) -> Result<Box<dyn ModelRunner>>,
}

inventory::collect!(RuntimeEntry);

/// Registers a runtime's model loader; the crate must be linked into the binary.
#[macro_export]
macro_rules! register_runtime {
    ($runtime:expr, $open:expr) => {
        $crate::__private::inventory::submit! {
            $crate::model::RuntimeEntry { runtime: $runtime, open: $open }
        }
    };
}

/// The runtimes linked into this build.
pub fn linked_runtimes() -> Vec<Runtime> {
    let mut runtimes: Vec<Runtime> = inventory::iter::<RuntimeEntry>.into_iter().map(|e| e.runtime).collect();
    runtimes.sort();
    runtimes.dedup();
    runtimes
}

/// Opens `path` on `runtime`. A runtime this build lacks is a config error at `key`.
pub fn open_model(runtime: Runtime, path: &Path, key: &str) -> Result<Box<dyn ModelRunner>> {
    let entry = inventory::iter::<RuntimeEntry>.into_iter().find(|e| e.runtime == runtime).ok_or_else(|| {
        let linked: Vec<&str> = linked_runtimes().into_iter().map(Runtime::as_str).collect();
        ConfigError::invalid(
            key,
            format!(
                "imost was built without the `{runtime}` runtime: rebuild with `--features {runtime}` \
                 (see the README); this build has: {}",
                if linked.is_empty() { "none".to_owned() } else { linked.join(", ") }
            ),
        )
    })?;
    if !path.is_file() {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "model file not found")));
    }
    (entry.open)(path)
}

/// [`open_model`] for a component's `build`: every failure is a config error, at
/// `runtime` when the runtime is missing and at `model` otherwise.
pub fn open_model_for_config(runtime: Runtime, path: &Path) -> Result<Box<dyn ModelRunner>, ConfigError> {
    open_model(runtime, path, "runtime").map_err(|e| match e {
        Error::Config(config) => config,
        other => ConfigError::invalid("model", other.to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_accept_fitting_shapes_only() {
        let spec = TensorSpec { name: "images".into(), shape: vec![Some(1), Some(3), None, None] };
        assert!(spec.accepts(&[1, 3, 64, 48]));
        assert!(!spec.accepts(&[1, 1, 64, 48]));
        assert!(!spec.accepts(&[1, 3, 64]));
        assert_eq!(spec.to_string(), "`images` [1, 3, ?, ?]");
        assert!(Tensor::new(vec![2, 3], vec![0.0; 5]).is_err());
    }

    #[test]
    fn an_unlinked_runtime_is_a_config_error_naming_the_feature() {
        let message = open_model(Runtime::Tch, Path::new("model.pt"), "annotator.runtime").unwrap_err().to_string();
        assert!(message.contains("annotator.runtime") && message.contains("--features tch"), "{message}");
    }
}
