//! Cost curves (issue 20, item 4): per-frame cost of each stage of the default variant at
//! 320×240, 640×480 and 1280×960, both at the input's size (the default) and at a
//! working width of 320; IDM's insert and sample against the number of clusters and of nodes; the
//! learner's step against the batch size. Each figure is a median over repeats, and each
//! curve is also given as a ratio to its first point, measured in the same run.
//!
//! `cargo xtask bench scaling` (or `cargo bench -p imost --bench scaling`) prints the
//! tables and writes them with a plot to `target/scaling/` (`scaling.md`, `scaling.png`;
//! `IMOST_BENCH_OUT` picks another folder). `IMOST_BENCH_FRAMES` (default 12) sets the
//! frames timed per size.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use imost::core::config::PipelineConfig;
use imost::core::footprint::{FootprintParams, project_footprints};
use imost::core::init::rng_for;
use imost::core::node::{NodeStats, PixelSamples};
use imost::core::resolution::{ResolutionConfig, WorkingWidth};
use imost::core::walk::Walk;
use imost::core::{ImageNode, Label, Memory, Pose};
use imost::imaging::resize::{area_image, resize_plane};
use imost::memories::conformance::synthetic_node;
use imost::memories::{Idm, IdmConfig};
use plotters::prelude::*;

const SIZES: [(u32, u32); 3] = [(320, 240), (640, 480), (1280, 960)];
const STAGES: [&str; 8] = ["decode", "downscale", "extract", "annotate", "node", "predict", "refine", "upsample"];

/// Median of `times`.
fn median(mut times: Vec<f64>) -> f64 {
    times.sort_by(f64::total_cmp);
    times.get(times.len() / 2).copied().unwrap_or(0.0)
}

/// Seconds `f` took.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let start = Instant::now();
    let value = f();
    (value, start.elapsed().as_secs_f64())
}

/// The default variant, its `[resolution]` replaced by `working_width` with the area
/// downscale the stages below apply themselves.
fn default_config(working_width: WorkingWidth) -> PipelineConfig {
    let mut config = PipelineConfig::from_toml(imost::DEFAULT_CONFIG, "embedded default").expect("the default parses");
    config.resolution = ResolutionConfig { working_width, ..ResolutionConfig::default() };
    config
}

/// Median milliseconds of each of [`STAGES`] per frame of `walk`, at `working_width`.
fn stage_costs(walk: &Walk, working_width: WorkingWidth, frames: usize) -> [f64; STAGES.len()] {
    let config = default_config(working_width);
    let mut components = config.build().expect("the default builds");
    let train: Vec<_> = walk.train_frames().collect();
    let poses: Vec<Pose> = train.iter().map(|f| f.world_from_base).collect();
    let params = FootprintParams { d_max_m: config.online.d_max_m, footprint_width_m: walk.meta.footprint_width_m };
    let step = (train.len() / frames.max(1)).max(1);
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); STAGES.len()];
    let mut rng = rng_for(0, "bench.scaling");
    // The first frame warms the components up (allocations, thread pools) and is not timed.
    for (k, (i, frame)) in train.iter().enumerate().step_by(step).take(frames + 1).enumerate() {
        let (image, decode) = timed(|| walk.load_image(frame).expect("a readable image"));
        let (width, height) = config.resolution.working_size(image.width(), image.height());
        let (working, downscale) = timed(|| (width != image.width()).then(|| area_image(&image, width, height)));
        let working = working.as_ref().unwrap_or(&image);
        let (features, extract) = timed(|| components.extractor.extract(working).expect("features"));
        let camera = walk.meta.camera.resized(width, height);
        let meta = &walk.meta;
        let prompts =
            project_footprints(&camera, &meta.base_from_camera, &meta.base_from_footprint, &poses, i, &params);
        let (mask, annotate) =
            timed(|| components.annotator.annotate(working, &features, &prompts).expect("annotates"));
        let (_, node) = timed(|| {
            if mask.count(Label::Traversable) == 0 {
                return;
            }
            let node = ImageNode {
                id: frame.index,
                scene: frame.scene.clone(),
                world_from_base: frame.world_from_base,
                travel_m: 0.0,
                stats: NodeStats::of_traversable(&features, &mask).expect("stats"),
                samples: PixelSamples::draw(&features, &mask, config.online.pixels_per_node, &mut rng)
                    .expect("samples"),
            };
            components.memory.insert(node);
        });
        let ((scores, _), predict) =
            timed(|| components.learner.predict_with_reconstruction(&features).expect("predicts"));
        let refiner = components.refiner.as_ref().expect("the default refines");
        let (refined, refine) = timed(|| {
            let guide = refiner.guide(working, &features).expect("a guide");
            refiner.refine(&guide, &scores).expect("refines")
        });
        let (_, upsample) = timed(|| {
            let (w, h) = (image.width() as usize, image.height() as usize);
            (refined.width() != w).then(|| resize_plane(refined.values(), refined.width(), refined.height(), w, h))
        });
        if k == 0 {
            continue;
        }
        for (list, seconds) in
            times.iter_mut().zip([decode, downscale, extract, annotate, node, predict, refine, upsample])
        {
            list.push(seconds * 1e3);
        }
    }
    let mut medians = [0.0; STAGES.len()];
    for (median_ms, list) in medians.iter_mut().zip(times) {
        *median_ms = median(list);
    }
    medians
}

