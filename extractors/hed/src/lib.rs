//! `hed`: a real pretrained CNN as the feature extractor. VGG16's convolution blocks
//! with HED's BSDS500 weights (Xie & Tu 2015; REFERENCE.md); chosen stages (conv3 at ¼
//! and conv4 at ⅛ by default) upsampled bilinearly to the image and concatenated,
//! optionally with HED's fused edge probability as one more channel.
//!
//! Each 3×3 convolution is one matrix product per band of image rows: the weights as an
//! `[O, 9·C]` matrix times the band's im2col columns (`imost_kernels::gemm`:
//! matrixmultiply's AVX2/AVX-512 kernels, split over rayon's threads), with the bias
//! written first and the ReLU applied while the band is still in cache.
//!
//! `cargo xtask fetch-weights hed` writes the weights file. Input is BGR on a 0–255
//! scale minus HED's means; pooling is 2×2, stride 2, "same" (odd sizes round up), and
//! the side outputs are resized bilinearly (half-pixel centres), as the Keras model does.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::{ConfigError, Error, FeatureExtractor, FeatureMap, Result, RgbImage};
use imost_imaging::resize::resize_plane;
use imost_kernels::{bias_rows, gemm};
use ndarray::{Array2, ArrayView2, CowArray, s};
use rayon::prelude::*;
use safetensors::tensor::Dtype;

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

#[imost_core::plugin("hed", "VGG16 stages with HED's BSDS500 weights (cargo xtask fetch-weights hed)")]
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

/// Activations of one image: `channels` planes of `height × width`, channel-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Planes {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

impl Planes {
    fn pixels(&self) -> usize {
        self.height * self.width
    }

    /// Channels × pixels, in place.
    fn view(&self) -> ArrayView2<'_, f32> {
        ArrayView2::from_shape((self.channels, self.pixels()), &self.data).expect("planes hold channels × pixels")
    }

    fn plane(&self, c: usize) -> &[f32] {
        &self.data[c * self.pixels()..(c + 1) * self.pixels()]
    }
}

/// Floats of im2col columns per band of rows (4 MiB), so a band's columns are still
/// cached when its product reads them ...
const BAND_FLOATS: usize = 1 << 20;
/// ... but at least this many pixels a band, or the product's packing of the weights
/// (up to 512 × 4608 in conv4) is repeated for too little work.
const MIN_BAND_PIXELS: usize = 4096;

/// One k×k convolution (k = 3 or 1), its weight kept as the `[O, k·k·C]` matrix the
/// im2col product needs, columns ordered (dy, dx, c).
#[derive(Debug)]
struct Conv {
    matrix: Array2<f32>,
    bias: Vec<f32>,
    k: usize,
}

impl Conv {
    /// From PyTorch's `[O, C, k, k]` weight (values in that order) and `[O]` bias.
    fn new(weight: &[f32], [outputs, inputs, k, _]: [usize; 4], bias: Vec<f32>) -> Self {
        let matrix = Array2::from_shape_fn((outputs, k * k * inputs), |(o, column)| {
            let (tap, c) = (column / inputs, column % inputs);
            weight[((o * inputs + c) * k + tap / k) * k + tap % k]
        });
        Self { matrix, bias, k }
    }

    /// "Same" convolution of `x` plus the bias, through a ReLU when `relu`.
    fn forward(&self, x: &Planes, relu: bool) -> Planes {
        let (h, w) = (x.height, x.width);
        let mut out = bias_rows(&self.bias, h * w);
        // A 1×1 convolution's columns are the input itself, in one band.
        let rows_per_band = if self.k == 1 {
            h
        } else {
            (BAND_FLOATS / (self.matrix.ncols() * w).max(1)).max(MIN_BAND_PIXELS.div_ceil(w)).clamp(1, h)
        };
        for top in (0..h).step_by(rows_per_band) {
            let bottom = (top + rows_per_band).min(h);
            let columns =
                if self.k == 1 { CowArray::from(x.view()) } else { CowArray::from(im2col(x, self.k, top, bottom)) };
            let mut band = out.slice_mut(s![.., top * w..bottom * w]);
            gemm(1.0, self.matrix.view(), columns.view(), 1.0, band.view_mut());
            if relu {
                band.map_inplace(|v| *v = v.max(0.0));
            }
        }
        let (data, _) = out.into_raw_vec_and_offset();
        Planes { channels: self.bias.len(), height: h, width: w, data }
    }
}

