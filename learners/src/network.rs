//! The one learner shell. A backend implements [`Network`] for each learner: its
//! maths (one optimisation step, one forward pass) and access to its weights and
//! optimiser state. [`NetworkLearner`] turns any network into a [`Learner`], so the
//! prediction with its anomaly gate, the reconstruction error, the weights file and the
//! checkpoint are written once for every backend.

use std::fmt;
use std::path::Path;

use imost_core::{Error, FeatureMap, ImageNode, Learner, Result, ScoreMap, TrainReport};
use rand::RngCore;

use crate::weights::{NamedTensor, WeightStack};

/// The optimiser's state as a checkpoint keeps it: Adam's moments (named by
/// [`crate::adam::moment_name`], variables in the order of the stacks' tensors) and the
/// number of steps taken.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimiserState {
    pub moments: Vec<NamedTensor>,
    pub steps: u64,
}

/// A learner's network on one backend.
pub trait Network: Send {
    /// One optimiser update on `batch`; `rng` draws the pixels and any noise.
    fn step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport>;

    /// Per pixel of `features` (row-major): the traversability in [0, 1] and the
    /// reconstruction error (≥ 0).
    fn infer(&self, features: &FeatureMap) -> Result<(Vec<f32>, Vec<f32>)>;

    /// The weight stacks, in the order the weights file holds them.
    fn stacks(&self) -> Vec<&dyn WeightStack>;

    /// The same stacks, to load into.
    fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack>;

    /// The optimiser's state, or `None` where this backend cannot export it (its
    /// learners then refuse to checkpoint, saying so).
    fn optimiser_state(&self) -> Result<Option<OptimiserState>> {
        Ok(None)
    }

    /// Restores a state of the shapes [`optimiser_state`](Self::optimiser_state) gives.
    fn restore_optimiser(&mut self, state: OptimiserState) -> Result<()> {
        let _ = state;
        Err(Error::InvalidInput("this network has no optimiser state to restore".into()))
    }
}

/// Scales each traversability p by exp(−r / scale), r the pixel's reconstruction error:
/// features unlike any traversable ground seen are not called traversable (the anomaly-
/// aware prediction of `imost_vae`'s `anomaly_scale`). A scale of 0 leaves p as it is.
pub fn gate_by_anomaly(scale: f32, traversability: &mut [f32], reconstruction: &[f32]) {
    if scale > 0.0 {
        for (p, r) in traversability.iter_mut().zip(reconstruction) {
            *p *= (-r / scale).exp();
        }
    }
}

/// Any [`Network`] as a [`Learner`].
pub struct NetworkLearner<N> {
    network: N,
    backend: &'static str,
    anomaly_scale: f32,
}

impl<N: Network> NetworkLearner<N> {
    /// `network` on `backend` (named in errors), its predictions gated by
    /// [`gate_by_anomaly`] with `anomaly_scale` (0: not gated).
    pub fn new(network: N, backend: &'static str, anomaly_scale: f32) -> Self {
        Self { network, backend, anomaly_scale }
    }

    fn optimiser(&self) -> Result<OptimiserState> {
        self.network.optimiser_state()?.ok_or_else(|| {
            Error::InvalidInput(format!(
                "the {} backend cannot checkpoint its optimiser: its network exports no optimiser state",
                self.backend
            ))
        })
    }
}

impl<N> fmt::Debug for NetworkLearner<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("NetworkLearner")
            .field("network", &std::any::type_name::<N>())
            .field("backend", &self.backend)
            .field("anomaly_scale", &self.anomaly_scale)
            .finish()
    }
}

impl<N: Network> Learner for NetworkLearner<N> {
    fn train_step(&mut self, batch: &[&ImageNode], rng: &mut dyn RngCore) -> Result<TrainReport> {
        self.network.step(batch, rng)
    }

    // The network gives both maps in one pass; each call takes the one it needs.
    fn predict(&self, features: &FeatureMap) -> Result<ScoreMap> {
        Ok(self.predict_with_reconstruction(features)?.0)
    }

    fn reconstruction_error(&self, features: &FeatureMap) -> Result<ScoreMap> {
        Ok(self.predict_with_reconstruction(features)?.1)
    }

    fn predict_with_reconstruction(&self, features: &FeatureMap) -> Result<(ScoreMap, ScoreMap)> {
        let (mut traversability, reconstruction) = self.network.infer(features)?;
        gate_by_anomaly(self.anomaly_scale, &mut traversability, &reconstruction);
        let (w, h) = (features.width(), features.height());
        Ok((ScoreMap::new(w, h, traversability)?, ScoreMap::new(w, h, reconstruction)?))
    }

