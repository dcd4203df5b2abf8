//! SLIC against its reference, scikit-image's `slic`, at the same settings on the same
//! images: boundary recall (2 px tolerance) and under-segmentation error against the
//! ground-truth segments (connected traversable / non-traversable regions) of the
//! five-scene walk's train frames, mean superpixel count, and median ms per frame.
//!
//! `cargo xtask slic-reference` (needs python3 with scikit-image; outside the test
//! suite). `IMOST_BENCH_WALK=<walk>` measures on another walk that has masks.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use imost::annotators::segmentation_metrics::{boundary_recall, undersegmentation_error};
use imost::annotators::slic::{Slic, SlicConfig, enforce_connectivity};
use imost::core::config::{AnnotatorConfig, BuildContext};
use imost::core::walk::Walk;
use imost::core::{Label, RgbImage};

const SETTINGS: (usize, f32, usize, f64) = (100, 10.0, 10, 0.25);

#[derive(Default)]
struct Scores {
    recall: Vec<f64>,
    error: Vec<f64>,
    count: Vec<f64>,
    ms: Vec<f64>,
}

impl Scores {
    fn push(&mut self, labels: &[u32], truth: &[u32], width: usize, ms: f64) {
        self.recall.extend(boundary_recall(labels, truth, width, 2));
        self.error.push(undersegmentation_error(labels, truth));
        let mut distinct = labels.to_vec();
        distinct.sort_unstable();
        distinct.dedup();
        self.count.push(distinct.len() as f64);
        self.ms.push(ms);
    }

    fn mean(values: &[f64]) -> f64 {
        values.iter().sum::<f64>() / values.len().max(1) as f64
    }

    fn median(values: &[f64]) -> f64 {
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        sorted.get(sorted.len() / 2).copied().unwrap_or(0.0)
    }
}

fn walk_dir() -> (PathBuf, Option<tempfile::TempDir>) {
    if let Some(path) = std::env::var_os("IMOST_BENCH_WALK") {
        return (PathBuf::from(path), None);
    }
    let dir = tempfile::tempdir().expect("a scratch folder");
    let plan = imost::sim::builtin_walk("five-scenes").expect("the built-in walk").scaled(320, 240, 0.1);
    plan.render(dir.path(), None).expect("the simulator renders");
    (dir.path().to_owned(), Some(dir))
}

/// Runs the reference on every PNG in `folder`: (scikit-image's version, median ms).
fn skimage_labels(folder: &Path) -> (String, f64) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("xtask/python/slic_reference.py");
    let (n, m, iterations, min_size) = SETTINGS;
    let output = Command::new("python3")
        .arg(&script)
        .arg(folder)
        .args([n.to_string(), m.to_string(), iterations.to_string(), min_size.to_string()])
        .output()
        .expect("python3 runs");
    assert!(
        output.status.success(),
        "the scikit-image reference failed (pip install scikit-image): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let printed = String::from_utf8_lossy(&output.stdout);
    let (version, ms) = printed.trim().split_once(' ').expect("the script prints its version and median ms");
    (version.to_owned(), ms.parse().expect("a median in ms"))
}

fn main() {
    let (path, _keep) = walk_dir();
    let walk = Walk::open(&path).expect("a readable walk");
    let scratch = tempfile::tempdir().expect("a scratch folder");
    let mut frames: Vec<(String, RgbImage, Vec<u32>)> = Vec::new();
    for frame in walk.train_frames() {
        let Some(mask) = walk.load_mask(frame).expect("a readable mask") else { continue };
        let image = walk.load_image(frame).expect("a readable image");
        let (w, h) = (image.width() as usize, image.height() as usize);
        // Ground-truth segments: connected regions of one label.
        let classes: Vec<u32> = mask.labels().iter().map(|l| u32::from(*l == Label::Traversable)).collect();
        let (truth, _) = enforce_connectivity(&classes, w, h, 0);
        let name = format!("{:05}", frames.len());
        image.save(scratch.path().join(format!("{name}.png"))).expect("writes a PNG");
        frames.push((name, image, truth));
    }
    assert!(!frames.is_empty(), "{} has no train frames with masks", path.display());
    let (version, reference_ms) = skimage_labels(scratch.path());
    let mut reference = Scores::default();
    for (name, image, truth) in &frames {
        let bytes = std::fs::read(scratch.path().join(format!("{name}.skimage.u32"))).expect("the reference labels");
        let labels: Vec<u32> = bytes.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        reference.push(&labels, truth, image.width() as usize, reference_ms);
    }
    let (n, m, iterations, min_size) = SETTINGS;
    let (w, h) = (frames[0].1.width(), frames[0].1.height());
    println!(
        "SLIC vs scikit-image {version} ({} frames of {w}×{h}; n = {n}, m = {m}, {iterations} iterations, min size {min_size}·N/n)",
        frames.len()
    );
    println!(
        "{:<26} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "implementation", "segments", "BR@2px", "BR ratio", "USE", "USE ratio", "ms"
    );
    let row = |label: &str, s: &Scores| {
        let (br, us) = (Scores::mean(&s.recall), Scores::mean(&s.error));
        println!(
            "{label:<26} {:>9.1} {br:>9.4} {:>9.3} {us:>9.4} {:>9.3} {:>9.2}",
            Scores::mean(&s.count),
            br / Scores::mean(&reference.recall),
            us / Scores::mean(&reference.error),
            Scores::median(&s.ms)
        );
    };
    row("scikit-image slic", &reference);
    for radius in [1.0, 2.0] {
        let config = SlicConfig {
            segments: n,
            compactness: m,
            iterations,
            min_size_factor: min_size,
            search_radius: radius,
            ..SlicConfig::default()
        };
        config.build(&BuildContext { seed: 0, feature_channels: 1 }).expect("valid settings");
        let slic = Slic::new(config);
        let mut ours = Scores::default();
        for (_, image, truth) in &frames {
            let start = Instant::now();
            let superpixels = slic.superpixels(image).expect("segments");
            let ms = start.elapsed().as_secs_f64() * 1e3;
            ours.push(&superpixels.labels, truth, image.width() as usize, ms);
        }
        row(&format!("imost slic (window ±{radius}S)"), &ours);
    }
}
