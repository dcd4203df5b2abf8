//! Annotation quality and speed, the paper's Table II on our walks: for each annotator,
//! the IoU of its traversable mask against ground truth over the train frames that have
//! it, and milliseconds per frame (the annotator alone, features excluded), at 224×224
//! and 640×480 renders of the five-scene walk, or on a given walk.
//!
//! `cargo xtask bench annotators [--walk <walk>]`, or
//! `IMOST_BENCH_WALK=<walk> cargo bench -p imost --bench annotators`.

use std::path::PathBuf;
use std::time::Instant;

use imost::core::config::{AnnotatorConfig, BuildContext, ExtractorConfig};
use imost::core::footprint::{FootprintParams, project_footprints};
use imost::core::metrics::MetricsAccumulator;
use imost::core::walk::Walk;
use imost::core::{Label, Pose};

/// The annotators compared, as their TOML tables.
const ANNOTATORS: [(&str, &str); 4] = [
    ("footprint", "kind = \"footprint\""),
    ("slic", "kind = \"slic\""),
    ("knn", "kind = \"knn\""),
    ("felzenszwalb_prompt", "kind = \"felzenszwalb_prompt\""),
];

fn walks() -> Vec<(String, PathBuf, Option<tempfile::TempDir>)> {
    if let Some(path) = std::env::var_os("IMOST_BENCH_WALK") {
        let path = PathBuf::from(path);
        return vec![(path.display().to_string(), path, None)];
    }
    // IMOST_BENCH_SIZES="224x224,640x480" (the default) picks the render sizes.
    let sizes = std::env::var("IMOST_BENCH_SIZES").unwrap_or_else(|_| "224x224,640x480".to_owned());
    // IMOST_BENCH_FRAMES_SCALE (default 0.1) thins the walk's frames.
    let frames_scale: f64 =
        std::env::var("IMOST_BENCH_FRAMES_SCALE").map_or(0.1, |v| v.parse().expect("a frames scale"));
    sizes
        .split(',')
        .map(|size| {
            let (w, h) = size.trim().split_once('x').expect("sizes look like 224x224");
            (w.parse::<u32>().expect("a width"), h.parse::<u32>().expect("a height"))
        })
        .map(|(w, h)| {
            let dir = tempfile::tempdir().expect("a scratch folder");
            let plan = imost::sim::builtin_walk("five-scenes").expect("the built-in walk").scaled(w, h, frames_scale);
            plan.render(dir.path(), None).expect("the simulator renders");
            (format!("five-scenes ×{frames_scale} at {w}×{h}"), dir.path().to_owned(), Some(dir))
        })
        .collect()
}

