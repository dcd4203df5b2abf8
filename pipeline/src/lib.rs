//! The online loop of the paper on a walk ([`run`], in [`stream`]) and what it keeps and
//! writes: checkpoints to resume from ([`checkpoint`]), the decision threshold that
//! follows the scene ([`decision`]), the run's report ([`report`]) and its overlays
//! ([`overlay`]), with every image worked at the configured resolution and
//! every map brought back to the input's (`resolution`); prediction from a finished run's weights ([`predict`]); and what a viewer is shown as the loop goes ([`visual_log`]). It builds every component through the registry, so it runs whichever
//! plugins the binary links.

pub mod checkpoint;
pub mod context;
pub mod decision;
pub mod overlay;
pub mod predict;
pub mod report;
mod resolution;
pub mod session;
pub mod stream;
pub mod visual_log;

pub use predict::{LivePredictor, Prediction};
pub use session::{Annotation, Session, SessionOptions};
pub use stream::{RunOptions, check_runnable, run, write_config_copy};
pub use visual_log::{SharedLog, StreamLog};
