//! `onnx`: a dense backbone you export yourself (STEGO, DINO, DINOv2, any network with a
//! `[1, C, H/stride, W/stride]` output), run on any linked [`Runtime`]. The image is
//! resized to the network input (bilinear), normalised per RGB channel, run, and the
//! chosen output is upsampled bilinearly back to the image, so the map is C×H×W at
//! image resolution like every extractor's. The paper's STEGO-on-DINO features come
//! this way (Sec. III-A); the README shows the export.

use std::path::PathBuf;

use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::model::{ModelRunner, Runtime, Tensor, describe, open_model_for_config};
use imost_core::{ConfigError, Error, FeatureExtractor, FeatureMap, Result, RgbImage};

use imost_imaging::resize::resize_plane;

/// `kind = "onnx"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnnxBackboneConfig {
    /// The exported model; relative to the working directory.
    pub model: PathBuf,
    /// Which runtime runs it. Default `ort`.
    #[serde(default = "default_runtime")]
    pub runtime: Runtime,
    /// The network input `[width, height]`, pixels. Default [224, 224].
    #[serde(default = "default_input_size")]
    pub input_size: [usize; 2],
    /// Per-channel mean subtracted from RGB in [0, 1]. Default ImageNet's.
    #[serde(default = "default_mean")]
    pub mean: [f32; 3],
    /// Per-channel standard deviation RGB is divided by. Default ImageNet's.
    #[serde(default = "default_std")]
    pub std: [f32; 3],
    /// The input to feed; default the model's only input.
    #[serde(default)]
    pub input: Option<String>,
    /// The dense output to read; default the model's only 4-D output.
    #[serde(default)]
    pub output: Option<String>,
    /// Input pixels per output cell (8 for ViT-S/8, 14 for DINOv2, 16 for ViT-B/16).
    pub stride: usize,
    /// Channels of the output (384 for ViT-S, 90 for STEGO's head, ...).
    pub channels: usize,
}

fn default_runtime() -> Runtime {
    Runtime::Ort
}
fn default_input_size() -> [usize; 2] {
    [224, 224]
}
fn default_mean() -> [f32; 3] {
    [0.485, 0.456, 0.406]
}
fn default_std() -> [f32; 3] {
    [0.229, 0.224, 0.225]
}

impl OnnxBackboneConfig {
    /// The defaults around a model of `channels` at `stride`.
    pub fn with_model(model: impl Into<PathBuf>, stride: usize, channels: usize) -> Self {
        Self {
            model: model.into(),
            runtime: default_runtime(),
            input_size: default_input_size(),
            mean: default_mean(),
            std: default_std(),
            input: None,
            output: None,
            stride,
            channels,
        }
    }

    fn validate(&self) -> std::result::Result<(), ConfigError> {
        imost_core::error::require_at_least("stride", self.stride, 1)?;
        imost_core::error::require_at_least("channels", self.channels, 1)?;
        let [w, h] = self.input_size;
        if w == 0 || h == 0 || !w.is_multiple_of(self.stride) || !h.is_multiple_of(self.stride) {
            return Err(ConfigError::invalid(
                "input_size",
                format!("must be positive multiples of stride {}, found [{w}, {h}]", self.stride),
            ));
        }
        if let Some(bad) = self.std.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(ConfigError::invalid("std", format!("must be positive, found {bad}")));
        }
        if let Some(bad) = self.mean.iter().find(|m| !m.is_finite()) {
            return Err(ConfigError::invalid("mean", format!("must be finite, found {bad}")));
        }
        Ok(())
    }
}

#[imost_core::plugin("onnx", "a dense backbone you export to ONNX (STEGO, DINO, DINOv2, ...), upsampled to the image")]
impl ExtractorConfig for OnnxBackboneConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn FeatureExtractor>, ConfigError> {
        self.validate()?;
        let runner = open_model_for_config(self.runtime, &self.model)?;
        let backbone =
            OnnxBackbone::new(self.clone(), runner).map_err(|e| ConfigError::invalid("model", e.to_string()))?;
        Ok(Box::new(backbone))
    }
}

/// A user-supplied dense backbone.
#[derive(Debug)]
pub struct OnnxBackbone {
    config: OnnxBackboneConfig,
    runner: Box<dyn ModelRunner>,
    input: String,
    output: usize,
}

impl OnnxBackbone {
    /// Wraps `runner`, checking that its input takes `[1, 3, H, W]` and the chosen
    /// output is `[1, channels, H/stride, W/stride]`.
    pub fn new(config: OnnxBackboneConfig, runner: Box<dyn ModelRunner>) -> Result<Self> {
        let model = config.model.display().to_string();
        let [w, h] = config.input_size;
        let input = match &config.input {
            Some(name) => runner.inputs().iter().find(|s| &s.name == name),
            None if runner.inputs().len() == 1 => runner.inputs().first(),
            None => None,
        };
        let Some(input) = input else {
            let wanted = config.input.as_deref().map_or("one input".to_owned(), |n| format!("an input `{n}`"));
            return Err(Error::shape(format!("{model} inputs"), wanted, describe(runner.inputs())));
        };
        if !input.accepts(&[1, 3, h, w]) {
            return Err(Error::shape(format!("{model} input"), format!("[1, 3, {h}, {w}]"), input));
        }
        let expected = [1, config.channels, h / config.stride, w / config.stride];
        let output = match &config.output {
            Some(name) => runner.outputs().iter().position(|s| &s.name == name),
            None => {
                let dense: Vec<usize> =
                    (0..runner.outputs().len()).filter(|&i| runner.outputs()[i].shape.len() == 4).collect();
                (dense.len() == 1).then(|| dense[0])
            }
        };
        let Some(output) = output.filter(|&i| runner.outputs()[i].accepts(&expected)) else {
            let name = config.output.as_deref().map_or(String::new(), |n| format!("`{n}` "));
            return Err(Error::shape(
                format!("{model} output"),
                format!("{name}{expected:?}"),
                describe(runner.outputs()),
            ));
        };
        let input = input.name.clone();
        Ok(Self { config, runner, input, output })
    }
}