/// Median microseconds of one insert into an IDM holding `clusters` clusters of `nodes`
/// nodes each, and of one sample of 8 nodes from it.
fn idm_costs(clusters: usize, nodes: usize) -> (f64, f64) {
    const D: usize = 32;
    // Groups far apart in every channel: one cluster per group at λ = 1.
    let node = |id: u64, group: usize| {
        let mean: Vec<f32> =
            (0..D).map(|c| 10.0 * group as f32 + ((id as usize * 7919 + c) % 11) as f32 / 110.0).collect();
        synthetic_node(id, &mean, 0.5, 64)
    };
    let mut idm = Idm::new(IdmConfig { capacity: nodes, ..Default::default() });
    let mut id = 0u64;
    for group in 0..clusters {
        for _ in 0..nodes {
            id += 1;
            idm.insert(node(id, group));
        }
    }
    let mut inserts = Vec::new();
    for k in 0..15 {
        id += 1;
        let fresh = node(id, k % clusters);
        inserts.push(timed(|| idm.insert(fresh)).1 * 1e6);
    }
    let mut rng = rng_for(0, "bench.idm");
    let samples = (0..31).map(|_| timed(|| idm.sample(8, &mut rng).len()).1 * 1e6).collect();
    (median(inserts), median(samples))
}

/// Median milliseconds of one step of the default learner on `nodes` nodes.
fn step_cost(nodes: usize) -> f64 {
    let config = default_config(WorkingWidth::Pixels(320));
    let context = imost::core::config::BuildContext { seed: 0, feature_channels: 32 };
    let mut learner = config.learner.build(&context).expect("the default learner builds");
    let batch_nodes: Vec<ImageNode> = (0..nodes as u64)
        .map(|id| {
            let mut node = synthetic_node(id, &[0.0; 32], 0.5, config.online.pixels_per_node);
            // Half of each node's pixels traversable, as the nodes' stratified draw keeps them.
            let labels = (0..config.online.pixels_per_node)
                .map(|i| if i % 2 == 0 { Label::Traversable } else { Label::NotTraversable })
                .collect();
            node.samples = PixelSamples::new(32, node.samples.features().to_vec(), labels).expect("rows × d");
            node
        })
        .collect();
    let batch: Vec<&ImageNode> = batch_nodes.iter().collect();
    let mut rng = rng_for(0, "bench.step");
    for _ in 0..3 {
        learner.train_step(&batch, &mut rng).expect("a step");
    }
    median((0..15).map(|_| timed(|| learner.train_step(&batch, &mut rng).expect("a step")).1 * 1e3).collect())
}