/// The im2col columns of rows `top..bottom` of `x` for a k×k "same" convolution: row
/// (dy·k + dx)·C + c holds channel c shifted by (dy − k/2, dx − k/2), zero outside.
fn im2col(x: &Planes, k: usize, top: usize, bottom: usize) -> Array2<f32> {
    let (c, h, w) = (x.channels, x.height, x.width);
    let pad = (k / 2) as isize;
    let band = (bottom - top) * w;
    let mut columns = vec![0.0f32; k * k * c * band];
    columns.par_chunks_mut(band).enumerate().for_each(|(row, out)| {
        let (tap, channel) = (row / c, row % c);
        let (dy, dx) = ((tap / k) as isize - pad, (tap % k) as isize - pad);
        let plane = x.plane(channel);
        let shift = dx.unsigned_abs().min(w);
        for y in top..bottom {
            let source = y as isize + dy;
            if source < 0 || source >= h as isize {
                continue;
            }
            let from = &plane[source as usize * w..(source as usize + 1) * w];
            let to = &mut out[(y - top) * w..(y - top + 1) * w];
            if dx >= 0 {
                to[..w - shift].copy_from_slice(&from[shift..]);
            } else {
                to[shift..].copy_from_slice(&from[..w - shift]);
            }
        }
    });
    Array2::from_shape_vec((k * k * c, band), columns).expect("k·k·C rows of the band's pixels")
}

/// VGG16 + HED.
#[derive(Debug)]
pub struct Hed {
    config: HedConfig,
    blocks: Vec<Vec<Conv>>,
    /// Side outputs dsn1…dsn5 and the fusion layer, when `edges`.
    edge_head: Option<(Vec<Conv>, Conv)>,
}

/// The f32 tensors of a safetensors file, by name, with their shapes.
type Tensors = HashMap<String, (Vec<usize>, Vec<f32>)>;

fn read_tensors(path: &Path) -> Result<Tensors> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let file = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::parse(path, None, None, format!("not a safetensors file: {e}")))?;
    file.tensors()
        .into_iter()
        .map(|(name, view)| {
            if view.dtype() != Dtype::F32 {
                return Err(Error::parse(path, None, Some(&name), format!("is {:?}, expected F32", view.dtype())));
            }
            let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            Ok((name, (view.shape().to_vec(), values)))
        })
        .collect()
}

fn take(tensors: &mut Tensors, path: &Path, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
    let (found, values) = tensors.remove(name).ok_or_else(|| {
        Error::parse(path, None, Some(name), "missing (write the file with `cargo xtask fetch-weights hed`)")
    })?;
    if found != shape {
        return Err(Error::shape(format!("{}: `{name}`", path.display()), format!("{shape:?}"), format!("{found:?}")));
    }
    Ok(values)
}

