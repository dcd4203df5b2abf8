//! The `hed` extractor: VGG16 by im2col products checked against a direct convolution computed
//! here, independently, in f64. The first tests use small synthetic weights and always
//! run; the last uses HED's real weights on a real camera frame (the road bag's first
//! image) and needs `cargo xtask fetch-weights hed` and `cargo xtask fetch-samples`
//! (CI runs it with `--include-ignored`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use imost_core::RgbImage;
use imost_core::config::{BuildContext, ExtractorConfig};
use imost_core::image::Rgb;
use imost_extractor_hed::{Hed, HedConfig, Stage};
use safetensors::tensor::{Dtype, TensorView};

/// Tensors of a safetensors file, read with the `safetensors` crate (not candle).
fn read_weights(path: &Path) -> std::collections::HashMap<String, (Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    file.tensors()
        .into_iter()
        .map(|(name, view)| {
            let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            (name, (view.shape().to_vec(), values))
        })
        .collect()
}

/// A zero-padded 3×3 convolution + bias + ReLU over `[C, H, W]` planes, in f64.
fn conv_relu(input: &[f64], c_in: usize, h: usize, w: usize, weight: &[f32], bias: &[f32]) -> Vec<f64> {
    let c_out = bias.len();
    let mut out = vec![0.0; c_out * h * w];
    for o in 0..c_out {
        for y in 0..h {
            for x in 0..w {
                let mut acc = f64::from(bias[o]);
                for i in 0..c_in {
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let (sy, sx) = (y as isize + ky as isize - 1, x as isize + kx as isize - 1);
                            if sy >= 0 && sx >= 0 && (sy as usize) < h && (sx as usize) < w {
                                let k = f64::from(weight[((o * c_in + i) * 3 + ky) * 3 + kx]);
                                acc += k * input[(i * h + sy as usize) * w + sx as usize];
                            }
                        }
                    }
                }
                out[(o * h + y) * w + x] = acc.max(0.0);
            }
        }
    }
    out
}

/// HED's input for `image`, BGR minus the means, `[3, H, W]`.
fn bgr_input(image: &RgbImage) -> Vec<f64> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut input = vec![0.0; 3 * w * h];
    for (i, p) in image.pixels().enumerate() {
        for (c, channel) in [2, 1, 0].into_iter().enumerate() {
            input[c * w * h + i] = f64::from(p.0[channel]) - f64::from(imost_extractor_hed::BGR_MEAN[c]);
        }
    }
    input
}

/// Block 1 (two convolutions) of `weights` on `image`, by the direct convolution.
fn direct_block1(weights: &Path, image: &RgbImage) -> Vec<f64> {
    let tensors = read_weights(weights);
    let (w, h) = (image.width() as usize, image.height() as usize);
    let (_, w1) = &tensors["block1.conv1.weight"];
    let (_, b1) = &tensors["block1.conv1.bias"];
    let (_, w2) = &tensors["block1.conv2.weight"];
    let (_, b2) = &tensors["block1.conv2.bias"];
    let first = conv_relu(&bgr_input(image), 3, h, w, w1, b1);
    conv_relu(&first, 64, h, w, w2, b2)
}

fn compare_block1(weights: &Path, image: &RgbImage) {
    let hed =
        Hed::load(HedConfig { weights: weights.to_owned(), stages: vec![Stage::Conv1], ..Default::default() }).unwrap();
    let ours = hed.blocks(image)[0].data.clone();
    let reference = direct_block1(weights, image);
    assert_eq!(ours.len(), reference.len());
    let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-9);
    let worst = ours.iter().zip(&reference).map(|(a, b)| (f64::from(*a) - b).abs()).fold(0.0, f64::max);
    assert!(worst / scale < 1e-4, "block 1 differs from the direct convolution by {worst} (max activation {scale})");
    assert!(reference.iter().filter(|v| **v > 0.0).count() > reference.len() / 10, "a degenerate comparison");
}

/// Synthetic block-1 weights (seeded pseudo-random values) in `dir`.
fn synthetic_weights(dir: &Path, conv2_shape: [usize; 4]) -> PathBuf {
    let shapes = [
        ("block1.conv1.weight", vec![64, 3, 3, 3]),
        ("block1.conv1.bias", vec![64]),
        ("block1.conv2.weight", conv2_shape.to_vec()),
        ("block1.conv2.bias", vec![64]),
    ];
    write_synthetic(dir, &shapes)
}

