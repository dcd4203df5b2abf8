//! The burn backend: the learners defined in `imost-learners` on burn's ndarray CPU
//! backend with autodiff and burn's own Adam, registered under `backend = "burn"`
//! (cargo feature `burn` of the `imost` crate).

pub mod imost_vae;
mod mlp;
pub mod wvn_mlp;

use burn::tensor::{Device, Tensor, TensorData};
use imost_learners::{ImostVaeConfig, WvnMlpConfig};

pub use imost_vae::ImostVae;
pub use wvn_mlp::WvnMlp;

/// The CPU device training runs on: ndarray under autodiff.
pub(crate) fn training_device() -> Device {
    #[allow(deprecated)] // burn 0.22 steers towards its `flex` backend; ndarray is the one asked for
    Device::ndarray().autodiff()
}

/// Rows × columns on `device` from row-major `values`.
pub(crate) fn matrix(values: Vec<f32>, rows: usize, columns: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, [rows, columns]), device)
}

/// A vector on `device`.
pub(crate) fn vector(values: Vec<f32>, device: &Device) -> Tensor<1> {
    let n = values.len();
    Tensor::from_data(TensorData::new(values, [n]), device)
}

/// A tensor's values on the host.
pub(crate) fn host<const D: usize>(tensor: Tensor<D>) -> imost_core::Result<Vec<f32>> {
    tensor
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| imost_core::Error::Backend { backend: "burn", message: format!("{e:?}") })
}

imost_learners::register_network!("wvn_mlp", "burn", WvnMlpConfig, |config, inputs, seed| {
    Ok(config.learner(WvnMlp::new(config.clone(), inputs, seed), "burn"))
});
imost_learners::register_network!("imost_vae", "burn", ImostVaeConfig, |config, inputs, seed| {
    Ok(config.learner(ImostVae::new(config.clone(), inputs, seed), "burn"))
});
