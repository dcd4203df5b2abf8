//! The `imost` command line: run a variant on a walk, list the plugins, run the demo.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use imost::core::config::{Family, PipelineConfig, plugins};
use imost::core::walk::Walk;
use imost::pipeline::{RunOptions, run, write_config_copy};

#[derive(Parser)]
#[command(name = "imost", version, about = "Continual self-supervised traversability learning (IMOST)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Stream a walk's train frames through a variant, then evaluate on its test frames.
    Run {
        /// The variant's TOML file (see configs/).
        config: PathBuf,
        /// The walk folder (imost-walk/1).
        #[arg(long)]
        walk: PathBuf,
        /// Where metrics.json, events.jsonl, overlays/ and the weights go.
        #[arg(long)]
        out: PathBuf,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
        /// Save a checkpoint (learner, optimiser, memory, RNGs, position) into <out>/checkpoint
        /// after every N train frames, atomically.
        #[arg(long, value_name = "N")]
        checkpoint_every: Option<usize>,
        /// Go on from <out>/checkpoint: the final numbers are those of an uninterrupted run.
        #[arg(long)]
        resume: bool,
        /// Write every N-th train frame's annotation into <out>/annotations/: the image with
        /// its footprint prompts, the annotator's mask and the ground truth.
        #[arg(long, value_name = "N")]
        annotations_every: Option<usize>,
        /// Unlabelled pictures (PNG, JPEG) to predict after training, drawn into
        /// <out>/look-at/ with the traversability and the confidence.
        #[arg(long, value_name = "IMAGES", num_args = 1..)]
        look_at: Vec<PathBuf>,
        /// Write the visual log into this rerun recording (`rerun FILE.rrd` to watch): each
        /// train frame's image, prediction, annotation, footprints, memory cluster and
        /// losses, and the test frames' predictions after each stage. Needs imost built
        /// with the `rerun` feature.
        #[arg(long, value_name = "FILE.rrd")]
        rerun: Option<PathBuf>,
    },
    /// Predict images with a trained run's weights, learning nothing: per-pixel
    /// traversability at each image's resolution, drawn into --out, each stage timed.
    Predict {
        /// The variant's TOML file the weights were trained with.
        config: PathBuf,
        /// The run's learner.safetensors (its predictor.json must sit beside it).
        #[arg(long)]
        weights: PathBuf,
        /// The images (PNG, JPEG), any size.
        #[arg(required = true, num_args = 1..)]
        images: Vec<PathBuf>,
        /// Where each image's overlay (<stem>.png) and its traversability as a 16-bit grey PNG
        /// (<stem>-traversability.png, the score × 65535, decided at 0.5) go, and its confidence
        /// (<stem>-confidence.png) where the config gates.
        #[arg(long, default_value = "predictions")]
        out: PathBuf,
    },
    /// Run an ablation file (variants × sweeps × seeds on one walk) and write its report,
    /// CSV, JSON, plots and overlays. Finished runs in the results folder are reused.
    Ablate {
        /// The ablation's TOML file (see ablations/).
        ablation: PathBuf,
        /// The results folder. Default: results/<name> (results/<name>-full with --full).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs at once. Default: the number of cores. The numbers do not depend on it.
        #[arg(long)]
        jobs: Option<usize>,
        /// The whole walk instead of the demo size (`walk.full_frames_scale`).
        #[arg(long)]
        full: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Unlabelled pictures every run predicts and draws, beside the file's `look_at`.
        #[arg(long, value_name = "IMAGES", num_args = 1..)]
        look_at: Vec<PathBuf>,
        /// The fetched texture folder (`cargo xtask fetch-textures`): a family's walks are
        /// made of the fetched set. Give a results folder of its own (--out).
        #[arg(long)]
        textures: Option<PathBuf>,
        /// List every run (index, variant, sweep point, seed, walk, folder) and run none.
        #[arg(long, conflicts_with_all = ["task", "shard", "merge"])]
        plan: bool,
        /// Run only the run of this index in --plan (a job array's task); no report.
        #[arg(long, conflicts_with_all = ["shard", "merge"])]
        task: Option<usize>,
        /// Run only the runs whose index leaves I when divided by N (`I/N`); no report.
        #[arg(long, value_name = "I/N", value_parser = parse_shard, conflicts_with = "merge")]
        shard: Option<(usize, usize)>,
        /// Write the report from the runs finished in --out, naming the unfinished ones;
        /// run nothing.
        #[arg(long)]
        merge: bool,
        /// Write a Slurm job array (one task per run, `array.sbatch`) and its merge job
        /// (`merge.sbatch`) into this folder; run nothing here.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["plan", "task", "shard", "merge"])]
        slurm: Option<PathBuf>,
        /// With --slurm: submit both with sbatch and print their job ids.
        #[arg(long, requires = "slurm")]
        submit: bool,
        /// With --slurm: submit the array again with only the runs not finished in --out,
        /// and the merge after it.
        #[arg(long, requires = "slurm", conflicts_with = "submit")]
        resubmit: bool,
        /// The tasks' partition (overrides the file's `[slurm] partition`).
        #[arg(long, requires = "slurm")]
        partition: Option<String>,
        /// Each task's time limit, such as 01:00:00 (`[slurm] time`).
        #[arg(long, requires = "slurm")]
        time: Option<String>,
        /// CPUs per task (`[slurm] cpus`; default 1).
        #[arg(long, requires = "slurm")]
        cpus_per_task: Option<u32>,
        /// Memory per task, such as 4G (`[slurm] memory`).
        #[arg(long, requires = "slurm")]
        mem: Option<String>,
        /// Tasks running at once (`[slurm] max_running`).
        #[arg(long, requires = "slurm")]
        max_running: Option<usize>,
        /// An extra `#SBATCH` line, such as --sbatch=--account=lab (repeatable; `[slurm] extra`).
        #[arg(long, requires = "slurm", allow_hyphen_values = true)]
        sbatch: Vec<String>,
    },
    /// Import a ROS1 bag or a ROS2 MCAP file into a walk: images undistorted, poses
    /// interpolated at image stamps, every frame `train` (see configs/import/).
    Import {
        /// The recording (.bag or .mcap).
        recording: PathBuf,
        /// The walk folder to create.
        #[arg(long, required_unless_present = "list")]
        out: Option<PathBuf>,
        /// An import TOML (topics, calibration, poses, mounting); the flags below override it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// sensor_msgs/Image or CompressedImage topic.
        #[arg(long)]
        image_topic: Option<String>,
        /// nav_msgs/Odometry or geometry_msgs/PoseStamped topic.
        #[arg(long)]
        pose_topic: Option<String>,
        /// sensor_msgs/CameraInfo topic.
        #[arg(long)]
        camera_info_topic: Option<String>,
        /// A ROS camera-calibration YAML file.
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Output width and height (default the calibration's; one alone keeps the aspect).
        #[arg(long)]
        width: Option<u32>,
        #[arg(long)]
        height: Option<u32>,
        /// Keep a frame every this many metres travelled.
        #[arg(long)]
        every_m: Option<f64>,
        /// Keep at most this many frames per second.
        #[arg(long)]
        rate_hz: Option<f64>,
        /// Print the recording's topics, types and message counts, and import nothing.
        #[arg(long)]
        list: bool,
    },
    /// Print every registered plugin, per trait, sorted.
    List,
    /// Render a simulated walk (a walk file, or a built-in walk by name: five-scenes).
    Sim {
        /// The walk file (see sim/walks/), or a built-in walk: `five-scenes`, or a walk of
        /// a family, `validation-<seed>` or `test-<seed>` (generated from the seed).
        walk: String,
        /// The walk folder to write.
        #[arg(long)]
        out: PathBuf,
        /// Image width (the camera's intrinsics are scaled with it).
        #[arg(long)]
        width: Option<u32>,
        /// Image height.
        #[arg(long)]
        height: Option<u32>,
        /// Multiplies the number of frames per scene.
        #[arg(long, default_value_t = 1.0)]
        frames_scale: f64,
        /// A folder of extra textures and their materials.toml (`cargo xtask fetch-textures`);
        /// a family's walk (`test-0`) is then made of the fetched set.
        #[arg(long)]
        textures: Option<PathBuf>,
        /// Also write a contact sheet (frames and ground truth per scene) to this PNG.
        #[arg(long)]
        contact_sheet: Option<PathBuf>,
        /// Another realisation of the sensor noise: the same world, path and poses, each
        /// pixel's noise drawn anew (0, the default, is the walk's own). Renders of one
        /// walk under several seeds measure how much a figure owes to its pixels.
        #[arg(long, default_value_t = 0)]
        sensor_seed: u32,
    },
    /// Render the built-in five-scene walk (scaled down) and run the embedded default variant on it.
    Demo {
        /// Output folder: the walk goes to <out>/walk, the results to <out>/run.
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        /// A variant to run instead of the embedded default (configs/imost-embedded.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Multiplies the number of frames per scene of the five-scene walk.
        #[arg(long, default_value_t = 0.2)]
        frames_scale: f64,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
}

/// The online loop allocates and frees megabyte-sized activations every learner step;
/// glibc's allocator hands them back to the kernel each time (a quarter of the run in
/// page faults), mimalloc keeps them.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[allow(unsafe_code)]
fn main() -> ExitCode {
    // SAFETY: first in `main`, before any other thread exists.
    unsafe { imost::keep_freed_memory() };
    keep_candle_elementwise_ops_on_one_thread();
    match dispatch(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

/// candle's element-wise ops share a pool whose workers spin while they wait. Beside
/// the pipeline's preparing thread they take the core it needs, and the learner's
/// tensors are too small to gain from them: measured on 2 cores, the online loop runs at
/// 2.7 frames/s with the pool and 6–9 without. `CANDLE_NUM_THREADS`, when set, wins.
#[allow(unsafe_code)]
fn keep_candle_elementwise_ops_on_one_thread() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: called first in `main`, before any other thread exists, so nothing can
        // read the environment concurrently.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
}

/// The rerun recording `--rerun` writes into (created once the walk is known to run).
#[cfg(feature = "rerun")]
fn visual_log(path: &Path) -> anyhow::Result<imost::pipeline::SharedLog> {
    Ok(std::sync::Arc::new(std::sync::Mutex::new(imost::rerun::RerunLog::create(path)?)))
}

fn dispatch(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Run { config, walk, out, quiet, checkpoint_every, resume, annotations_every, look_at, rerun } => {
            let text = std::fs::read_to_string(&config).with_context(|| format!("cannot read {}", config.display()))?;
            let parsed = PipelineConfig::from_toml(&text, &config.display().to_string())?;
            if checkpoint_every == Some(0) {
                anyhow::bail!("--checkpoint-every must be at least 1");
            }
            if annotations_every == Some(0) {
                anyhow::bail!("--annotations-every must be at least 1");
            }
            #[cfg(not(feature = "rerun"))]
            if let Some(path) = &rerun {
                anyhow::bail!(
                    "--rerun {}: this imost was built without the visual log; build it with `--features rerun`",
                    path.display()
                );
            }
            let options =
                RunOptions { out: out.clone(), quiet, checkpoint_every, resume, annotations_every, look_at, log: None };
            run_and_print(&parsed, &text, &walk, &options, rerun.as_deref())
        }
        Command::Predict { config, weights, images, out } => predict_and_print(&config, &weights, &images, &out),
        Command::Ablate {
            ablation,
            out,
            jobs,
            full,
            quiet,
            look_at,
            textures,
            plan,
            task,
            shard,
            merge,
            slurm,
            submit,
            resubmit,
            partition,
            time,
            cpus_per_task,
            mem,
            max_running,
            sbatch,
        } => {
            let config = imost::ablation::AblationConfig::from_file(&ablation)?;
            let out = out.unwrap_or_else(|| {
                PathBuf::from("results").join(if full { format!("{}-full", config.name) } else { config.name.clone() })
            });
            let jobs = match jobs {
                Some(0) => anyhow::bail!("--jobs must be at least 1"),
                Some(jobs) => jobs,
                None => std::thread::available_parallelism().map_or(1, usize::from),
            };
            if let Some(dir) = slurm {
                let flags = imost::ablation::slurm::SlurmConfig {
                    partition,
                    time,
                    cpus: cpus_per_task,
                    memory: mem,
                    max_running,
                    extra: sbatch,
                };
                return to_slurm(&ablation, &dir, &out, full, &look_at, textures.as_deref(), &flags, submit, resubmit);
            }
            let options = imost::ablation::AblationOptions { out: out.clone(), jobs, full, quiet, look_at, textures };
            if plan {
                println!("index\tvariant\tpoint\tseed\twalk\tfolder");
                for (i, run) in imost::ablation::plan_of(&ablation, &options)?.iter().enumerate() {
                    println!(
                        "{i}\t{}\t{}\t{}\t{}\t{}",
                        run.variant,
                        run.point,
                        run.seed,
                        run.walk_name,
                        run.dir.display()
                    );
                }
                return Ok(());
            }
            let selection = match (task, shard) {
                (Some(task), _) => Some(imost::ablation::Selection::Task(task)),
                (None, Some((index, count))) => Some(imost::ablation::Selection::Shard { index, count }),
                (None, None) => None,
            };
            if let Some(selection) = selection {
                let runs = imost::ablation::ablate_part(&ablation, &options, selection)?;
                let ran = runs.iter().filter(|r| !r.reused).count();
                println!(
                    "{}: {} runs, {ran} of them run now, {} found finished",
                    out.display(),
                    runs.len(),
                    runs.len() - ran
                );
                return Ok(());
            }
            if merge {
                let merged = imost::ablation::merge(&ablation, &options)?;
                print!("{}", merged.outcome.summary.markdown());
                for (i, run, why) in &merged.unfinished {
                    eprintln!(
                        "not merged: run {i} ({} / {} / seed {} / {}): {why}",
                        run.variant, run.point, run.seed, run.walk_name
                    );
                }
                println!(
                    "results: {} ({} runs merged, {} not finished)",
                    out.display(),
                    merged.outcome.runs.len(),
                    merged.unfinished.len()
                );
                if !merged.unfinished.is_empty() {
                    anyhow::bail!("{} of the plan's runs are not finished (listed above)", merged.unfinished.len());
                }
                return Ok(());
            }
            let outcome = imost::ablation::ablate(&ablation, &options)?;
            print!("{}", outcome.summary.markdown());
            println!(
                "results: {} ({} runs, {} of them found finished)",
                out.display(),
                outcome.runs.len(),
                outcome.runs.len() - outcome.ran()
            );
            Ok(())
        }
        Command::Import {
            recording,
            out,
            config,
            image_topic,
            pose_topic,
            camera_info_topic,
            calibration,
            width,
            height,
            every_m,
            rate_hz,
            list,
        } => {
            if list {
                for (topic, datatype, count) in imost::import::recording::topics(&recording)? {
                    println!("{topic:<40} {datatype:<36} {count}");
                }
                return Ok(());
            }
            let mut spec = match &config {
                Some(path) => imost::import::ImportSpec::from_file(path)?,
                None => imost::import::ImportSpec::default(),
            };
            // Flags override the file; a flag given replaces the file's other sources.
            if let Some(topic) = image_topic {
                spec.image_topic = topic;
            }
            if let Some(topic) = pose_topic {
                spec.pose_topic = Some(topic);
                spec.poses_file = None;
            }
            if camera_info_topic.is_some() || calibration.is_some() {
                spec.intrinsics = None;
                spec.camera_info_topic = camera_info_topic;
                spec.calibration_file = calibration.map(|p| std::path::absolute(&p).unwrap_or(p));
            }
            spec.width = width.or(spec.width);
            spec.height = height.or(spec.height);
            spec.every_m = every_m.or(spec.every_m);
            spec.rate_hz = rate_hz.or(spec.rate_hz);
            let out = out.context("--out is required")?;
            let report = imost::import::import(&recording, &out, &spec)?;
            println!("{}: {report}", out.display());
            Ok(())
        }
        Command::List => {
            for family in Family::ALL {
                println!("{} ([{}] kind = ...):", family.trait_name(), family.table());
                for plugin in plugins().into_iter().filter(|p| p.family == family) {
                    println!("  {:<16} {}", plugin.kind, plugin.summary);
                }
            }
            let linked: Vec<String> = imost::learners::linked_backends().iter().map(ToString::to_string).collect();
            println!("Learner backends in this build (learner.backend = ...): {}", linked.join(", "));
            let runtimes: Vec<&str> = imost::core::model::linked_runtimes().into_iter().map(|r| r.as_str()).collect();
            let runtimes =
                if runtimes.is_empty() { "none (build with --features ort)".to_owned() } else { runtimes.join(", ") };
            println!("Model runtimes in this build (runtime = ...): {runtimes}");
            Ok(())
        }
        Command::Sim { walk, out, width, height, frames_scale, textures, contact_sheet, sensor_seed } => {
            check_scale(frames_scale)?;
            let path = Path::new(&walk);
            let plan = if path.is_file() {
                imost::sim::WalkPlan::read(path)?
            } else {
                imost::sim::builtin_walk_with(&walk, texture_set_for(&walk, textures.as_deref())?)?
            };
            let (w, h) = (width.unwrap_or(plan.camera.width), height.unwrap_or(plan.camera.height));
            let plan = plan.scaled(w, h, frames_scale).with_sensor_seed(sensor_seed);
            let started = std::time::Instant::now();
            let summary = plan.render(&out, textures.as_deref())?;
            let seconds = started.elapsed().as_secs_f64();
            let frames = summary.train_frames + summary.test_frames + summary.probe_frames;
            println!(
                "wrote {} ({} train + {} test + {} probe frames, {w}×{h}) in {seconds:.1} s: {:.1} frames/s",
                out.display(),
                summary.train_frames,
                summary.test_frames,
                summary.probe_frames,
                frames as f64 / seconds.max(1e-9)
            );
            if let Some(sheet) = contact_sheet {
                imost::overlay::write_contact_sheet(&sheet, &Walk::open(&out)?, 3)?;
                println!("contact sheet: {}", sheet.display());
            }
            Ok(())
        }
        Command::Demo { out, config, frames_scale, quiet } => {
            check_scale(frames_scale)?;
            let (text, origin) = match &config {
                Some(path) => (
                    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?,
                    path.display().to_string(),
                ),
                None => (imost::DEFAULT_CONFIG.to_owned(), "embedded default (configs/imost-embedded.toml)".to_owned()),
            };
            let parsed = PipelineConfig::from_toml(&text, &origin)?;
            let walk_dir = out.join("walk");
            if !quiet {
                eprintln!("rendering the demo walk to {}", walk_dir.display());
            }
            imost::sim::builtin_walk("five-scenes")?.scaled(320, 240, frames_scale).render(&walk_dir, None)?;
            let options = RunOptions { quiet, ..RunOptions::quiet(out.join("run")) };
            run_and_print(&parsed, &text, &walk_dir, &options, None)
        }
    }
}

/// The texture set a built-in walk is made of: the fetched one for a family's walk when
/// `textures` is given (checked to hold it).
fn texture_set_for(walk: &str, textures: Option<&Path>) -> anyhow::Result<imost::sim::TextureSet> {
    match textures {
        Some(dir) if imost::sim::family::family_walk_by_name(walk).is_some() => {
            imost::sim::family::check_fetched_textures(dir)?;
            Ok(imost::sim::TextureSet::Fetched)
        }
        _ => Ok(imost::sim::TextureSet::Builtin),
    }
}

/// `imost predict`: every image decoded first (a bad one costs no prediction), then
/// predicted, drawn and timed; the summary's medians leave out the first image, which
/// pays for the caches' warm-up.
fn predict_and_print(config: &Path, weights: &Path, images: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(config).with_context(|| format!("cannot read {}", config.display()))?;
    let parsed = PipelineConfig::from_toml(&text, &config.display().to_string())?;
    let decoded = images
        .iter()
        .map(|path| {
            imost::core::image::open(path)
                .map(|image| image.to_rgb8())
                .with_context(|| format!("cannot decode {} as an image", path.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let predictor = imost::pipeline::LivePredictor::load(&parsed, weights)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    // The refiner's segmentation runs beside the learner's pass: its column is within
    // predict's, and the total is extract + predict.
    println!("| image | size | traversable | extract ms | predict ms | of which beside it: segment ms | total ms |");
    println!("|---|---|---|---|---|---|---|");
    let mut totals = Vec::new();
    for (path, image) in images.iter().zip(&decoded) {
        let prediction = predictor.predict(image)?;
        let stem = path.file_stem().map_or_else(|| "image".into(), |s| s.to_string_lossy().into_owned());
        let drawn = out.join(format!("{stem}.png"));
        imost::overlay::write_overlay(&drawn, image, None, &prediction.traversability, prediction.confidence.as_ref())?;
        prediction.traversability.write_png16(&out.join(format!("{stem}-traversability.png")))?;
        if let Some(confidence) = &prediction.confidence {
            confidence.write_png16(&out.join(format!("{stem}-confidence.png")))?;
        }
        let values = prediction.traversability.values();
        let called = values.iter().filter(|v| **v >= 0.5).count() as f64 / values.len().max(1) as f64;
        let s = prediction.seconds;
        println!(
            "| {} | {}×{} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} |",
            path.display(),
            image.width(),
            image.height(),
            called,
            s.extract * 1e3,
            s.predict * 1e3,
            s.segment * 1e3,
            s.total() * 1e3
        );
        totals.push(s.total());
    }
    let mut warm: Vec<f64> = totals.iter().skip(usize::from(totals.len() > 1)).copied().collect();
    warm.sort_by(f64::total_cmp);
    println!(
        "median total {:.1} ms over {} warm image(s); overlays in {}",
        warm[warm.len() / 2] * 1e3,
        warm.len(),
        out.display()
    );
    Ok(())
}

fn check_scale(frames_scale: f64) -> anyhow::Result<()> {
    if !(frames_scale.is_finite() && frames_scale > 0.0) {
        anyhow::bail!("--frames-scale must be a positive number, found {frames_scale}");
    }
    Ok(())
}

/// Runs `config` on `walk` and prints the summary; with `rerun`, into that recording too.
fn run_and_print(
    config: &PipelineConfig,
    text: &str,
    walk: &Path,
    options: &RunOptions,
    rerun: Option<&Path>,
) -> anyhow::Result<()> {
    let walk = Walk::open(walk)?;
    // Before the config copy: a walk that cannot run leaves nothing behind.
    imost::pipeline::check_runnable(config, &walk)?;
    #[cfg(feature = "rerun")]
    let options = &RunOptions { log: rerun.map(visual_log).transpose()?, ..options.clone() };
    #[cfg(not(feature = "rerun"))]
    let _ = rerun;
    write_config_copy(&options.out, text)?;
    let report = run(config, &walk, options)?;
    print!("{}", report.summary());
    println!("results: {}", options.out.display());
    Ok(())
}

/// `--shard I/N`: two whole numbers, I below N.
fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let (index, count) = text.split_once('/').ok_or_else(|| format!("expected I/N (such as 0/4), found `{text}`"))?;
    let parse = |part: &str| part.trim().parse::<usize>().map_err(|e| format!("`{part}` in `{text}`: {e}"));
    let (index, count) = (parse(index)?, parse(count)?);
    if index >= count {
        return Err(format!("I must be below N (0/{count} … {}/{count}), found `{text}`", count.saturating_sub(1)));
    }
    Ok((index, count))
}

/// `imost ablate --slurm <dir>`: the job array and merge scripts, submitted with
/// `--submit` (every run) or `--resubmit` (the runs not finished in `out`).
#[allow(clippy::too_many_arguments)]
fn to_slurm(
    ablation: &Path,
    dir: &Path,
    out: &Path,
    full: bool,
    look_at: &[PathBuf],
    textures: Option<&Path>,
    flags: &imost::ablation::slurm::SlurmConfig,
    submit: bool,
    resubmit: bool,
) -> anyhow::Result<()> {
    use imost::ablation::slurm::{Invocation, submit as submit_scripts, write_scripts};
    let config = imost::ablation::AblationConfig::from_file(ablation)?;
    // Tasks start elsewhere: every path they are given is absolute.
    let absolute = |path: &Path| std::path::absolute(path).with_context(|| format!("{}", path.display()));
    let out = absolute(out)?;
    let mut arguments = vec!["--out".to_owned(), out.display().to_string()];
    if full {
        arguments.push("--full".to_owned());
    }
    if let Some(textures) = textures {
        arguments.extend(["--textures".to_owned(), absolute(textures)?.display().to_string()]);
    }
    if !look_at.is_empty() {
        arguments.push("--look-at".to_owned());
        for picture in look_at {
            arguments.push(absolute(picture)?.display().to_string());
        }
    }
    let options = imost::ablation::AblationOptions {
        out: out.clone(),
        jobs: 1,
        full,
        quiet: true,
        look_at: look_at.to_vec(),
        textures: textures.map(Path::to_path_buf),
    };
    let runs = imost::ablation::plan(&config, ablation.parent().unwrap_or_else(|| Path::new(".")), &out)?.len();
    let invocation = Invocation {
        binary: std::env::current_exe().context("the imost binary's own path")?,
        ablation: absolute(ablation)?,
        arguments,
    };
    let resources = config.slurm.overridden_by(flags);
    let scripts = write_scripts(dir, &config.name, runs, &invocation, &resources)?;
    println!("wrote {} ({runs} tasks) and {}", scripts.array.display(), scripts.merge.display());
    if !(submit || resubmit) {
        println!(
            "submit with: imost ablate {} --out {} --slurm {} --submit",
            ablation.display(),
            out.display(),
            dir.display()
        );
        return Ok(());
    }
    let indices: Option<Vec<usize>> = if resubmit {
        Some(imost::ablation::unfinished_runs(ablation, &options)?.into_iter().map(|(i, _, _)| i).collect())
    } else {
        None
    };
    let submitted = submit_scripts(&scripts, indices.as_deref(), resources.max_running)?;
    println!(
        "submitted array job {} ({} tasks) and merge job {} after it; watch with: squeue -j {},{}",
        submitted.array,
        submitted.indices.len(),
        submitted.merge,
        submitted.array,
        submitted.merge
    );
    Ok(())
}
