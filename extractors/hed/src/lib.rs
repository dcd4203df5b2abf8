//! `hed`: a real pretrained CNN as the feature extractor. VGG16's convolution blocks
//! with HED's BSDS500 weights (Xie & Tu 2015; REFERENCE.md), run on candle; chosen
//! stages (conv3 at ¼ and conv4 at ⅛ by default) upsampled bilinearly to the image and
//! concatenated, optionally with HED's fused edge probability as one more channel.
//!
//! `cargo xtask fetch-weights hed` writes the weights file. Input is BGR on a 0–255
//! scale minus HED's means; pooling is 2×2, stride 2, "same" (odd sizes round up), and
//! the side outputs are resized bilinearly (half-pixel centres), as the Keras model does.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::{ConfigError, Error, FeatureExtractor, FeatureMap, Result, RgbImage};
use imost_imaging::resize::resize_plane;

/// A candle failure as the pipeline's error.
fn candle_error(e: candle_core::Error) -> Error {
    Error::Backend { backend: "candle", message: e.to_string() }
}

/// HED's BGR means (Caffe's).
pub const BGR_MEAN: [f32; 3] = [104.00699, 116.66877, 122.67892];
/// VGG16: convolutions per block and channels out of each block.
pub const BLOCKS: [(usize, usize); 5] = [(2, 64), (2, 128), (3, 256), (3, 512), (3, 512)];

/// A VGG16 stage: the output of convolution block 1…5 (1, ½, ¼, ⅛, 1/16 scale).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Conv1,
    Conv2,
    Conv3,
    Conv4,
    Conv5,
}

impl Stage {
    fn block(self) -> usize {
        self as usize + 1
    }
}

/// `kind = "hed"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HedConfig {
    /// The converted weights. Default `weights/hed-bsds500.safetensors`.
    pub weights: PathBuf,
    /// Stages to return, concatenated in this order. Default [conv3, conv4] (768 channels).
    pub stages: Vec<Stage>,
    /// Append HED's fused edge probability (needs all five blocks). Default false.
    pub edges: bool,
    /// Activations are multiplied by this so the learners see values near 1. Default 0.01.
    pub scale: f32,
}

impl Default for HedConfig {
    fn default() -> Self {
        Self {
            weights: PathBuf::from("weights/hed-bsds500.safetensors"),
            stages: vec![Stage::Conv3, Stage::Conv4],
            edges: false,
            scale: 0.01,
        }
    }
}

#[imost_core::plugin("hed", "VGG16 stages with HED's BSDS500 weights on candle (cargo xtask fetch-weights hed)")]
impl ExtractorConfig for HedConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn FeatureExtractor>, ConfigError> {
        if self.stages.is_empty() && !self.edges {
            return Err(ConfigError::invalid("stages", "give at least one stage, or set edges = true"));
        }
        imost_core::error::require_positive("scale", f64::from(self.scale))?;
        let hed = Hed::load(self.clone()).map_err(|e| ConfigError::invalid("weights", e.to_string()))?;
        Ok(Box::new(hed))
    }
}

/// One k×k convolution (k = 3 or 1), its weight kept as the `[O, k·k·C]` matrix the
/// im2col product needs.
#[derive(Debug)]
struct Conv {
    matrix: Tensor,
    bias: Tensor,
    k: usize,
}

