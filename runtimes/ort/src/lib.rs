//! The ort backend: user-supplied ONNX models on onnxruntime, behind imost's
//! [`ModelRunner`](imost_core::model::ModelRunner) contract.
//!
//! onnxruntime is loaded at run time (`load-dynamic`) from `ORT_DYLIB_PATH`;
//! `cargo xtask setup-onnxruntime` unpacks the library from the PyPI wheel and prints
//! the line to set it. Without the crate feature `onnxruntime` this crate is empty, so
//! `cargo test --workspace` needs no native library.

#[cfg(feature = "onnxruntime")]
mod runner;

#[cfg(feature = "onnxruntime")]
pub use runner::OrtRunner;