fn main() {
    println!("annotators: IoU of the traversable mask against ground truth on train frames; ms per frame (median)");
    println!("(prompted: frames with a positive footprint prompt; IoU@prompted: IoU over those frames only)");
    println!(
        "{:<34} {:<20} {:>7} {:>7} {:>7} {:>9} {:>11} {:>8}",
        "walk", "annotator", "IoU", "prec", "recall", "prompted", "IoU@prompted", "ms"
    );
    for (name, path, _keep) in walks() {
        let walk = Walk::open(&path).expect("a readable walk");
        let extractor: Box<dyn ExtractorConfig> =
            toml::from_str("kind = \"lab_texture\"").expect("the embedded extractor");
        let extractor = extractor.build(&BuildContext { seed: 0, feature_channels: 0 }).expect("builds");
        let train: Vec<_> = walk.train_frames().collect();
        let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
        let params = FootprintParams { d_max_m: 3.0, footprint_width_m: walk.meta.footprint_width_m };
        let inputs: Vec<_> = train
            .iter()
            .enumerate()
            .filter_map(|(i, frame)| {
                let truth = walk.load_mask(frame).expect("a readable mask")?;
                let image = walk.load_image(frame).expect("a readable image");
                let features = extractor.extract(&image).expect("features");
                let meta = &walk.meta;
                let prompts = project_footprints(
                    &meta.camera,
                    &meta.base_from_camera,
                    &meta.base_from_footprint,
                    &poses,
                    i,
                    &params,
                );
                Some((image, features, prompts, truth))
            })
            .collect();
        // IMOST_BENCH_ANNOTATORS="label=<toml table>;;label=<toml table>" replaces the list.
        let custom: Vec<(String, String)> = std::env::var("IMOST_BENCH_ANNOTATORS")
            .map(|v| {
                v.split(";;")
                    .filter_map(|entry| {
                        entry.split_once('=').map(|(l, t)| (l.trim().to_owned(), t.replace("\\n", "\n")))
                    })
                    .collect()
            })
            .unwrap_or_default();
        let mut list: Vec<(String, String)> = if custom.is_empty() {
            ANNOTATORS.iter().map(|(l, t)| ((*l).to_owned(), (*t).to_owned())).collect()
        } else {
            custom
        };
        // IMOST_BENCH_FASTSAM=<model.onnx> adds FastSAM (needs `--features ort`).
        if let Some(model) = std::env::var_os("IMOST_BENCH_FASTSAM") {
            let model = PathBuf::from(model).display().to_string().replace('\\', "\\\\");
            list.push(("fastsam".to_owned(), format!("kind = \"fastsam\"\nmodel = \"{model}\"")));
        }
        for (label, table) in &list {
            let config: Box<dyn AnnotatorConfig> = toml::from_str(table).expect("a valid annotator table");
            let label = label.as_str();
            let ctx = BuildContext { seed: 0, feature_channels: extractor.channels() };
            let annotator = config.build(&ctx).expect("builds");
            let mut metrics = MetricsAccumulator::new();
            let mut prompted_metrics = MetricsAccumulator::new();
            let mut prompted = 0usize;
            let mut times = Vec::new();
            // IMOST_BENCH_DUMP=<folder> writes image | truth | mask overlays of every frame.
            let dump = std::env::var_os("IMOST_BENCH_DUMP").map(PathBuf::from);
            for (index, (image, features, prompts, truth)) in inputs.iter().enumerate() {
                let start = Instant::now();
                let mask = annotator.annotate(image, features, prompts).expect("annotates");
                times.push(start.elapsed().as_secs_f64());
                if let Some(folder) = &dump {
                    std::fs::create_dir_all(folder).expect("the dump folder");
                    let (w, h) = (mask.width(), mask.height());
                    let scores = mask.labels().iter().map(|l| f32::from(u8::from(*l == Label::Traversable))).collect();
                    let scores = imost::core::ScoreMap::new(w, h, scores).expect("mask-sized scores");
                    let path = folder.join(format!("{label}-{w}x{h}-{index:03}.png"));
                    imost::overlay::write_overlay(&path, image, Some(truth), &scores, None)
                        .expect("writes the overlay");
                }
                let scores: Vec<f32> =
                    mask.labels().iter().map(|l| f32::from(u8::from(*l == Label::Traversable))).collect();
                metrics.push(&scores, truth.labels()).expect("same size");
                if prompts.points.iter().any(|p| p.positive) || prompts.swath.count(Label::Traversable) > 0 {
                    prompted += 1;
                    prompted_metrics.push(&scores, truth.labels()).expect("same size");
                }
            }
            times.sort_by(f64::total_cmp);
            let m = metrics.finish();
            let show = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.4}"));
            println!(
                "{name:<34} {label:<20} {:>7} {:>7} {:>7} {:>9} {:>11} {:>8.2}",
                show(m.iou),
                show(m.precision),
                show(m.recall),
                format!("{prompted}/{}", inputs.len()),
                show(prompted_metrics.finish().iou),
                times.get(times.len() / 2).copied().unwrap_or(0.0) * 1e3
            );
        }
    }
}
