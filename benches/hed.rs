//! HED's VGG16 at 224², measured: milliseconds per frame and per block, the convolutions'
//! rate (2·O·9C·H·W floating-point operations per layer over the measured time, which
//! also holds the im2col copies and the pooling), against the plain GEMM rate of the same
//! kernel (`imost_kernels::gemm`: matrixmultiply, one piece per core) at 1024² in the
//! same run as its ceiling; with `--features tch`, libtorch's VGG16 (tch's `conv2d` and ceil-mode
//! pooling) on the same weights and the same input in the same run, with the largest
//! difference between the two.
//!
//! `cargo xtask bench hed [--backends tch]` (after `cargo xtask fetch-weights hed`).

#[path = "common/timing.rs"]
mod timing;

use std::path::{Path, PathBuf};
use std::time::Instant;

use imost::core::RgbImage;
use imost::core::image::Rgb;
use imost_extractor_hed::{BLOCKS, Hed, HedConfig, Stage};
use ndarray::Array2;
use timing::median;

const SIDE: u32 = 224;
const GEMM_SIDE: usize = 1024;

/// Timed calls per figure.
const RUNS: usize = 9;

/// Floating-point operations of the convolutions of blocks 1…`blocks` at `side`².
fn conv_flops(blocks: usize, side: usize) -> f64 {
    let mut inputs = 3;
    let mut flops = 0.0;
    for (b, &(convs, channels)) in BLOCKS.iter().enumerate().take(blocks) {
        let pixels = (side.div_ceil(1 << b)).pow(2) as f64;
        for _ in 0..convs {
            flops += 2.0 * channels as f64 * 9.0 * inputs as f64 * pixels;
            inputs = channels;
        }
    }
    flops
}

fn image() -> RgbImage {
    RgbImage::from_fn(SIDE, SIDE, |x, y| Rgb([(x * 7 % 256) as u8, (y * 5 % 256) as u8, ((x ^ y) % 256) as u8]))
}

fn stage(block: usize) -> Stage {
    [Stage::Conv1, Stage::Conv2, Stage::Conv3, Stage::Conv4, Stage::Conv5][block - 1]
}

fn main() {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/hed-bsds500.safetensors");
    if !weights.is_file() {
        eprintln!("{} is missing: run `cargo xtask fetch-weights hed` first", weights.display());
        std::process::exit(2);
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("HED's VGG16 at {SIDE}², median of {RUNS} (release, {threads} threads)");

    let a = Array2::from_shape_fn((GEMM_SIDE, GEMM_SIDE), |(i, j)| ((i * 31 + j * 17) % 97) as f32 * 0.01);
    let b = Array2::from_shape_fn((GEMM_SIDE, GEMM_SIDE), |(i, j)| ((i * 13 + j * 29) % 89) as f32 * 0.01);
    let mut c = Array2::zeros((GEMM_SIDE, GEMM_SIDE));
    let gemm = median(2, RUNS, || imost_kernels::gemm(1.0, a.view(), b.view(), 0.0, c.view_mut()));
    let ceiling = 2.0 * (GEMM_SIDE as f64).powi(3) / gemm / 1e9;
    println!("GEMM {GEMM_SIDE}² (the same kernel, the ceiling): {:.1} ms, {ceiling:.1} GFLOP/s", gemm * 1e3);

    let image = image();
    println!("{:<10} {:>10} {:>12} {:>10} {:>12}", "through", "ms", "GFLOP/s", "of GEMM", "block ms");
    // Each depth once per round, round after round, so a slow spell of the machine falls
    // on every depth alike.
    let heds: Vec<Hed> = (1..=4)
        .map(|block| {
            let config = HedConfig { weights: weights.clone(), stages: vec![stage(block)], ..Default::default() };
            Hed::load(config).expect("the fetched weights load")
        })
        .collect();
    let mut times = vec![Vec::new(); heds.len()];
    for round in 0..RUNS + 2 {
        for (hed, times) in heds.iter().zip(&mut times) {
            let start = Instant::now();
            hed.blocks(&image);
            if round >= 2 {
                times.push(start.elapsed().as_secs_f64());
            }
        }
    }
    let mut previous = 0.0;
    let mut whole = (0.0, 0.0);
    for (block, mut times) in (1..=4).zip(times) {
        times.sort_by(f64::total_cmp);
        let seconds = times[times.len() / 2];
        let rate = conv_flops(block, SIDE as usize) / seconds / 1e9;
        println!(
            "{:<10} {:>10.1} {:>12.1} {:>10.2} {:>12.1}",
            format!("conv{block}"),
            seconds * 1e3,
            rate,
            rate / ceiling,
            (seconds - previous) * 1e3
        );
        previous = seconds;
        whole = (seconds, rate);
    }
    println!(
        "HED conv1–conv4 (the default stages' network): {:.1} ms, {:.1} GFLOP/s ({:.2} of the GEMM ceiling)",
        whole.0 * 1e3,
        whole.1,
        whole.1 / ceiling
    );
    libtorch(&weights, &image, whole.0);
}

#[cfg(feature = "tch")]
fn libtorch(weights: &PathBuf, image: &RgbImage, ours: f64) {
    use imost_tch::tch::{Device, Kind, Tensor};
    let tensors: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(weights).expect("the weights file").into_iter().collect();
    let (w, h) = (image.width() as usize, image.height() as usize);
    let mut data = vec![0.0f32; 3 * w * h];
    for (i, pixel) in image.pixels().enumerate() {
        for (c, &channel) in [2usize, 1, 0].iter().enumerate() {
            data[c * w * h + i] = f32::from(pixel.0[channel]) - imost_extractor_hed::BGR_MEAN[c];
        }
    }
    let input = Tensor::from_slice(&data).reshape([1, 3, h as i64, w as i64]).to_device(Device::Cpu);
    let forward = || {
        let _guard = imost_tch::tch::no_grad_guard();
        let mut x = input.shallow_clone();
        for (b, &(convs, _)) in BLOCKS.iter().enumerate().take(4) {
            if b > 0 {
                x = x.max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], true);
            }
            for i in 1..=convs {
                let name = format!("block{}.conv{i}", b + 1);
                let weight = &tensors[&format!("{name}.weight")];
                let bias = &tensors[&format!("{name}.bias")];
                x = x.conv2d(weight, Some(bias), [1, 1], [1, 1], [1, 1], 1).relu();
            }
        }
        x
    };
    let seconds = median(2, RUNS, || {
        drop(forward());
    });
    let theirs: Vec<f32> = Vec::try_from(forward().flatten(0, -1).to_kind(Kind::Float)).expect("f32 values");
    let hed = Hed::load(HedConfig { weights: weights.clone(), stages: vec![Stage::Conv4], ..Default::default() })
        .expect("the fetched weights load");
    let ours_values = &hed.blocks(image)[3];
    let scale = theirs.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-9);
    let worst = ours_values.data.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    println!(
        "tch VGG16 conv1–conv4 (libtorch {} threads): {:.1} ms, {:.1} GFLOP/s; ours / tch = {:.2}; largest difference {:.1e} of the largest activation",
        imost_tch::tch::get_num_threads(),
        seconds * 1e3,
        conv_flops(4, SIDE as usize) / seconds / 1e9,
        ours / seconds,
        worst / scale
    );
}

#[cfg(not(feature = "tch"))]
fn libtorch(_: &PathBuf, _: &RgbImage, _: f64) {
    println!("tch VGG16: not built (run `cargo xtask bench hed --backends tch` for libtorch's on the same weights)");
}