/// Seeded pseudo-random tensors of `shapes` in `dir`.
fn write_synthetic(dir: &Path, shapes: &[(&str, Vec<usize>)]) -> PathBuf {
    let values = |n: usize, seed: u32| -> Vec<u8> {
        (0..n as u32)
            .flat_map(|i| {
                let v = ((i.wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) % 1000) as f32 / 1000.0 - 0.5;
                (v * 0.2).to_le_bytes()
            })
            .collect()
    };
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = shapes
        .iter()
        .enumerate()
        .map(|(k, (name, shape))| ((*name).to_owned(), shape.clone(), values(shape.iter().product(), k as u32 * 7919)))
        .collect();
    let views: Vec<(String, TensorView<'_>)> =
        data.iter().map(|(n, s, b)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).unwrap())).collect();
    let path = dir.join("weights.safetensors");
    safetensors::serialize_to_file(views, None, &path).unwrap();
    path
}

#[test]
fn block1_matches_a_direct_convolution_on_synthetic_weights() {
    let dir = tempfile::tempdir().unwrap();
    let weights = synthetic_weights(dir.path(), [64, 64, 3, 3]);
    let image = RgbImage::from_fn(13, 9, |x, y| Rgb([(x * 19) as u8, (y * 27) as u8, ((x + y) * 11) as u8]));
    compare_block1(&weights, &image);
    let config = HedConfig { weights, stages: vec![Stage::Conv1], ..Default::default() };
    let map = config.build(&BuildContext { seed: 0, feature_channels: 0 }).unwrap().extract(&image).unwrap();
    assert_eq!((map.channels(), map.height(), map.width()), (64, 9, 13));
}

/// 2×2 "same" max pooling of `[C, H, W]` planes (an odd edge repeated), in f64.
fn pool(input: &[f64], c: usize, h: usize, w: usize) -> Vec<f64> {
    let (oh, ow) = (h.div_ceil(2), w.div_ceil(2));
    let mut out = vec![f64::NEG_INFINITY; c * oh * ow];
    for ch in 0..c {
        for y in 0..h {
            for x in 0..w {
                let slot = &mut out[(ch * oh + y / 2) * ow + x / 2];
                *slot = slot.max(input[(ch * h + y) * w + x]);
            }
        }
    }
    out
}

/// Block 2 (after the pooling) on odd sizes, where "same" pooling repeats an edge and
/// the products run in more than one band of rows, against the direct convolution.
#[test]
fn block2_matches_a_direct_convolution_and_pooling() {
    let dir = tempfile::tempdir().unwrap();
    let shapes = [
        ("block1.conv1.weight", vec![64, 3, 3, 3]),
        ("block1.conv1.bias", vec![64]),
        ("block1.conv2.weight", vec![64, 64, 3, 3]),
        ("block1.conv2.bias", vec![64]),
        ("block2.conv1.weight", vec![128, 64, 3, 3]),
        ("block2.conv1.bias", vec![128]),
        ("block2.conv2.weight", vec![128, 128, 3, 3]),
        ("block2.conv2.bias", vec![128]),
    ];
    let weights = write_synthetic(dir.path(), &shapes);
    let image = RgbImage::from_fn(67, 45, |x, y| Rgb([(x * 19) as u8, (y * 27) as u8, ((x * y) % 251) as u8]));
    let hed =
        Hed::load(HedConfig { weights: weights.clone(), stages: vec![Stage::Conv2], ..Default::default() }).unwrap();
    let ours = &hed.blocks(&image)[1];
    assert_eq!((ours.channels, ours.height, ours.width), (128, 23, 34));
    let tensors = read_weights(&weights);
    let block1 = direct_block1(&weights, &image);
    let pooled = pool(&block1, 64, 45, 67);
    let first = conv_relu(&pooled, 64, 23, 34, &tensors["block2.conv1.weight"].1, &tensors["block2.conv1.bias"].1);
    let reference = conv_relu(&first, 128, 23, 34, &tensors["block2.conv2.weight"].1, &tensors["block2.conv2.bias"].1);
    let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-9);
    let worst = ours.data.iter().zip(&reference).map(|(a, b)| (f64::from(*a) - b).abs()).fold(0.0, f64::max);
    assert!(worst / scale < 1e-4, "block 2 differs by {worst} (max activation {scale})");
    assert!(reference.iter().filter(|v| **v > 0.0).count() > reference.len() / 10, "a degenerate comparison");
}

