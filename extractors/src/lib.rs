//! Dense feature extractors, backend-free (user models run through
//! [`imost_core::model`]). Each is a
//! [`FeatureExtractor`](imost_core::FeatureExtractor) built from a typetag config and
//! registered for `imost list`.

pub mod lab_texture;
pub mod onnx_backbone;

pub use lab_texture::{LabTexture, LabTextureConfig};
pub use onnx_backbone::{OnnxBackbone, OnnxBackboneConfig};