impl Conv {
    /// "Same" convolution of `x` (`[1, C, H, W]`) as one matrix product: the k×k
    /// shifted copies of the zero-padded input stacked as rows (im2col), so the work
    /// goes to candle's GEMM (its direct CPU convolution is several times slower).
    fn new(weight: Tensor, bias: Tensor) -> Result<Self> {
        let matrix = || -> candle_core::Result<(Tensor, usize)> {
            let (out_channels, in_channels, k, _) = weight.dims4()?;
            // Rows of the im2col matrix run (dy, dx, c): permute [O, C, k, k] to match.
            let matrix = weight.permute((0, 2, 3, 1))?.contiguous()?.reshape((out_channels, k * k * in_channels))?;
            Ok((matrix, k))
        };
        let (matrix, k) = matrix().map_err(candle_error)?;
        Ok(Self { matrix, bias, k })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (out_channels, k) = (self.matrix.dim(0)?, self.k);
        let (_, in_channels, h, w) = x.dims4()?;
        let columns = if k == 1 {
            x.reshape((in_channels, h * w))?
        } else {
            let pad = k / 2;
            let padded = x.pad_with_zeros(2, pad, pad)?.pad_with_zeros(3, pad, pad)?;
            let mut shifted = Vec::with_capacity(k * k);
            for dy in 0..k {
                for dx in 0..k {
                    shifted.push(padded.narrow(2, dy, h)?.narrow(3, dx, w)?);
                }
            }
            Tensor::cat(&shifted, 1)?.reshape((k * k * in_channels, h * w))?
        };
        let out = self.matrix.matmul(&columns)?.broadcast_add(&self.bias.reshape((out_channels, 1))?)?;
        out.reshape((1, out_channels, h, w))
    }
}

/// VGG16 + HED on candle's CPU device.
#[derive(Debug)]
pub struct Hed {
    config: HedConfig,
    blocks: Vec<Vec<Conv>>,
    /// Side outputs dsn1…dsn5 and the fusion layer, when `edges`.
    edge_head: Option<(Vec<Conv>, Conv)>,
}

fn take(tensors: &mut HashMap<String, Tensor>, path: &Path, name: &str, shape: &[usize]) -> Result<Tensor> {
    let tensor = tensors.remove(name).ok_or_else(|| {
        Error::parse(path, None, Some(name), "missing (write the file with `cargo xtask fetch-weights hed`)")
    })?;
    if tensor.dims() != shape {
        return Err(Error::shape(
            format!("{}: `{name}`", path.display()),
            format!("{shape:?}"),
            format!("{:?}", tensor.dims()),
        ));
    }
    tensor.to_dtype(DType::F32).map_err(candle_error)
}