impl FeatureExtractor for OnnxBackbone {
    fn channels(&self) -> usize {
        self.config.channels
    }

    fn extract(&self, image: &RgbImage) -> Result<FeatureMap> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let [w, h] = self.config.input_size;
        let mut data = Vec::with_capacity(3 * w * h);
        for c in 0..3 {
            let plane: Vec<f32> = image.pixels().map(|p| f32::from(p.0[c]) / 255.0).collect();
            let (mean, std) = (self.config.mean[c], self.config.std[c]);
            data.extend(resize_plane(&plane, width, height, w, h).into_iter().map(|v| (v - mean) / std));
        }
        let outputs = self.runner.run(&[(&self.input, &Tensor { shape: vec![1, 3, h, w], data })])?;
        let map = &outputs[self.output];
        let (c, oh, ow) = (self.config.channels, h / self.config.stride, w / self.config.stride);
        if map.shape != [1, c, oh, ow] {
            return Err(Error::shape(
                format!("{} output", self.config.model.display()),
                format!("[1, {c}, {oh}, {ow}]"),
                format!("{:?}", map.shape),
            ));
        }
        let mut features = Vec::with_capacity(c * width * height);
        for plane in map.data.chunks_exact(oh * ow) {
            features.extend(resize_plane(plane, ow, oh, width, height));
        }
        let features = FeatureMap::new(c, height, width, features)?;
        features.check_finite()?;
        Ok(features)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imost_core::model::TensorSpec;

    #[derive(Debug)]
    struct Declared {
        inputs: Vec<TensorSpec>,
        outputs: Vec<TensorSpec>,
    }

    impl ModelRunner for Declared {
        fn inputs(&self) -> &[TensorSpec] {
            &self.inputs
        }
        fn outputs(&self) -> &[TensorSpec] {
            &self.outputs
        }
        fn run(&self, _: &[(&str, &Tensor)]) -> Result<Vec<Tensor>> {
            // Every output cell holds its channel index.
            let data = (0..4).flat_map(|c| std::iter::repeat_n(c as f32, 16)).collect();
            Ok(vec![Tensor { shape: vec![1, 4, 4, 4], data }])
        }
    }

    fn spec(name: &str, shape: &[usize]) -> TensorSpec {
        TensorSpec { name: name.into(), shape: shape.iter().map(|&d| Some(d)).collect() }
    }

    fn backbone(config: OnnxBackboneConfig) -> Result<OnnxBackbone> {
        let runner =
            Declared { inputs: vec![spec("pixels", &[1, 3, 32, 32])], outputs: vec![spec("features", &[1, 4, 4, 4])] };
        OnnxBackbone::new(config, Box::new(runner))
    }

    fn config() -> OnnxBackboneConfig {
        OnnxBackboneConfig { input_size: [32, 32], ..OnnxBackboneConfig::with_model("b.onnx", 8, 4) }
    }

    #[test]
    fn outputs_come_back_at_image_resolution() {
        let map = backbone(config()).unwrap().extract(&RgbImage::new(20, 10)).unwrap();
        assert_eq!((map.channels(), map.height(), map.width()), (4, 10, 20));
        assert!(map.channel(3).iter().all(|v| *v == 3.0));
    }

    #[test]
    fn a_model_that_does_not_fit_is_refused_naming_both_shapes() {
        let message = backbone(OnnxBackboneConfig { channels: 8, ..config() }).unwrap_err().to_string();
        assert!(message.contains("[1, 8, 4, 4]") && message.contains("`features` [1, 4, 4, 4]"), "{message}");
        let message = backbone(OnnxBackboneConfig { input_size: [64, 64], ..config() }).unwrap_err().to_string();
        assert!(message.contains("[1, 3, 64, 64]") && message.contains("`pixels` [1, 3, 32, 32]"), "{message}");
        let named = OnnxBackboneConfig { output: Some("tokens".into()), ..config() };
        assert!(backbone(named).unwrap_err().to_string().contains("`tokens`"));
    }

    #[test]
    fn bad_settings_are_config_errors_at_their_key() {
        let ctx = BuildContext { seed: 0, feature_channels: 0 };
        let key = |c: OnnxBackboneConfig| c.build(&ctx).err().map(|e| e.key);
        assert_eq!(key(OnnxBackboneConfig { input_size: [30, 32], ..config() }), Some("input_size".into()));
        assert_eq!(key(OnnxBackboneConfig { std: [0.2, 0.0, 0.2], ..config() }), Some("std".into()));
        assert_eq!(key(OnnxBackboneConfig { channels: 0, ..config() }), Some("channels".into()));
        assert_eq!(key(config()), Some("runtime".into()), "no runtime is linked into this crate's tests");
    }
}
