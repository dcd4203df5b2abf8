//! Feature extractors, measured: milliseconds per frame at 224×224 and 640×480, and how
//! well each separates the simulator's materials, as the AUROC of a linear probe
//! (logistic regression on standardised features) trained on one half of each scene's
//! labelled train pixels and tested on the other half (alternate pixels of a seeded
//! shuffle), per scene and pooled over all scenes.
//!
//! `cargo xtask bench extractors`, or `cargo bench -p imost --bench extractors`.
//! `IMOST_BENCH_EXTRACTORS="label=<toml table>;;..."` replaces the list (with `\n` for
//! newlines), e.g. an `onnx` backbone with `--features ort`.

use std::time::Instant;

use imost::core::config::{BuildContext, ExtractorConfig};
use imost::core::metrics::MetricsAccumulator;
use imost::core::walk::Walk;
use imost::core::{FeatureExtractor, Label, RgbImage};
use rand::seq::SliceRandom;

const EXTRACTORS: [(&str, &str); 1] = [("lab_texture", "kind = \"lab_texture\"")];
/// Every n-th labelled pixel of a frame goes into the probe's pool.
const PIXEL_STRIDE: usize = 5;
/// At most this many pixels per scene (half train, half test), so wide maps stay cheap.
const MAX_SAMPLES: usize = 40_000;

fn render(width: u32, height: u32, frames_scale: f64) -> (tempfile::TempDir, Walk) {
    let dir = tempfile::tempdir().expect("a scratch folder");
    let plan = imost::sim::builtin_walk("five-scenes").expect("the built-in walk").scaled(width, height, frames_scale);
    plan.render(dir.path(), None).expect("the simulator renders");
    let walk = Walk::open(dir.path()).expect("the rendered walk");
    (dir, walk)
}

/// Logistic regression by full-batch Adam on standardised features; returns the scores
/// of `test`.
fn probe(train: &[(Vec<f32>, bool)], test: &[(Vec<f32>, bool)]) -> Vec<f32> {
    let d = train[0].0.len();
    let n = train.len() as f32;
    let mean: Vec<f32> = (0..d).map(|c| train.iter().map(|(x, _)| x[c]).sum::<f32>() / n).collect();
    let std: Vec<f32> = (0..d)
        .map(|c| (train.iter().map(|(x, _)| (x[c] - mean[c]).powi(2)).sum::<f32>() / n).sqrt().max(1e-6))
        .collect();
    let standard = |x: &[f32]| -> Vec<f32> { x.iter().enumerate().map(|(c, v)| (v - mean[c]) / std[c]).collect() };
    let train: Vec<(Vec<f32>, f32)> = train.iter().map(|(x, y)| (standard(x), f32::from(u8::from(*y)))).collect();
    let (mut w, mut m, mut v) = (vec![0.0f32; d + 1], vec![0.0f32; d + 1], vec![0.0f32; d + 1]);
    for step in 1..=300 {
        let mut grad = vec![0.0f32; d + 1];
        for (x, y) in &train {
            let z = w[d] + x.iter().zip(&w).map(|(a, b)| a * b).sum::<f32>();
            let error = 1.0 / (1.0 + (-z).exp()) - y;
            grad.iter_mut().zip(x).for_each(|(g, xi)| *g += error * xi);
            grad[d] += error;
        }
        for i in 0..=d {
            let g = grad[i] / n;
            m[i] = 0.9 * m[i] + 0.1 * g;
            v[i] = 0.999 * v[i] + 0.001 * g * g;
            let (mh, vh) = (m[i] / (1.0 - 0.9f32.powi(step)), v[i] / (1.0 - 0.999f32.powi(step)));
            w[i] -= 0.05 * mh / (vh.sqrt() + 1e-8);
        }
    }
    test.iter()
        .map(|(x, _)| {
            let x = standard(x);
            w[d] + x.iter().zip(&w).map(|(a, b)| a * b).sum::<f32>()
        })
        .collect()
}

fn auroc(scores: &[f32], samples: &[(Vec<f32>, bool)]) -> Option<f64> {
    let labels: Vec<Label> =
        samples.iter().map(|(_, y)| if *y { Label::Traversable } else { Label::NotTraversable }).collect();
    let mut metrics = MetricsAccumulator::new();
    metrics.push(scores, &labels).expect("one score per sample");
    metrics.finish().auroc
}

