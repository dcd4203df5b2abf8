//! The `imost` binary end to end: list, run, demo, and the errors users see.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Command, Output};

use imost::core::config::{Family, kinds};

use crate::common::{edit_line, fast_variant, repo_file, tiny_walk};

fn imost(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imost")).args(args).output().expect("the binary runs")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn assert_clean_failure(output: &Output) -> String {
    let message = stderr(output);
    assert_eq!(output.status.code(), Some(1), "expected a reported error, got {:?}: {message}", output.status);
    assert!(!message.contains("panicked"), "a panic instead of an error: {message}");
    message
}

#[test]
fn list_shows_every_plugin_sorted_per_trait() {
    let output = imost(&["list"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = String::from_utf8_lossy(&output.stdout);
    let (plugins, backends) = text.split_once("Learner backends in this build").expect("the backends line");
    // Candle first (the comparisons' reference), then the rest by name.
    let mut others = vec!["native"];
    others.extend(cfg!(feature = "burn").then_some("burn"));
    others.extend(cfg!(feature = "tch").then_some("tch"));
    others.sort_unstable();
    let expected: Vec<&str> = std::iter::once("candle").chain(others).collect();
    let value = |line: Option<&str>| line.and_then(|l| l.split_once("): ")).map(|(_, v)| v.trim().to_owned());
    let mut lines = backends.lines();
    assert_eq!(value(lines.next()), Some(expected.join(", ")), "{backends}");
    let runtimes = if cfg!(feature = "ort") { "ort" } else { "none (build with --features ort)" };
    assert_eq!(value(lines.next()).as_deref(), Some(runtimes), "{backends}");
    let listed: Vec<String> = plugins
        .lines()
        .map(|line| {
            if line.starts_with("  ") {
                format!("  {}", line.split_whitespace().next().unwrap_or(""))
            } else {
                line.split_whitespace().next().unwrap_or("").to_owned()
            }
        })
        .collect();
    // The binary lists what the library registers, family by family in pipeline order.
    let expected: Vec<String> = Family::ALL
        .iter()
        .flat_map(|&family| {
            std::iter::once(family.trait_name().to_owned()).chain(kinds(family).into_iter().map(|k| format!("  {k}")))
        })
        .collect();
    assert!(expected.len() > Family::ALL.len() + 10, "the registry is nearly empty: {expected:?}");
    assert_eq!(listed, expected);
}

#[test]
fn run_writes_metrics_events_weights_and_overlays() {
    let dir = tempfile::tempdir().unwrap();
    let walk = tiny_walk(dir.path());
    let out = dir.path().join("out");
    let output = imost(&[
        "run",
        repo_file("configs/wvn-fifo.toml").to_str().unwrap(),
        "--walk",
        walk.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--annotations-every",
        "3",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("AUROC") && stdout.contains("gravel_road"), "{stdout}");
    assert!(stdout.contains("confidence (k 2):") && stdout.contains("gated map IoU 0."), "{stdout}");

    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let auroc = metrics["overall"]["auroc"].as_f64().expect("an AUROC");
    assert!(auroc > 0.6, "the learner should rank path above surroundings on its own walk: AUROC {auroc}");
    assert_eq!(metrics["per_scene"].as_array().unwrap().len(), 5);
    assert!(metrics["memory"]["nodes"].as_u64().unwrap() > 0);
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(events.lines().count() >= metrics["memory"]["nodes"].as_u64().unwrap() as usize);
    assert!(out.join("learner.safetensors").is_file());
    assert!(out.join("config.toml").is_file());
    let overlays = std::fs::read_dir(out.join("overlays")).unwrap().count();
    assert_eq!(overlays, 5 * 2, "two overlays per scene");
    // Every third train frame's supervision: image, mask and ground truth side by side.
    let train = metrics["stream"]["train_frames"].as_u64().unwrap() as usize;
    let annotations: Vec<_> = std::fs::read_dir(out.join("annotations")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(annotations.len(), train.div_ceil(3));
    let (width, height) = image::image_dimensions(&annotations[0]).unwrap();
    let any_frame = std::fs::read_dir(walk.join("images")).unwrap().next().unwrap().unwrap().path();
    let (frame_width, frame_height) = image::image_dimensions(any_frame).unwrap();
    assert_eq!((width, height), (3 * frame_width, frame_height));
    let config = repo_file("configs/wvn-fifo.toml");
    let refused = imost(&["run", config.to_str().unwrap(), "--walk", "x", "--out", "y", "--annotations-every", "0"]);
    assert!(assert_clean_failure(&refused).contains("--annotations-every must be at least 1"));
}

/// `--look-at` (issue 18): unlabelled pictures of any size are predicted after training
/// and drawn with both maps; a picture of the walk's own ground is familiar, a flat
/// magenta one is not; a corrupt picture is refused, by name, before the stream starts.
#[test]
fn look_at_draws_unlabelled_pictures_and_refuses_a_corrupt_one() {
    let dir = tempfile::tempdir().unwrap();
    let walk = tiny_walk(dir.path());
    let frames = std::fs::read_to_string(walk.join("frames.csv")).unwrap();
    let test_image = frames.lines().find(|l| l.contains(",test,")).unwrap().split(',').nth(4).unwrap().to_owned();
    let familiar = dir.path().join("familiar.png");
    let original = image::open(walk.join(&test_image)).unwrap();
    // Twice the size: the run brings it back to the camera's.
    original
        .resize_exact(2 * original.width(), 2 * original.height(), image::imageops::FilterType::Nearest)
        .save(&familiar)
        .unwrap();
    let magenta = dir.path().join("magenta.png");
    image::RgbImage::from_pixel(150, 40, image::Rgb([250, 0, 250])).save(&magenta).unwrap();
    let out = dir.path().join("out");
    let config = repo_file("configs/imost-footprint.toml");
    let mut args =
        vec!["run", config.to_str().unwrap(), "--walk", walk.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend(["--quiet", "--look-at", familiar.to_str().unwrap(), magenta.to_str().unwrap()]);
    let output = imost(&args);
    assert!(output.status.success(), "{}", stderr(&output));
    let (w, h) = (original.width(), original.height());
    for name in ["familiar", "magenta"] {
        let drawn = out.join("look-at").join(format!("{name}.png"));
        assert_eq!(image::image_dimensions(&drawn).unwrap(), (3 * w, h), "image | prediction | confidence");
    }
    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let looked = metrics["look_at"].as_array().unwrap();
    assert_eq!(looked.iter().map(|l| l["image"].as_str().unwrap()).collect::<Vec<_>>(), ["familiar", "magenta"]);
    let confidence = |i: usize| looked[i]["mean_confidence"].as_f64().unwrap();
    assert!(confidence(0) > confidence(1) + 0.1, "familiar {} against magenta {}", confidence(0), confidence(1));
    assert!(looked[0]["called_traversable"].as_f64().unwrap() > 0.05, "{looked:?}");

    let broken = dir.path().join("broken.png");
    std::fs::write(&broken, b"\x89PNG not really").unwrap();
    let refused_out = dir.path().join("refused");
    let mut args = vec!["run", config.to_str().unwrap(), "--walk", walk.to_str().unwrap()];
    args.extend(["--out", refused_out.to_str().unwrap(), "--quiet", "--look-at", broken.to_str().unwrap()]);
    let message = assert_clean_failure(&imost(&args));
    assert!(message.contains("broken.png") && message.contains("--look-at"), "{message}");
    assert!(!refused_out.join("metrics.json").exists() && !refused_out.join("events.jsonl").exists());
}

#[test]
fn demo_renders_its_walk_and_runs_the_embedded_default() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let output = imost(&["demo", "--out", out.to_str().unwrap(), "--frames-scale", "0.03", "--quiet"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(String::from_utf8_lossy(&output.stdout).contains("imost-embedded on five-scenes"));
    assert!(out.join("walk/walk.toml").is_file());
    assert!(out.join("run/metrics.json").is_file());
}

/// The bytes mimalloc's exit statistics (`MIMALLOC_SHOW_STATS`) say it handed back to
/// the kernel, as printed ("0", "26.1 MiB").
fn purged(output: &Output) -> String {
    let message = stderr(output);
    let line = message.lines().find(|l| l.trim_start().starts_with("purged")).unwrap_or_else(|| {
        panic!("no `purged` line in mimalloc's statistics: {message}");
    });
    line.split(':').nth(1).unwrap().trim().to_owned()
}

#[test]
fn the_binary_keeps_freed_memory_unless_the_environment_says_otherwise() {
    let dir = tempfile::tempdir().unwrap();
    let render = |out: &str, purge_delay: Option<&str>| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_imost"));
        command.args(["sim", "five-scenes", "--frames-scale", "0.03", "--out"]).arg(dir.path().join(out));
        command.env("MIMALLOC_SHOW_STATS", "1").env_remove("MIMALLOC_PURGE_DELAY");
        if let Some(delay) = purge_delay {
            command.env("MIMALLOC_PURGE_DELAY", delay);
        }
        let output = command.output().unwrap();
        assert!(output.status.success(), "{}", stderr(&output));
        output
    };
    assert_eq!(purged(&render("kept", None)), "0", "the binary handed freed memory back to the kernel");
    // The same work, purging at once as the environment asks: memory does go back.
    let asked = purged(&render("purged", Some("0")));
    assert_ne!(asked, "0", "MIMALLOC_PURGE_DELAY=0 was not obeyed, or the render freed nothing");
}

fn write_config(dir: &Path, from: &str, edit: impl Fn(&str) -> String) -> String {
    let text = std::fs::read_to_string(repo_file(from)).unwrap();
    let path = dir.join("edited.toml");
    std::fs::write(&path, edit(&text)).unwrap();
    path.to_str().unwrap().to_owned()
}

fn run_with(config: &str, walk: &Path, out: &Path) -> Output {
    imost(&["run", config, "--walk", walk.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
}

#[test]
fn misspelt_kind_or_field_names_the_key_and_the_choices() {
    let dir = tempfile::tempdir().unwrap();
    let walk = dir.path().join("no-walk-needed");
    let out = dir.path().join("out");

    let config = write_config(dir.path(), "configs/wvn-fifo.toml", |t| t.replace("kind = \"fifo\"", "kind = \"fifi\""));
    let message = assert_clean_failure(&run_with(&config, &walk, &out));
    assert!(message.contains("edited.toml: `memory.kind`: unknown memory kind `fifi`"), "{message}");
    let registered = kinds(Family::Memory).join(", ");
    assert!(registered.contains("fifo, idm"), "{registered}");
    assert!(message.contains(&format!("registered kinds: {registered}")), "{message}");

    let config = write_config(dir.path(), "configs/wvn-fifo.toml", |t| t.replace("capacity = 150", "capacitty = 150"));
    let message = assert_clean_failure(&run_with(&config, &walk, &out));
    assert!(message.contains("`memory.capacitty`") && message.contains("unknown field `capacitty`"), "{message}");

    let config = write_config(dir.path(), "configs/wvn-fifo.toml", |t| t.replace("capacity = 150", "capacity = 0"));
    let walk = tiny_walk(dir.path());
    let message = assert_clean_failure(&run_with(&config, &walk, &out));
    assert!(message.contains("`memory.capacity`: must be at least 1, found 0"), "{message}");
}

#[test]
fn corrupt_image_and_nan_pose_are_reported_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let walk = tiny_walk(dir.path());
    let out = dir.path().join("out");
    let config = repo_file("configs/wvn.toml");
    let config = config.to_str().unwrap();

    // Frame 3 (line 5 of frames.csv) gets a truncated PNG.
    let image = walk.join("images/000003.png");
    let bytes = std::fs::read(&image).unwrap();
    std::fs::write(&image, &bytes[..bytes.len() / 3]).unwrap();
    let message = assert_clean_failure(&run_with(config, &walk, &out));
    assert!(message.contains("000003.png") && message.contains("frames.csv line 5"), "{message}");

    let walk = tiny_walk(&dir.path().join("second"));
    edit_line(&walk.join("frames.csv"), 4, |l| {
        let mut fields: Vec<&str> = l.split(',').collect();
        fields[9] = "nan";
        fields.join(",")
    });
    let message = assert_clean_failure(&run_with(config, &walk, &out));
    assert!(message.contains("frames.csv line 4, column `qx`"), "{message}");
}

#[test]
fn a_walk_with_nothing_to_learn_or_score_is_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let walk = tiny_walk(dir.path());
    let frames = std::fs::read_to_string(walk.join("frames.csv")).unwrap();
    let header = frames.lines().next().unwrap().to_owned();
    let keep = |split: &str| -> String {
        let rows: Vec<&str> = frames.lines().skip(1).filter(|l| l.split(',').nth(2) == Some(split)).collect();
        format!("{header}\n{}\n", rows.join("\n"))
    };
    let config = repo_file("configs/wvn-fifo.toml");
    let config = config.to_str().unwrap();
    let no_self_check =
        write_config(dir.path(), "configs/wvn-fifo.toml", |t| format!("{t}\n[eval]\nholdout_every = 0\n"));
    let cases = [
        (format!("{header}\n"), config.to_owned(), "the walk has no frames"),
        (keep("test"), config.to_owned(), "the walk has no train frames"),
        (keep("train"), no_self_check, "the walk has no test frames"),
    ];
    for (k, (csv, config, expected)) in cases.iter().enumerate() {
        std::fs::write(walk.join("frames.csv"), csv).unwrap();
        let out = dir.path().join(format!("out{k}"));
        let message = assert_clean_failure(&run_with(config, &walk, &out));
        assert!(message.contains("frames.csv") && message.contains(expected), "{message}");
        assert!(!out.exists(), "{} was written for a walk that cannot run", out.display());
    }
    // With the self-check on, train frames alone are a walk that runs.
    std::fs::write(walk.join("frames.csv"), keep("train")).unwrap();
    let output = run_with(config, &walk, &dir.path().join("self-check"));
    assert!(output.status.success(), "{}", stderr(&output));
}

#[test]
fn ablate_runs_an_ablation_file_and_refuses_bad_options() {
    let dir = tempfile::tempdir().unwrap();
    fast_variant(dir.path());
    let ablation = dir.path().join("small.toml");
    std::fs::write(
        &ablation,
        "name = \"small\"\nseeds = [0]\n[walk]\nbuiltin = \"five-scenes\"\nwidth = 64\nheight = 48\n\
         frames_scale = 0.02\n[[variant]]\nconfig = \"fast.toml\"\n",
    )
    .unwrap();
    let out = dir.path().join("results");
    let args = ["ablate", ablation.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    let output = imost(&[&args[..], &["--jobs", "1"]].concat());
    assert!(output.status.success(), "{}", stderr(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("| wvn-fifo |") && stdout.contains("(1 runs, 0 of them found finished)"), "{stdout}");
    assert!(out.join("report.md").is_file() && out.join("walk/walk.toml").is_file());

    let message = assert_clean_failure(&imost(&[&args[..], &["--jobs", "0"]].concat()));
    assert!(message.contains("--jobs must be at least 1"), "{message}");

    // The cluster workflow's steps: the plan, one task, the merge; a bad shard.
    let parts = dir.path().join("parts");
    let parts_args = ["ablate", ablation.to_str().unwrap(), "--out", parts.to_str().unwrap(), "--quiet"];
    let output = imost(&[&parts_args[..], &["--plan"]].concat());
    let plan = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success() && plan.lines().count() == 2, "{plan}");
    assert!(plan.lines().nth(1).unwrap().starts_with("0\twvn-fifo\tbase\t0\t"), "{plan}");
    let output = imost(&[&parts_args[..], &["--merge"]].concat());
    assert!(assert_clean_failure(&output).contains("no finished run to merge"));
    let output = imost(&[&parts_args[..], &["--task", "0"]].concat());
    assert!(output.status.success(), "{}", stderr(&output));
    let output = imost(&[&parts_args[..], &["--merge"]].concat());
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(String::from_utf8_lossy(&output.stdout).contains("(1 runs merged, 0 not finished)"));
    assert!(std::fs::read_to_string(parts.join("report.md")).unwrap().contains("| wvn-fifo |"));
    for (shard, expected) in [("2/2", "I must be below N"), ("1", "expected I/N"), ("a/2", "`a` in `a/2`")] {
        let output = imost(&[&parts_args[..], &["--shard", shard]].concat());
        assert_eq!(output.status.code(), Some(2), "clap refuses a bad --shard");
        assert!(stderr(&output).contains(expected), "{shard}: {}", stderr(&output));
    }
    // The walk in the folder was rendered at 64×48: other settings are refused, not overwritten.
    std::fs::write(&ablation, std::fs::read_to_string(&ablation).unwrap().replace("width = 64", "width = 80")).unwrap();
    let message = assert_clean_failure(&imost(&args));
    assert!(message.contains("holds a walk rendered with other settings"), "{message}");
}

/// A real recording fetched by `cargo xtask fetch-samples`; the test fails naming that
/// command when it is missing.
fn sample(sample: &imost_import::samples::Sample) -> std::path::PathBuf {
    imost_import::samples::path(sample).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
#[ignore = "needs `cargo xtask fetch-samples`"]
fn both_real_bags_import_into_walks_that_run() {
    let dir = tempfile::tempdir().unwrap();
    let t265 = dir.path().join("t265");
    let bag = sample(&imost_import::samples::T265_BAG);
    let config = repo_file("configs/import/t265-locoffice.toml");
    let output = imost(&[
        "import",
        bag.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
        "--out",
        t265.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(String::from_utf8_lossy(&output.stdout).contains("2 of 3 images written"));

    // The road bag has no poses: a straight drive at 10 m/s as a TUM file, the calibration
    // YAML given by flag.
    let road = dir.path().join("road");
    let bag = sample(&imost_import::samples::UTBM_BAG);
    let listing = imost(&["import", bag.to_str().unwrap(), "--list"]);
    let listing = String::from_utf8_lossy(&listing.stdout);
    assert!(listing.contains("/BB2_9211442/left/image_raw") && listing.contains("sensor_msgs/Image"), "{listing}");
    let config = std::fs::read_to_string(repo_file("configs/import/utbm-road.toml")).unwrap();
    std::fs::write(dir.path().join("road.toml"), config).unwrap();
    // The bag's clock: 2016; a trajectory over a wide window around it.
    std::fs::write(dir.path().join("utbm-road.tum"), "1.0e9 0 0 0 0 0 0 1\n2.0e9 1.0e10 0 0 0 0 0 1\n").unwrap();
    let calibration = sample(&imost_import::samples::UTBM_CALIBRATION);
    let road_toml = dir.path().join("road.toml");
    let args = ["import", bag.to_str().unwrap(), "--config", road_toml.to_str().unwrap()];
    let output = imost(
        &[&args[..], &["--calibration", calibration.to_str().unwrap(), "--out", road.to_str().unwrap()]].concat(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        String::from_utf8_lossy(&output.stdout).contains("5 of 5 images written"),
        "{}",
        String::from_utf8_lossy(&output.stdout)
    );

    for walk in [&t265, &road] {
        let out = dir.path().join("run");
        let output = run_with(repo_file("configs/wvn-fifo.toml").to_str().unwrap(), walk, &out);
        assert!(output.status.success(), "{}: {}", walk.display(), stderr(&output));
        assert!(out.join("metrics.json").is_file());
    }
    // The road walk moved (10 m/s): its train frames became nodes the learner trained on.
    let metrics = std::fs::read_to_string(dir.path().join("run/metrics.json")).unwrap();
    assert!(metrics.contains("\"train_frames\": 5"), "{metrics}");

    // Bad input: a recording that is not one, a missing topic.
    let not_a_bag = dir.path().join("notes.bag");
    std::fs::write(&not_a_bag, "hello").unwrap();
    let message = assert_clean_failure(&imost(&["import", not_a_bag.to_str().unwrap(), "--list"]));
    assert!(message.contains("notes.bag") && message.contains("neither a ROS1 bag"), "{message}");
}