/// The binary's allocator and its setting, so that each stage costs here what it costs
/// in `imost run` and `imost predict`.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[allow(unsafe_code)]
fn main() {
    // SAFETY: first in `main`, before any other thread exists.
    unsafe { imost::keep_freed_memory() };
    imost::ablation::register_font();
    let frames: usize = std::env::var("IMOST_BENCH_FRAMES").map_or(12, |v| v.parse().expect("a frame count"));
    let out = std::env::var_os("IMOST_BENCH_OUT")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/scaling"), PathBuf::from);
    std::fs::create_dir_all(&out).expect("the output folder");
    let mut report = String::new();
    let mut emit = |line: String| {
        println!("{line}");
        writeln!(report, "{line}").expect("writing to a String");
    };
    emit(format!(
        "# Cost curves\n\nThe default variant on the five-scene walk, {frames} train frames per size, median ms per \
         frame; ×320 is the total's ratio to 320×240 in the same run. {} threads available.\n",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    ));
    const MODES: [(&str, WorkingWidth); 2] =
        [("at the input's size", WorkingWidth::Input), ("at working width 320", WorkingWidth::Pixels(320))];
    let mut stage_table = Vec::new();
    for &(w, h) in &SIZES {
        let dir = tempfile::tempdir().expect("a scratch folder");
        // Train frames as close as the walk's quarter has them, so that each timed frame
        // has the footprints of the poses after it.
        imost::sim::builtin_walk("five-scenes")
            .expect("the built-in walk")
            .scaled(w, h, 0.25)
            .render(dir.path(), None)
            .expect("the simulator renders");
        let walk = Walk::open(dir.path()).expect("a readable walk");
        for (mode, working_width) in MODES {
            let costs = stage_costs(&walk, working_width, frames);
            stage_table.push((mode, (w, h), costs, costs.iter().sum::<f64>()));
        }
    }
    for (mode, _) in MODES {
        emit(format!("## Stages, {mode}\n"));
        emit(format!("| input | {} | total | ×320 |", STAGES.join(" | ")));
        emit(format!("|---|{}---|---|", "---|".repeat(STAGES.len())));
        let rows: Vec<&StageRow> = stage_table.iter().filter(|r| r.0 == mode).collect();
        let reference = rows.first().map_or(1.0, |r| r.3);
        for (_, (w, h), costs, total) in rows {
            let cells: Vec<String> = costs.iter().map(|ms| format!("{ms:.1}")).collect();
            emit(format!("| {w}×{h} | {} | {total:.1} | {:.2} |", cells.join(" | "), total / reference));
        }
        emit(String::new());
    }

    emit("## IDM insert and sample (d = 32), median µs; ×1 is the ratio to one cluster\n".to_owned());
    emit("| clusters | nodes per cluster | insert µs | sample 8 µs | insert ×1 |".to_owned());
    emit("|---|---|---|---|---|".to_owned());
    let mut idm_curve = Vec::new();
    let mut reference = None;
    for clusters in [1usize, 2, 5, 10, 20, 50, 100] {
        let (insert, sample) = idm_costs(clusters, 20);
        let reference = *reference.get_or_insert(insert);
        emit(format!("| {clusters} | 20 | {insert:.1} | {sample:.1} | {:.2} |", insert / reference));
        idm_curve.push((clusters as f64, insert, sample));
    }
    for nodes in [5usize, 10, 40, 80] {
        let (insert, sample) = idm_costs(10, nodes);
        emit(format!("| 10 | {nodes} | {insert:.1} | {sample:.1} | – |"));
    }
    emit(String::new());

    emit(
        "## Learner step (the default VAE, d = 32, 1024 pixels per node), median ms; ×1 is the ratio to one node\n"
            .to_owned(),
    );
    emit("| nodes per batch | step ms | ×1 |".to_owned());
    emit("|---|---|---|".to_owned());
    let mut step_curve = Vec::new();
    let mut reference = None;
    for nodes in [1usize, 2, 4, 8, 16, 32] {
        let ms = step_cost(nodes);
        let reference = *reference.get_or_insert(ms);
        emit(format!("| {nodes} | {ms:.2} | {:.2} |", ms / reference));
        step_curve.push((nodes as f64, ms));
    }
    std::fs::write(out.join("scaling.md"), &report).expect("writes scaling.md");
    plot(&out.join("scaling.png"), &stage_table, &idm_curve, &step_curve).expect("draws scaling.png");
    println!("wrote {}", out.display());
}