/// The convolution `name` (`{name}.weight` `[O, C, k, k]`, `{name}.bias` `[O]`).
fn take_conv(tensors: &mut Tensors, path: &Path, name: &str, shape: [usize; 4]) -> Result<Conv> {
    let weight = take(tensors, path, &format!("{name}.weight"), &shape)?;
    let bias = take(tensors, path, &format!("{name}.bias"), &shape[..1])?;
    Ok(Conv::new(&weight, shape, bias))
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
        let mut tensors = read_tensors(&path)?;
        let deepest = if config.edges { 5 } else { config.stages.iter().map(|s| s.block()).max().unwrap_or(1) };
        let mut blocks = Vec::new();
        let mut inputs = 3;
        for (b, &(convs, channels)) in BLOCKS.iter().enumerate().take(deepest) {
            let mut block = Vec::new();
            for i in 1..=convs {
                let name = format!("block{}.conv{i}", b + 1);
                block.push(take_conv(&mut tensors, &path, &name, [channels, inputs, 3, 3])?);
                inputs = channels;
            }
            blocks.push(block);
        }
        let edge_head = if config.edges {
            let sides = BLOCKS
                .iter()
                .enumerate()
                .map(|(k, &(_, channels))| {
                    take_conv(&mut tensors, &path, &format!("dsn{}", k + 1), [1, channels, 1, 1])
                })
                .collect::<Result<Vec<_>>>()?;
            Some((sides, take_conv(&mut tensors, &path, "fuse", [1, 5, 1, 1])?))
        } else {
            None
        };
        Ok(Self { config, blocks, edge_head })
    }

    /// HED's input: BGR, 0–255, minus the means, `[3, H, W]`.
    fn input(image: &RgbImage) -> Planes {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let mut data = vec![0.0f32; 3 * w * h];
        for (i, pixel) in image.pixels().enumerate() {
            for (c, &channel) in [2usize, 1, 0].iter().enumerate() {
                data[c * w * h + i] = f32::from(pixel.0[channel]) - BGR_MEAN[c];
            }
        }
        Planes { channels: 3, height: h, width: w, data }
    }

    /// The output of every loaded block (after its last ReLU).
    pub fn blocks(&self, image: &RgbImage) -> Vec<Planes> {
        let mut x = Self::input(image);
        let mut outputs = Vec::new();
        for (b, block) in self.blocks.iter().enumerate() {
            if b > 0 {
                x = pool_same(&x);
            }
            for conv in block {
                x = conv.forward(&x, true);
            }
            outputs.push(x.clone());
        }
        outputs
    }

    /// HED's fused edge probability, one value per pixel; `None` without `edges`.
    pub fn edge_map(&self, blocks: &[Planes], width: usize, height: usize) -> Option<Vec<f32>> {
        let (sides, fuse) = self.edge_head.as_ref()?;
        let mut upsampled = Vec::with_capacity(5 * width * height);
        for (side, block) in sides.iter().zip(blocks) {
            let logits = side.forward(block, false);
            upsampled.extend(resize_plane(&logits.data, logits.width, logits.height, width, height));
        }
        let stacked = Planes { channels: 5, height, width, data: upsampled };
        let fused = fuse.forward(&stacked, false);
        Some(fused.data.into_iter().map(|v| 1.0 / (1.0 + (-v).exp())).collect())
    }
}

/// 2×2 max pooling, stride 2, "same" padding: an odd edge is repeated, so the extra
/// window covers the last row or column alone.
fn pool_same(x: &Planes) -> Planes {
    let (h, w) = (x.height, x.width);
    let (out_h, out_w) = (h.div_ceil(2), w.div_ceil(2));
    let mut data = vec![0.0f32; x.channels * out_h * out_w];
    data.par_chunks_mut(out_h * out_w).enumerate().for_each(|(c, out)| {
        let plane = x.plane(c);
        for y in 0..out_h {
            let rows = [2 * y, (2 * y + 1).min(h - 1)];
            for (xo, value) in out[y * out_w..(y + 1) * out_w].iter_mut().enumerate() {
                let columns = [2 * xo, (2 * xo + 1).min(w - 1)];
                *value = rows
                    .iter()
                    .flat_map(|&r| columns.iter().map(move |&col| plane[r * w + col]))
                    .fold(f32::NEG_INFINITY, f32::max);
            }
        }
    });
    Planes { channels: x.channels, height: out_h, width: out_w, data }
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
        let blocks = self.blocks(image);
        let mut data = Vec::with_capacity(self.channels() * width * height);
        for stage in &self.config.stages {
            let block = &blocks[stage.block() - 1];
            for c in 0..block.channels {
                let plane = resize_plane(block.plane(c), block.width, block.height, width, height);
                data.extend(plane.into_iter().map(|v| v * self.config.scale));
            }
        }
        if let Some(edges) = self.edge_map(&blocks, width, height) {
            data.extend(edges);
        }
        FeatureMap::new(self.channels(), height, width, data)
    }
}