fn main() {
    let custom: Vec<(String, String)> = std::env::var("IMOST_BENCH_EXTRACTORS")
        .map(|v| {
            v.split(";;")
                .filter_map(|e| e.split_once('=').map(|(l, t)| (l.trim().to_owned(), t.replace("\\n", "\n"))))
                .collect()
        })
        .unwrap_or_default();
    let mut list: Vec<(String, String)> = if custom.is_empty() {
        EXTRACTORS.iter().map(|(l, t)| ((*l).to_owned(), (*t).to_owned())).collect()
    } else {
        custom
    };
    // HED joins the default list once `cargo xtask fetch-weights hed` has run.
    let hed = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/hed-bsds500.safetensors");
    if std::env::var_os("IMOST_BENCH_EXTRACTORS").is_none() && hed.is_file() {
        let weights = hed.display().to_string();
        list.push(("hed conv3+conv4".to_owned(), format!("kind = \"hed\"\nweights = {weights:?}")));
    }
    let extractors: Vec<(String, Box<dyn FeatureExtractor>)> = list
        .iter()
        .map(|(label, table)| {
            let config: Box<dyn ExtractorConfig> = toml::from_str(table).expect("a valid extractor table");
            (label.clone(), config.build(&BuildContext { seed: 0, feature_channels: 0 }).expect("builds"))
        })
        .collect();

    println!("extractors: median ms per frame (release, this machine, one run)");
    println!("{:<20} {:>9} {:>10} {:>12}", "extractor", "channels", "ms 224²", "ms 640×480");
    let sizes = [(224u32, 224u32), (640, 480)];
    let frames: Vec<Vec<RgbImage>> = sizes
        .iter()
        .map(|&(w, h)| {
            let (_dir, walk) = render(w, h, 0.02);
            walk.train_frames().map(|f| walk.load_image(f).expect("a readable image")).collect()
        })
        .collect();
    for (label, extractor) in &extractors {
        let ms: Vec<f64> = frames
            .iter()
            .map(|images| {
                let mut times: Vec<f64> = images
                    .iter()
                    .map(|image| {
                        let start = Instant::now();
                        extractor.extract(image).expect("extracts");
                        start.elapsed().as_secs_f64() * 1e3
                    })
                    .collect();
                times.sort_by(f64::total_cmp);
                times[times.len() / 2]
            })
            .collect();
        println!("{label:<20} {:>9} {:>10.2} {:>12.2}", extractor.channels(), ms[0], ms[1]);
    }

    println!();
    println!(
        "linear-probe AUROC, five-scene walk ×0.1 at 224×224 (train half / test half of each scene's labelled pixels)"
    );
    let (_dir, walk) = render(224, 224, 0.1);
    let scenes = walk.scenes();
    print!("{:<20}", "extractor");
    for scene in &scenes {
        print!(" {scene:>12}");
    }
    println!(" {:>12} {:>12}", "mean", "pooled");
    for (label, extractor) in &extractors {
        let mut rng = imost::core::init::rng_for(0, "bench.probe");
        let (mut pooled_train, mut pooled_test) = (Vec::new(), Vec::new());
        let mut per_scene = Vec::new();
        for scene in &scenes {
            let mut samples: Vec<(Vec<f32>, bool)> = Vec::new();
            for frame in walk.train_frames().filter(|f| &f.scene == scene) {
                let Some(mask) = walk.load_mask(frame).expect("a readable mask") else { continue };
                let map = extractor.extract(&walk.load_image(frame).expect("an image")).expect("features");
                let mut pixel = vec![0.0; map.channels()];
                for (i, label) in mask.labels().iter().enumerate().step_by(PIXEL_STRIDE) {
                    if *label != Label::Unknown {
                        map.pixel_into(i, &mut pixel);
                        samples.push((pixel.clone(), *label == Label::Traversable));
                    }
                }
            }
            samples.shuffle(&mut rng);
            samples.truncate(MAX_SAMPLES);
            let (train, test): (Vec<_>, Vec<_>) = samples.into_iter().enumerate().partition(|(i, _)| i % 2 == 0);
            let train: Vec<_> = train.into_iter().map(|(_, s)| s).collect();
            let test: Vec<_> = test.into_iter().map(|(_, s)| s).collect();
            per_scene.push(auroc(&probe(&train, &test), &test));
            pooled_train.extend(train);
            pooled_test.extend(test);
        }
        let pooled = auroc(&probe(&pooled_train, &pooled_test), &pooled_test);
        print!("{label:<20}");
        for value in &per_scene {
            print!(" {:>12}", value.map_or("–".to_owned(), |v| format!("{v:.4}")));
        }
        let known: Vec<f64> = per_scene.iter().flatten().copied().collect();
        let mean = known.iter().sum::<f64>() / known.len().max(1) as f64;
        println!(" {mean:>12.4} {:>12}", pooled.map_or("–".to_owned(), |v| format!("{v:.4}")));
    }
}
