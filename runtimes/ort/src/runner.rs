//! [`OrtRunner`]: one onnxruntime session over an ONNX file, f32 tensors in and out.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use imost_core::model::{ModelRunner, Runtime, Tensor, TensorSpec, describe};
use imost_core::{Error, Result};
use ort::environment::Environment;
use ort::session::Session;
use ort::value::{TensorElementType, ValueType};

/// The variable naming the onnxruntime shared library.
pub const DYLIB_VARIABLE: &str = "ORT_DYLIB_PATH";

fn backend_error(message: impl std::fmt::Display) -> Error {
    Error::Backend { backend: "ort", message: message.to_string() }
}

/// The process-wide onnxruntime environment, loaded once from `ORT_DYLIB_PATH`.
fn environment() -> Result<&'static Environment> {
    static ENVIRONMENT: OnceLock<std::result::Result<Environment, String>> = OnceLock::new();
    ENVIRONMENT
        .get_or_init(|| {
            let path = std::env::var_os(DYLIB_VARIABLE).map(PathBuf::from).ok_or_else(|| {
                format!(
                    "{DYLIB_VARIABLE} is not set: run `eval \"$(cargo xtask setup-onnxruntime)\"` or point it at \
                     libonnxruntime.so"
                )
            })?;
            let builder =
                ort::init_from(&path).map_err(|e| format!("cannot load onnxruntime from {}: {e}", path.display()))?;
            builder.with_name("imost").build().map_err(|e| format!("cannot start onnxruntime: {e}"))
        })
        .as_ref()
        .map_err(backend_error)
}

/// An ONNX model on onnxruntime.
#[derive(Debug)]
pub struct OrtRunner {
    path: PathBuf,
    inputs: Vec<TensorSpec>,
    outputs: Vec<TensorSpec>,
    // `Session::run` takes `&mut self`; frames are annotated one at a time anyway.
    session: Mutex<Session>,
}

fn spec(path: &Path, name: &str, dtype: &ValueType) -> Result<TensorSpec> {
    match dtype {
        ValueType::Tensor { ty: TensorElementType::Float32, shape, .. } => {
            Ok(TensorSpec { name: name.to_owned(), shape: shape.iter().map(|&d| usize::try_from(d).ok()).collect() })
        }
        other => Err(Error::shape(format!("{}: `{name}`", path.display()), "a float32 tensor", other.to_string())),
    }
}

impl OrtRunner {
    /// Loads `path` into a new session.
    pub fn open(path: &Path) -> Result<Self> {
        let environment = environment()?;
        let fail = |e: ort::Error| backend_error(format!("{}: {e}", path.display()));
        let session = Session::builder(environment).map_err(fail)?.commit_from_file(path).map_err(fail)?;
        let inputs = session.inputs().iter().map(|o| spec(path, o.name(), o.dtype())).collect::<Result<_>>()?;
        let outputs = session.outputs().iter().map(|o| spec(path, o.name(), o.dtype())).collect::<Result<_>>()?;
        Ok(Self { path: path.to_owned(), inputs, outputs, session: Mutex::new(session) })
    }
}

impl ModelRunner for OrtRunner {
    fn inputs(&self) -> &[TensorSpec] {
        &self.inputs
    }

    fn outputs(&self) -> &[TensorSpec] {
        &self.outputs
    }

    fn run(&self, inputs: &[(&str, &Tensor)]) -> Result<Vec<Tensor>> {
        let fail = |e: ort::Error| backend_error(format!("{}: {e}", self.path.display()));
        let mut values = Vec::with_capacity(inputs.len());
        for (name, tensor) in inputs {
            let Some(spec) = self.inputs.iter().find(|s| s.name == *name) else {
                return Err(Error::shape(
                    format!("{} inputs", self.path.display()),
                    describe(&self.inputs),
                    format!("an input named `{name}`"),
                ));
            };
            if !spec.accepts(&tensor.shape) {
                return Err(Error::shape(
                    format!("{} input", self.path.display()),
                    spec,
                    format!("{:?}", tensor.shape),
                ));
            }
            let shape: Vec<i64> = tensor.shape.iter().map(|&d| d as i64).collect();
            let value = ort::value::Tensor::from_array((shape, tensor.data.clone())).map_err(fail)?;
            values.push((name.to_string(), value.into_dyn()));
        }
        let mut session = self.session.lock().map_err(|_| backend_error("a previous run panicked"))?;
        let outputs = session.run(values).map_err(fail)?;
        self.outputs
            .iter()
            .map(|spec| {
                let value =
                    outputs.get(&spec.name).ok_or_else(|| backend_error(format!("no output `{}`", spec.name)))?;
                let (shape, data) = value.try_extract_tensor::<f32>().map_err(fail)?;
                let shape = shape.iter().map(|&d| usize::try_from(d).map_err(|_| backend_error("negative dim")));
                Tensor::new(shape.collect::<Result<_>>()?, data.to_vec())
            })
            .collect()
    }
}

imost_core::register_runtime!(Runtime::Ort, |path| Ok(Box::new(OrtRunner::open(path)?)));
