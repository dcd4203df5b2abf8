//! The candle backend: pure Rust, always built, the default. Holds learners whose
//! tensors live on candle's CPU device.

mod batch;
pub mod imost_vae;
pub mod mlp;
pub mod wvn_mlp;

pub use imost_vae::{ImostVae, ImostVaeConfig};
pub use wvn_mlp::{WvnMlp, WvnMlpConfig};

/// Errors of the candle backend.
#[derive(Debug, thiserror::Error)]
pub enum CandleError {
    #[error(transparent)]
    Core(#[from] imost_core::Error),
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

impl From<CandleError> for imost_core::Error {
    fn from(e: CandleError) -> Self {
        match e {
            CandleError::Core(core) => core,
            CandleError::Candle(c) => imost_core::Error::Backend { backend: "candle", message: c.to_string() },
        }
    }
}

/// `Result` of the candle backend.
pub type Result<T, E = CandleError> = std::result::Result<T, E>;

/// Backends a learner config may name, and whether this build has them.
pub(crate) fn check_backend(name: &str) -> std::result::Result<(), imost_core::ConfigError> {
    match name {
        "candle" => Ok(()),
        "burn" | "tch" => Err(imost_core::ConfigError::invalid(
            "backend",
            format!(
                "imost was built without the `{name}` backend; rebuild with `--features {name}` where it is offered, or use `candle`"
            ),
        )),
        other => Err(imost_core::ConfigError::invalid(
            "backend",
            format!("unknown backend `{other}`; known backends: candle, burn, tch"),
        )),
    }
}

#[cfg(test)]
pub(crate) mod testing {
    //! Toy data shared by the learners' tests.
    use imost_core::init::rng_for;
    use imost_core::node::{NodeStats, PixelSamples};
    use imost_core::{FeatureMap, ImageNode, Label, Pose};
    use rand::RngCore;

    /// Two channels; traversable pixels near (1, 0), others near (0, 1).
    pub fn toy_node(id: u64) -> ImageNode {
        let mut rng = rng_for(id, "toy");
        let mut features = Vec::new();
        let mut labels = Vec::new();
        for i in 0..200 {
            let jitter = (rng.next_u32() % 1000) as f32 / 10_000.0;
            if i % 2 == 0 {
                features.extend([1.0 - jitter, jitter]);
                labels.push(Label::Traversable);
            } else {
                features.extend([jitter, 1.0 - jitter]);
                labels.push(if i % 4 == 1 { Label::NotTraversable } else { Label::Unknown });
            }
        }
        ImageNode {
            id,
            scene: "toy".into(),
            world_from_base: Pose::identity(),
            travel_m: 0.0,
            stats: NodeStats { mean: vec![1.0, 0.0], std: vec![0.03, 0.03], pixel_count: 100 },
            samples: PixelSamples::new(2, features, labels).unwrap(),
        }
    }

    /// Pixel 0 looks traversable, pixel 1 does not.
    pub fn two_pixel_map() -> FeatureMap {
        FeatureMap::new(2, 1, 2, vec![1.0, 0.0, 0.0, 1.0]).expect("2×1×2")
    }
}