impl Hed {
    /// Loads the blocks `config` needs from its weights file, checking every shape.
    pub fn load(config: HedConfig) -> Result<Self> {
        let path = config.weights.clone();
        if !path.is_file() {
            return Err(Error::io(
                &path,
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no HED weights: run `cargo xtask fetch-weights hed`",
                ),
            ));
        }
        let mut tensors = candle_core::safetensors::load(&path, &Device::Cpu)
            .map_err(|e| Error::parse(&path, None, None, format!("not a safetensors file: {e}")))?;
        let deepest = if config.edges { 5 } else { config.stages.iter().map(|s| s.block()).max().unwrap_or(1) };
        let mut blocks = Vec::new();
        let mut inputs = 3;
        for (b, &(convs, channels)) in BLOCKS.iter().enumerate().take(deepest) {
            let mut block = Vec::new();
            for i in 1..=convs {
                let name = format!("block{}.conv{i}", b + 1);
                let weight = take(&mut tensors, &path, &format!("{name}.weight"), &[channels, inputs, 3, 3])?;
                let bias = take(&mut tensors, &path, &format!("{name}.bias"), &[channels])?;
                block.push(Conv::new(weight, bias)?);
                inputs = channels;
            }
            blocks.push(block);
        }
        let edge_head = if config.edges {
            let mut sides = Vec::new();
            for (k, &(_, channels)) in BLOCKS.iter().enumerate() {
                let name = format!("dsn{}", k + 1);
                let weight = take(&mut tensors, &path, &format!("{name}.weight"), &[1, channels, 1, 1])?;
                let bias = take(&mut tensors, &path, &format!("{name}.bias"), &[1])?;
                sides.push(Conv::new(weight, bias)?);
            }
            let fuse = Conv::new(
                take(&mut tensors, &path, "fuse.weight", &[1, 5, 1, 1])?,
                take(&mut tensors, &path, "fuse.bias", &[1])?,
            )?;
            Some((sides, fuse))
        } else {
            None
        };
        Ok(Self { config, blocks, edge_head })
    }

    /// HED's input: BGR, 0–255, minus the means, `[1, 3, H, W]`.
    fn input(image: &RgbImage) -> candle_core::Result<Tensor> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let mut data = vec![0.0f32; 3 * w * h];
        for (i, pixel) in image.pixels().enumerate() {
            for (c, &channel) in [2usize, 1, 0].iter().enumerate() {
                data[c * w * h + i] = f32::from(pixel.0[channel]) - BGR_MEAN[c];
            }
        }
        Tensor::from_vec(data, (1, 3, h, w), &Device::Cpu)
    }

    /// The output of every loaded block (after its last ReLU), `[1, C, h, w]` each.
    pub fn blocks(&self, image: &RgbImage) -> Result<Vec<Tensor>> {
        let run = || -> candle_core::Result<Vec<Tensor>> {
            let mut x = Self::input(image)?;
            let mut outputs = Vec::new();
            for (b, block) in self.blocks.iter().enumerate() {
                if b > 0 {
                    x = pool_same(&x)?;
                }
                for conv in block {
                    x = conv.forward(&x)?.relu()?;
                }
                outputs.push(x.clone());
            }
            Ok(outputs)
        };
        run().map_err(candle_error)
    }

    /// HED's fused edge probability, one value per pixel; `None` without `edges`.
    pub fn edge_map(&self, blocks: &[Tensor], width: usize, height: usize) -> Result<Option<Vec<f32>>> {
        let Some((sides, fuse)) = &self.edge_head else { return Ok(None) };
        let mut upsampled = Vec::with_capacity(5 * width * height);
        for (side, block) in sides.iter().zip(blocks) {
            let logits = side.forward(block).map_err(candle_error)?;
            let (_, _, h, w) = logits.dims4().map_err(candle_error)?;
            let plane: Vec<f32> = logits.flatten_all().and_then(|t| t.to_vec1()).map_err(candle_error)?;
            upsampled.extend(resize_plane(&plane, w, h, width, height));
        }
        let stacked = Tensor::from_vec(upsampled, (1, 5, height, width), &Device::Cpu).map_err(candle_error)?;
        let fused = fuse.forward(&stacked).and_then(|t| candle_nn::ops::sigmoid(&t)).map_err(candle_error)?;
        Ok(Some(fused.flatten_all().and_then(|t| t.to_vec1()).map_err(candle_error)?))
    }
}

/// 2×2 max pooling, stride 2, "same" padding: an odd edge is repeated, so the extra
/// window covers the last row or column alone.
fn pool_same(x: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let x = if h % 2 == 1 { x.pad_with_same(2, 0, 1)? } else { x.clone() };
    let x = if w % 2 == 1 { x.pad_with_same(3, 0, 1)? } else { x };
    x.max_pool2d(2)
}

impl FeatureExtractor for Hed {
    fn channels(&self) -> usize {
        self.config.stages.iter().map(|s| BLOCKS[s.block() - 1].1).sum::<usize>() + usize::from(self.config.edges)
    }

    fn extract(&self, image: &RgbImage) -> Result<FeatureMap> {
        let (width, height) = (image.width() as usize, image.height() as usize);
        if width == 0 || height == 0 {
            return Err(Error::InvalidInput("HED needs a non-empty image".into()));
        }
        let blocks = self.blocks(image)?;
        let mut data = Vec::with_capacity(self.channels() * width * height);
        for stage in &self.config.stages {
            let block = &blocks[stage.block() - 1];
            let (_, c, h, w) = block.dims4().map_err(candle_error)?;
            let values: Vec<f32> = block.flatten_all().and_then(|t| t.to_vec1()).map_err(candle_error)?;
            for plane in values.chunks_exact(h * w).take(c) {
                data.extend(resize_plane(plane, w, h, width, height).into_iter().map(|v| v * self.config.scale));
            }
        }
        if let Some(edges) = self.edge_map(&blocks, width, height)? {
            data.extend(edges);
        }
        FeatureMap::new(self.channels(), height, width, data)
    }
}
