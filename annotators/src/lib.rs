//! Backend-free annotators: they turn footprint prompts into traversability masks
//! (paper Sec. III-B). Each is an [`Annotator`](imost_core::Annotator) built from a
//! typetag config and registered for `imost list`.

pub mod footprint;

pub use footprint::{FootprintAnnotator, FootprintAnnotatorConfig};
