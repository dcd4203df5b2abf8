//! The `Learner` contract: trained from memory samples, predicts per-pixel traversability.

use std::path::Path;

use rand::RngCore;

use crate::error::Result;
use crate::features::FeatureMap;
use crate::mask::ScoreMap;
use crate::node::{ImageNode, NodeId};

/// What one training step did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrainReport {
    /// The total loss that was minimised.
    pub loss: f32,
    /// Its weighted terms by name (`"trav"`, `"reco"`, ...).
    pub terms: Vec<(&'static str, f32)>,
    /// Mean reconstruction loss of each node in the batch, for the memory's sampler.
    pub node_losses: Vec<(NodeId, f32)>,
}

/// One named f32 tensor held on the host: a learner's weights as it exports them.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// An online traversability model (paper Sec. III-D; WVN's MLP).
///
/// ## Design
/// The learner owns its optimiser; one `train_step` is one optimiser update on a batch
/// of nodes drawn by the memory. Prediction and reconstruction error work on a whole
/// feature map so backends can batch every pixel at once.
///
/// ## Example
/// ```
/// use imost_core::{FeatureMap, ImageNode, Learner, Result, ScoreMap, TrainReport};
/// use rand::RngCore;
/// use std::path::Path;
///
/// /// Predicts the fraction of traversable pixels seen so far, everywhere.
/// #[derive(Default)]
/// struct Prior { positives: f64, total: f64 }
/// impl Learner for Prior {
///     fn train_step(&mut self, batch: &[&ImageNode], _: &mut dyn RngCore) -> Result<TrainReport> {
///         for node in batch {
///             self.positives += node.stats.pixel_count as f64;
///             self.total += node.samples.len() as f64;
///         }
///         Ok(TrainReport { loss: 0.0, terms: vec![], node_losses: vec![] })
///     }
///     fn predict(&self, f: &FeatureMap) -> Result<ScoreMap> {
///         let p = if self.total > 0.0 { (self.positives / self.total) as f32 } else { 0.5 };
///         ScoreMap::new(f.width(), f.height(), vec![p; f.pixel_count()])
///     }
///     fn reconstruction_error(&self, f: &FeatureMap) -> Result<ScoreMap> {
///         ScoreMap::new(f.width(), f.height(), vec![0.0; f.pixel_count()])
///     }
///     fn save(&self, _: &Path) -> Result<()> { Ok(()) }
///     fn load(&mut self, _: &Path) -> Result<()> { Ok(()) }
/// }
/// let prior = Prior::default();
/// assert_eq!(prior.predict(&FeatureMap::zeros(1, 2, 2)).unwrap().values(), &[0.5; 4]);
/// ```
pub trait Learner: Send {
    /// One optimiser update on `batch`; `rng` draws any pixel subsample.
    fn train_step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport>;

    /// Traversability in [0, 1] for every pixel.
    fn predict(&self, features: &FeatureMap) -> Result<ScoreMap>;

    /// Per-pixel reconstruction error (≥ 0): how unlike the learnt traversable
    /// features each pixel is.
    fn reconstruction_error(&self, features: &FeatureMap) -> Result<ScoreMap>;

    /// [`predict`](Learner::predict) and
    /// [`reconstruction_error`](Learner::reconstruction_error) of the same features, the
    /// same numbers; a learner whose two come from one forward pass overrides it to run
    /// that pass once (the confidence gate needs both for every image).
    fn predict_with_reconstruction(&self, features: &FeatureMap) -> Result<(ScoreMap, ScoreMap)> {
        Ok((self.predict(features)?, self.reconstruction_error(features)?))
    }

    /// Writes the learner's weights to `path`.
    fn save(&self, path: &Path) -> Result<()>;

    /// Restores weights written by [`save`](Learner::save); a file of another shape is refused.
    fn load(&mut self, path: &Path) -> Result<()>;

    /// Writes everything a resumed run needs to go on bit for bit: the weights, the
    /// optimiser's state and its step count. Learners that cannot say so refuse.
    fn save_checkpoint(&self, path: &Path) -> Result<()> {
        let _ = path;
        Err(crate::Error::InvalidInput("this learner backend cannot checkpoint its optimiser (use candle)".into()))
    }

    /// Restores what [`save_checkpoint`](Learner::save_checkpoint) wrote.
    fn load_checkpoint(&mut self, path: &Path) -> Result<()> {
        let _ = path;
        Err(crate::Error::InvalidInput("this learner backend cannot checkpoint its optimiser (use candle)".into()))
    }

    /// The weights, in memory, as [`save`](Learner::save) would write them: a copy built
    /// from the same config takes them with [`import_weights`](Learner::import_weights)
    /// and predicts with them while this one learns (the live session's). Learners that
    /// cannot say so refuse.
    fn export_weights(&self) -> Result<Vec<NamedTensor>> {
        Err(crate::Error::InvalidInput("this learner cannot export its weights in memory".into()))
    }

    /// Takes weights [`export_weights`](Learner::export_weights) gave; tensors of another
    /// name or shape are refused before anything changes.
    fn import_weights(&mut self, tensors: &[NamedTensor]) -> Result<()> {
        let _ = tensors;
        Err(crate::Error::InvalidInput("this learner cannot import weights in memory".into()))
    }
}
