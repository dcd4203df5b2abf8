//! Backend-free annotators: they turn footprint prompts into traversability masks
//! (paper Sec. III-B). Each is an [`Annotator`](imost_core::Annotator) built from a
//! typetag config and registered for `imost list`.

pub mod felzenszwalb;
pub mod felzenszwalb_prompt;
pub mod footprint;
pub mod prompt;

pub use felzenszwalb_prompt::{FelzenszwalbPrompt, FelzenszwalbPromptConfig};
pub use footprint::{FootprintAnnotator, FootprintAnnotatorConfig};