type StageRow<'a> = (&'a str, (u32, u32), [f64; STAGES.len()], f64);

/// Three panels: per-frame ms against megapixels (each stage at the input's size, and
/// both totals), IDM insert and sample µs against clusters, step ms against nodes.
fn plot(
    path: &std::path::Path,
    stages: &[StageRow],
    idm: &[(f64, f64, f64)],
    steps: &[(f64, f64)],
) -> Result<(), Box<dyn std::error::Error>> {
    let (width, height) = (1500u32, 480u32);
    let mut buffer = vec![255u8; width as usize * height as usize * 3];
    draw_panels(&mut buffer, (width, height), stages, idm, steps)?;
    let image = imost::core::image::RgbImage::from_raw(width, height, buffer).ok_or("a canvas-sized buffer")?;
    image.save(path)?;
    Ok(())
}

fn draw_panels(
    buffer: &mut [u8],
    size: (u32, u32),
    stages: &[StageRow],
    idm: &[(f64, f64, f64)],
    steps: &[(f64, f64)],
) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::with_buffer(buffer, size).into_drawing_area();
    let panels = root.split_evenly((1, 3));
    let megapixels = |(w, h): (u32, u32)| f64::from(w * h) / 1e6;
    let max_ms = stages.iter().map(|r| r.3).fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&panels[0])
        .caption("per-frame cost against input size", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d((0.05f64..1.5).log_scale(), (0.01f64..max_ms * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_labels(6)
        .x_label_formatter(&|v| format!("{v:.2}"))
        .y_label_formatter(&|v| format!("{v}"))
        .x_desc("megapixels")
        .y_desc("ms per frame")
        .draw()?;
    let at_input: Vec<&StageRow> = stages.iter().filter(|r| r.0.starts_with("at the input")).collect();
    let default: Vec<&StageRow> = stages.iter().filter(|r| !r.0.starts_with("at the input")).collect();
    for (s, stage) in STAGES.iter().enumerate() {
        let color = Palette99::pick(s).to_rgba();
        let points: Vec<(f64, f64)> = at_input.iter().map(|r| (megapixels(r.1), r.2[s].max(0.011))).collect();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))?
            .label(*stage)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], color));
    }
    for (rows, label, color) in [(&at_input, "total, input size", BLACK), (&default, "total, working 320", RED)] {
        let points: Vec<(f64, f64)> = rows.iter().map(|r| (megapixels(r.1), r.3)).collect();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(3)))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], color.stroke_width(3)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;

    let max_us = idm.iter().map(|p| p.1.max(p.2)).fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&panels[1])
        .caption("IDM against clusters (20 nodes each)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d((1f64..100.0).log_scale(), (0.1f64..max_us * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_labels(6)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .x_desc("clusters")
        .y_desc("µs")
        .draw()?;
    chart
        .draw_series(LineSeries::new(idm.iter().map(|p| (p.0, p.1)), BLUE.stroke_width(2)))?
        .label("insert")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE));
    chart
        .draw_series(LineSeries::new(idm.iter().map(|p| (p.0, p.2.max(0.11))), GREEN.stroke_width(2)))?
        .label("sample 8")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], GREEN));
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;

    let max_step = steps.iter().map(|p| p.1).fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&panels[2])
        .caption("learner step against batch", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d((1f64..32.0).log_scale(), (0.1f64..max_step * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_labels(6)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .x_desc("nodes per batch (1024 px each)")
        .y_desc("ms per step")
        .draw()?;
    chart.draw_series(LineSeries::new(steps.iter().copied(), MAGENTA.stroke_width(2)))?;
    root.present()?;
    Ok(())
}