    fn save(&self, path: &Path) -> Result<()> {
        crate::weights::save_stacks(&self.network.stacks(), path)
    }

    fn load(&mut self, path: &Path) -> Result<()> {
        crate::weights::load_stacks(&mut self.network.stacks_mut(), path)
    }

    fn save_checkpoint(&self, path: &Path) -> Result<()> {
        let OptimiserState { moments, steps } = self.optimiser()?;
        crate::adam::save_checkpoint(&self.network.stacks(), moments, steps, path)
    }

    fn load_checkpoint(&mut self, path: &Path) -> Result<()> {
        let expected = self.optimiser()?.moments;
        let (moments, steps) = crate::adam::load_checkpoint(&mut self.network.stacks_mut(), &expected, path)?;
        self.network.restore_optimiser(OptimiserState { moments, steps })
    }

    fn export_weights(&self) -> Result<Vec<NamedTensor>> {
        crate::weights::export_stacks(&self.network.stacks())
    }

    fn import_weights(&mut self, tensors: &[NamedTensor]) -> Result<()> {
        crate::weights::import_stacks(&mut self.network.stacks_mut(), tensors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A network of one constant score, with no optimiser state to export.
    struct Constant;

    impl Network for Constant {
        fn step(&mut self, _: &[&ImageNode], _: &mut dyn RngCore) -> Result<TrainReport> {
            Ok(TrainReport { loss: 0.0, terms: Vec::new(), node_losses: Vec::new() })
        }

        fn infer(&self, features: &FeatureMap) -> Result<(Vec<f32>, Vec<f32>)> {
            let n = features.width() * features.height();
            Ok((vec![0.8; n], vec![2.0; n]))
        }

        fn stacks(&self) -> Vec<&dyn WeightStack> {
            Vec::new()
        }

        fn stacks_mut(&mut self) -> Vec<&mut dyn WeightStack> {
            Vec::new()
        }
    }

    #[test]
    fn the_gate_scales_by_the_reconstruction_and_a_network_without_state_refuses_to_checkpoint() {
        let features = FeatureMap::zeros(1, 1, 2);
        let plain = NetworkLearner::new(Constant, "constant", 0.0);
        assert_eq!(plain.predict(&features).unwrap().values(), &[0.8, 0.8]);
        assert_eq!(plain.reconstruction_error(&features).unwrap().values(), &[2.0, 2.0]);
        let gated = NetworkLearner::new(Constant, "constant", 2.0);
        let expected = 0.8 * (-1.0f32).exp();
        assert!(gated.predict(&features).unwrap().values().iter().all(|p| (p - expected).abs() < 1e-6));
        let path = std::env::temp_dir().join(format!("imost-network-{}.safetensors", std::process::id()));
        let message = plain.save_checkpoint(&path).unwrap_err().to_string();
        assert!(message.contains("the constant backend cannot checkpoint"), "{message}");
        assert!(!path.exists(), "a refused checkpoint writes nothing");
        let mut learner = NetworkLearner::new(Constant, "constant", 0.0);
        assert!(learner.load_checkpoint(&path).unwrap_err().to_string().contains("cannot checkpoint"));
    }

    // A backend this crate knows nothing of, registered the way a backend crate does.
    crate::register_network!("wvn_mlp", "constant", crate::WvnMlpConfig, |config, _, _| {
        Ok(config.learner(Constant, "constant"))
    });

    #[test]
    fn a_registered_backend_is_found_by_name_and_a_kind_it_lacks_is_named() {
        use imost_core::config::{BuildContext, LearnerConfig};
        let context = BuildContext { seed: 0, feature_channels: 2 };
        let backend = crate::BackendName::new("constant");
        assert!(crate::linked_backends().contains(&backend));
        let wvn = crate::WvnMlpConfig { backend: backend.clone(), ..Default::default() };
        let learner = wvn.build(&context).unwrap();
        assert_eq!(learner.predict(&FeatureMap::zeros(1, 1, 2)).unwrap().values(), &[0.8, 0.8]);
        let vae = crate::ImostVaeConfig { backend, ..Default::default() };
        let message = vae.build(&context).err().expect("constant has no imost_vae").to_string();
        assert!(message.contains("the `constant` backend has no `imost_vae`"), "{message}");
    }
}
