//! Backend-free annotators: they turn footprint prompts into traversability masks
//! (paper Sec. III-B). Each is an [`Annotator`](imost_core::Annotator) built from a
//! typetag config and registered for `imost list`. The segment-based prediction
//! [`Refiner`](imost_core::Refiner) lives here too, beside the segmentation it shares.

pub mod fastsam;
pub mod felzenszwalb;
pub mod felzenszwalb_prompt;
pub mod footprint;
pub mod ground_truth;
pub mod growth;
pub mod knn;
pub mod prompt;
pub mod segment_mean;
pub mod segmentation_metrics;
pub mod slic;

pub use fastsam::{FastSam, FastSamConfig};
pub use felzenszwalb_prompt::{FelzenszwalbPrompt, FelzenszwalbPromptConfig};
pub use footprint::{FootprintAnnotator, FootprintAnnotatorConfig};
pub use knn::{Knn, KnnConfig};
pub use segment_mean::{SegmentMean, SegmentMeanConfig};
pub use slic::{Slic, SlicConfig};
