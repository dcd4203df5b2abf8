//! Backend-free annotators: they turn footprint prompts into traversability masks
//! (paper Sec. III-B). Each is an [`Annotator`](imost_core::Annotator) built from a
//! typetag config and registered for `imost list`.

pub mod fastsam;
pub mod felzenszwalb;
pub mod felzenszwalb_prompt;
pub mod footprint;
pub mod knn;
pub mod prompt;
pub mod segmentation_metrics;
pub mod slic;

pub use fastsam::{FastSam, FastSamConfig};
pub use felzenszwalb_prompt::{FelzenszwalbPrompt, FelzenszwalbPromptConfig};
pub use footprint::{FootprintAnnotator, FootprintAnnotatorConfig};
pub use knn::{Knn, KnnConfig};
pub use slic::{Slic, SlicConfig};