#[test]
fn missing_or_misshapen_weights_are_errors_naming_the_file_and_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let weights = synthetic_weights(dir.path(), [64, 32, 3, 3]);
    let build =
        |config: HedConfig| config.build(&BuildContext { seed: 0, feature_channels: 0 }).err().map(|e| e.to_string());
    let message =
        build(HedConfig { weights: weights.clone(), stages: vec![Stage::Conv1], ..Default::default() }).unwrap();
    assert!(
        message.contains("block1.conv2.weight")
            && message.contains("[64, 64, 3, 3]")
            && message.contains("[64, 32, 3, 3]"),
        "{message}"
    );
    let message =
        build(HedConfig { weights: weights.clone(), stages: vec![Stage::Conv2], ..Default::default() }).unwrap();
    assert!(message.contains("weights.safetensors"), "{message}");
    let message = build(HedConfig { weights: dir.path().join("absent.safetensors"), ..Default::default() }).unwrap();
    assert!(message.contains("absent.safetensors") && message.contains("fetch-weights hed"), "{message}");
    assert!(build(HedConfig { stages: vec![], ..Default::default() }).unwrap().contains("stages"));
    // A tensor of another type than f32 is named with its type.
    let bytes = vec![0u8; 8 * 64];
    let views = vec![("block1.conv1.bias".to_owned(), TensorView::new(Dtype::F64, vec![64], &bytes).unwrap())];
    let f64_weights = dir.path().join("f64.safetensors");
    safetensors::serialize_to_file(views, None, &f64_weights).unwrap();
    let message = build(HedConfig { weights: f64_weights, stages: vec![Stage::Conv1], ..Default::default() }).unwrap();
    assert!(message.contains("block1.conv1.bias") && message.contains("F64"), "{message}");
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The first left image of the road bag fetched by `cargo xtask fetch-samples` (bgr8,
/// 1024×768: a road with a grass verge), resized to 320×240.
fn road_frame() -> RgbImage {
    use imost_import::messages::RawImage;
    use imost_import::samples;
    let bag = samples::path(&samples::UTBM_BAG).unwrap_or_else(|e| panic!("{e}"));
    let mut first = None;
    imost_import::recording::for_each_message(&bag, |m| {
        if m.topic == "/BB2_9211442/left/image_raw" && first.is_none() {
            let mut reader = imost_import::wire::WireReader::new(m.encoding, m.data).unwrap();
            first = Some(imost_import::pixels::decode_raw(&RawImage::read(&mut reader).unwrap()).unwrap());
        }
        Ok(())
    })
    .unwrap();
    let image = first.expect("the road bag has a left image");
    assert_eq!(image.dimensions(), (1024, 768));
    imost_core::image::imageops::resize(&image, 320, 240, imost_core::image::imageops::FilterType::Triangle)
}

#[test]
#[ignore = "needs `cargo xtask fetch-weights hed` and `cargo xtask fetch-samples`"]
fn real_weights_on_a_real_frame_match_the_direct_convolution_and_find_edges() {
    let weights = repo().join("weights/hed-bsds500.safetensors");
    assert!(weights.is_file(), "{} is missing: run `cargo xtask fetch-weights hed`", weights.display());
    let image = road_frame();
    // A 40×32 crop (the road's edge against the verge) keeps the f64 reference fast.
    let crop = imost_core::image::imageops::crop_imm(&image, 140, 160, 40, 32).to_image();
    compare_block1(&weights, &crop);
    // The default stages at the image's own size, with the edge map.
    let config = HedConfig { weights, edges: true, ..Default::default() };
    let hed = config.build(&BuildContext { seed: 0, feature_channels: 0 }).unwrap();
    let map = hed.extract(&image).unwrap();
    assert_eq!((map.channels(), map.height(), map.width()), (256 + 512 + 1, 240, 320));
    map.check_finite().unwrap();
    // A dark square on grey: edge probability is high on its border, low inside and far away.
    let square = RgbImage::from_fn(64, 64, |x, y| {
        if (16..48).contains(&x) && (16..48).contains(&y) { Rgb([30; 3]) } else { Rgb([200; 3]) }
    });
    let edges = hed.extract(&square).unwrap();
    let edge = edges.channel(768);
    let (border, inside, far) = (edge[32 * 64 + 16], edge[32 * 64 + 32], edge[4 * 64 + 4]);
    assert!(border > 0.5 && inside < 0.2 && far < 0.2, "border {border}, inside {inside}, far {far}");
}
