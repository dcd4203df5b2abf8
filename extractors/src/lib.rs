//! Backend-free dense feature extractors. Each is a
//! [`FeatureExtractor`](imost_core::FeatureExtractor) built from a typetag config and
//! registered for `imost list`.

pub mod blur;
pub mod lab;
pub mod lab_texture;

pub use lab_texture::{LabTexture, LabTextureConfig};
