//! What the online loop shows a viewer as it goes: a [`StreamLog`] is given each train
//! frame once it is learnt from, and the test frames' predictions after each stage. The
//! loop computes what it hands over only while a log is attached, and nothing it hands
//! over changes what is learnt (the run's weights and numbers are those of a run without
//! one). The rerun file writer is the `imost-rerun` crate (`imost run --rerun`).

use std::sync::{Arc, Mutex};

use imost_core::{Mask, Result, RgbImage, ScoreMap};

/// One train frame, at the working size, handed over once the learning thread has
/// learnt from it: what it was shown, what it was told and what it made of it.
#[derive(Debug)]
pub struct LearntFrame<'a> {
    /// Its place in the stream (0, 1, …): the viewer's `frame` timeline.
    pub sequence: u64,
    /// The walk's frame index (the node's id; the session's sequence number live).
    pub id: u64,
    pub scene: &'a str,
    /// Its stamp in seconds (the viewer's `stamp` timeline).
    pub stamp_s: f64,
    pub image: &'a RgbImage,
    /// The traversability the run would report for it with the learner as it was just
    /// before learning from it (all earlier frames learnt, this one not yet).
    pub prediction: &'a ScoreMap,
    /// The annotator's mask grown from the footprints (paper Sec. III-B).
    pub annotation: &'a Mask,
    /// (x, y) pixels of the projected footprints ahead of the frame (eq. 1).
    pub footprints: &'a [(f64, f64)],
    /// The memory's cluster of the frame's node, if it made one (too few traversable
    /// pixels make none) and the memory still holds it.
    pub cluster: Option<usize>,
    /// Nodes in the memory after the frame.
    pub memory_nodes: usize,
    /// The learner steps taken on this frame: the total loss and its weighted terms, each
    /// averaged over the steps; `None` when no step was taken.
    pub loss: Option<FrameLoss>,
}

/// The losses of one frame's learner steps, averaged over them.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLoss {
    pub steps: usize,
    pub total: f32,
    /// By name (`"trav"`, `"reco"`, ...), as the learner reports them.
    pub terms: Vec<(&'static str, f32)>,
}

/// One test frame's prediction after a stage, at the input's size.
#[derive(Debug)]
pub struct TestPrediction<'a> {
    /// The last train frame of the stage (its `sequence`), or of the stream for the final
    /// evaluation: the learner as it was once that frame was learnt.
    pub after: u64,
    /// That train frame's stamp.
    pub after_stamp_s: f64,
    /// The stage's scene (the scene of the train frames just learnt).
    pub stage: &'a str,
    /// The test frame: its walk index, scene, image and ground truth.
    pub id: u64,
    pub scene: &'a str,
    pub image: &'a RgbImage,
    pub truth: &'a Mask,
    /// The map the run reports for it (gated when the config gates).
    pub prediction: &'a ScoreMap,
}

/// Where the online loop's visual log goes (a rerun recording, say). Errors stop the run:
/// a log that cannot be written is not silently cut short.
pub trait StreamLog: Send + std::fmt::Debug {
    /// A train frame, once learnt from, in stream order.
    fn learnt(&mut self, frame: &LearntFrame<'_>) -> Result<()>;
    /// A test frame's prediction after a stage; every test frame of the walk in turn.
    fn test_prediction(&mut self, prediction: &TestPrediction<'_>) -> Result<()>;
    /// The stream and its evaluation are over: write out what is buffered.
    fn finish(&mut self) -> Result<()>;
}

/// A log shared by the caller and the learning thread.
pub type SharedLog = Arc<Mutex<dyn StreamLog>>;

/// Runs `f` on `log`, a panicked writer's lock taken over as it is.
pub(crate) fn with_log<T>(log: &SharedLog, f: impl FnOnce(&mut dyn StreamLog) -> T) -> T {
    let mut guard = log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    f(&mut *guard)
}
