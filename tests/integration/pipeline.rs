//! The online loop through the library: determinism and the shipped variants.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use imost::core::config::{Family, PipelineConfig, kinds, plugins};
use imost::core::walk::Walk;
use imost::pipeline::{RunOptions, run};

use crate::common::{five_scenes_walk, repo_file, tiny_family_walk, tiny_walk};

fn load(relative: &str) -> PipelineConfig {
    PipelineConfig::from_file(&repo_file(relative)).expect("shipped configs parse")
}

#[test]
fn same_config_and_walk_give_identical_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let config = load("configs/wvn-fifo.toml");
    let report = |name: &str| {
        let options = RunOptions::quiet(dir.path().join(name));
        run(&config, &walk, &options).unwrap().without_timing()
    };
    let (a, b) = (report("a"), report("b"));
    assert_eq!(a, b);
    assert_eq!(
        std::fs::read(dir.path().join("a/learner.safetensors")).unwrap(),
        std::fs::read(dir.path().join("b/learner.safetensors")).unwrap()
    );
    // Every frame with footprint supervision was offered to the memory.
    assert_eq!(a.stream.nodes_offered + a.stream.frames_without_supervision, a.stream.train_frames);
    assert!(a.memory.nodes > 0 && a.memory.nodes <= a.stream.nodes_offered);
    assert!(a.stream.learner_steps > 0 && a.stream.final_loss.is_some_and(f32::is_finite));
    // Footprint labels are sparse but exact: precision 1 against ground truth.
    let annotation = a.annotation.clone().expect("the tiny walk has ground truth on train frames");
    assert!(annotation.precision.is_some_and(|p| p > 0.99), "{annotation:?}");
    // Per scene, the same pixels: pooled, the counts give the overall IoU and precision.
    let scenes: Vec<&str> = a.annotation_per_scene.iter().map(|c| c.scene.as_str()).collect();
    assert_eq!(scenes, walk.scenes());
    let sum = |f: fn(&imost::report::AnnotationCounts) -> u64| a.annotation_per_scene.iter().map(f).sum::<u64>();
    let (tp, fp, fn_) =
        (sum(|c| c.counts.true_positive), sum(|c| c.counts.false_positive), sum(|c| c.counts.false_negative));
    assert!((annotation.iou.unwrap() - tp as f64 / (tp + fp + fn_) as f64).abs() < 1e-9);
    assert!((annotation.precision.unwrap() - tp as f64 / (tp + fp) as f64).abs() < 1e-9);
    // The continual protocol: one row per scene, in stream order, the last row being the
    // final per-scene evaluation.
    let continual = a.continual.expect("continual evaluation is on by default");
    let scenes = walk.scenes();
    assert_eq!(continual.stages, scenes);
    assert_eq!(continual.scenes, scenes);
    assert_eq!(continual.iou.len(), scenes.len());
    assert_eq!(continual.after_train_frames.last(), Some(&a.stream.train_frames));
    let final_iou: Vec<Option<f64>> = a.per_scene.iter().map(|s| s.metrics.iou).collect();
    assert_eq!(continual.iou.last(), Some(&final_iou));
    // Forgetting may be negative (a scene improved later), but it is defined here.
    assert!(continual.forgetting_iou.is_some_and(f64::is_finite), "{:?}", continual.forgetting_iou);
}

#[test]
fn a_walk_that_returns_to_its_first_scene_is_scored_at_each_visit() {
    let dir = tempfile::tempdir().unwrap();
    // validation-0 returns to its first scene at the end (every third family walk does).
    let plan = imost::sim::builtin_walk("validation-0").unwrap().scaled(64, 48, 0.05);
    let first = plan.scenes[0].0.name.clone();
    assert_eq!(plan.scenes.last().unwrap().0.name, first);
    plan.render(&dir.path().join("walk"), None).unwrap();
    let walk = Walk::open(&dir.path().join("walk")).unwrap();
    let options = RunOptions::quiet(dir.path().join("run"));
    let report = run(&load("configs/wvn-fifo.toml"), &walk, &options).unwrap();
    let continual = report.continual.unwrap();
    // One stage per contiguous run of a scene: the first scene twice, first and last.
    let runs: Vec<String> = plan.scenes.iter().map(|(s, _, _)| s.name.clone()).collect();
    assert_eq!(continual.stages, runs);
    assert_eq!(continual.scenes.len(), runs.len() - 1);
    let [revisit] = &continual.revisits[..] else { panic!("{:?}", continual.revisits) };
    assert_eq!((revisit.scene.as_str(), revisit.visits.clone()), (first.as_str(), vec![0, runs.len() - 1]));
    let column = continual.scenes.iter().position(|s| *s == first).unwrap();
    assert_eq!(revisit.before_return, continual.iou[runs.len() - 2][column]);
    assert_eq!(revisit.after_return, continual.iou[runs.len() - 1][column]);
    assert!(std::fs::read_to_string(dir.path().join("run/metrics.json")).unwrap().contains("\"revisits\""));
}

#[test]
fn a_walk_without_test_masks_gets_a_self_check_on_held_out_stretches() {
    use imost::core::walk::{NewFrame, Split, WalkWriter};
    let dir = tempfile::tempdir().unwrap();
    let labelled = Walk::open(&tiny_walk(dir.path())).unwrap();
    // The same train frames as an imported recording would give them: no masks, no test frames.
    let bare = dir.path().join("bare");
    let mut writer = WalkWriter::create(&bare, &labelled.meta).unwrap();
    for frame in labelled.train_frames() {
        let image = labelled.load_image(frame).unwrap();
        writer
            .write(&NewFrame {
                timestamp_s: frame.timestamp_s,
                split: Split::Train,
                scene: &frame.scene,
                world_from_base: frame.world_from_base,
                image: &image,
                mask: None,
                novel: None,
                jpeg_quality: None,
            })
            .unwrap();
    }
    writer.finish().unwrap();
    let walk = Walk::open(&bare).unwrap();
    let text = std::fs::read_to_string(repo_file("configs/wvn-fifo.toml")).unwrap()
        + "\n[eval]\nholdout_every = 3\nholdout_frames = 4\n";
    let config = PipelineConfig::from_toml(&text, "self-check").unwrap();
    let run_in = |name: &str, config: &PipelineConfig| {
        let options = RunOptions::quiet(dir.path().join(name));
        run(config, &walk, &options).unwrap()
    };
    let report = run_in("run", &config);
    let check = report.self_check.clone().expect("no labelled test frames: a self-check");
    // Frames 8–11, 20–23, … of the stream are held out: a third of the 82.
    let train = walk.train_frames().count();
    let held: usize = check.per_scene.iter().map(|s| s.held_out_frames).sum();
    assert_eq!(held, (0..train).filter(|i| (i / 4) % 3 == 2).count());
    assert!(check.per_scene.iter().all(|s| s.image_predicted_traversable.is_some_and(|v| (0.0..=1.0).contains(&v))));
    // The robot's own footprints are where it learnt the ground is traversable: they are
    // predicted so more often than the image as a whole.
    let (mut footprints, mut images) = (0.0, 0.0);
    for scene in &check.per_scene {
        footprints += scene.footprints_predicted_traversable.unwrap_or_default();
        images += scene.image_predicted_traversable.unwrap_or_default();
    }
    assert!(footprints > images, "footprints {footprints}, images {images} over {:?}", check.per_scene);
    // Held-out frames are not learnt from: only the others were offered to the memory.
    assert_eq!(report.stream.nodes_offered + report.stream.frames_without_supervision, train - held);
    // With the self-check off, such a walk has nothing to score: refused, naming frames.csv.
    let off = PipelineConfig::from_toml(&text.replace("holdout_every = 3", "holdout_every = 0"), "off").unwrap();
    let refused = run(&off, &walk, &RunOptions::quiet(dir.path().join("off"))).unwrap_err().to_string();
    assert!(refused.contains("frames.csv") && refused.contains("no test frames"), "{refused}");
    assert!(!dir.path().join("off").exists());
    assert!(report.summary().contains("self-check"), "{}", report.summary());
}

#[test]
fn the_refiner_changes_the_prediction_and_nothing_the_learner_sees() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let mut config = load("configs/wvn-fifo.toml");
    let run_as = |config: &PipelineConfig, name: &str| {
        let options = RunOptions::quiet(dir.path().join(name));
        run(config, &walk, &options).unwrap().without_timing()
    };
    config.refiner = None;
    let raw = run_as(&config, "raw");
    config.refiner =
        PipelineConfig::from_toml(&minimal_with("[refiner]\nkind = \"segment_mean\"\n"), "r.toml").unwrap().refiner;
    let refined = run_as(&config, "refined");
    assert_eq!(raw.stream, refined.stream);
    assert_eq!(raw.memory, refined.memory);
    assert_eq!(
        std::fs::read(dir.path().join("raw/learner.safetensors")).unwrap(),
        std::fs::read(dir.path().join("refined/learner.safetensors")).unwrap(),
        "the refiner is not part of training"
    );
    assert_ne!(raw.overall, refined.overall, "the refined prediction is scored");
}

/// The confidence map (issue 18): calibrated on the memory's traversable pixels, it is
/// higher on ground than on the rest; gating lowers every score, so recall cannot rise;
/// `confidence.gate` reports the gated map and changes nothing the learner sees.
#[test]
fn the_confidence_map_knows_the_ground_it_walked_on_and_can_gate_the_prediction() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let shipped = std::fs::read_to_string(repo_file("configs/imost-footprint.toml")).unwrap();
    let parsed = PipelineConfig::from_toml(&shipped, "imost-footprint.toml").unwrap().confidence;
    assert!(parsed.gate && parsed.start == 3.0, "the shipped IMOST variants gate: {parsed:?}");
    // WVN's ramp (start 0), which gates hard enough to show on a tiny walk.
    let ramp = |gate: bool| format!("[confidence]\ngate = {gate}\nstart = 0.0\n");
    // The fixed 0.5, so that what is compared is the gate alone (each map's own threshold
    // would move with it).
    let text = shipped.replace("[confidence]\ngate = true\nstart = 3.0\n", "").replace("threshold = \"otsu\"", "");
    let run_as = |extra: &str, name: &str| {
        let config = PipelineConfig::from_toml(&format!("{text}\n{extra}"), name).unwrap();
        run(&config, &walk, &RunOptions::quiet(dir.path().join(name))).unwrap().without_timing()
    };
    let plain = run_as(&ramp(false), "plain");
    let confidence = plain.confidence.clone().expect("the tiny walk has test frames");
    let calibration = confidence.calibration.expect("the memory holds traversable pixels");
    assert!(calibration.pixels > 0 && calibration.mean > 0.0 && calibration.std > 0.0, "{calibration:?}");
    let (on_ground, elsewhere) = (confidence.mean_on_traversable.unwrap(), confidence.mean_on_not_traversable.unwrap());
    assert!(on_ground > elsewhere + 0.05, "confidence on ground {on_ground}, elsewhere {elsewhere}");
    assert!(!confidence.gate);
    assert_eq!(plain.overall, confidence.ungated, "the plain run reports the learner's traversability");
    let gated = confidence.gated.clone().expect("a calibration gives a gated map");
    assert_ne!(gated, confidence.ungated);
    assert!(gated.recall.unwrap() <= confidence.ungated.recall.unwrap() + 1e-12, "{gated:?}");
    // The overlays gain a fourth panel, the confidence.
    let overlay = std::fs::read_dir(dir.path().join("plain/overlays")).unwrap().next().unwrap().unwrap().path();
    let width = imost::core::image::image_dimensions(&overlay).unwrap().0;
    assert_eq!(width, 4 * walk.meta.camera.width);

    let gating = run_as(&ramp(true), "gated");
    assert_eq!(gating.overall, gated, "the gated run reports the gated map, on the same calibration");
    assert_eq!(gating.stream, plain.stream);
    assert_eq!(gating.memory, plain.memory);
    let err = PipelineConfig::from_toml(&format!("{text}\n[confidence]\nk = -1.0\n"), "bad.toml").unwrap_err();
    assert_eq!(err.key, "confidence.k", "{err}");
}

/// The decision threshold (issue 29): a rule other than the fixed 0.5 moves each test
/// image's decision, and nothing the learner or the memory sees. Each frame at its own
/// best threshold (the ceiling of every such rule, 033) counts every labelled pixel, beats
/// every rule, and hardly depends on which rule recentred the map: a rule moves the
/// threshold, not the ranking.
#[test]
fn a_threshold_that_follows_the_scene_changes_the_decision_and_nothing_learnt() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let shipped = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let parsed = PipelineConfig::from_toml(&shipped, "imost-embedded.toml").unwrap().decision;
    assert_eq!(parsed.threshold, imost::core::decision::ThresholdRule::Otsu, "the shipped default: {parsed:?}");
    // Each rule by name and the `[decision]` lines that replace the shipped one.
    let run_as = |name: &str, decision: &str| {
        let text = shipped.replace("threshold = \"otsu\"", decision);
        let config = PipelineConfig::from_toml(&text, name).unwrap();
        let report = run(&config, &walk, &RunOptions::quiet(dir.path().join(name))).unwrap().without_timing();
        (report, std::fs::read(dir.path().join(name).join("learner.safetensors")).unwrap())
    };
    let (fixed, fixed_weights) = run_as("fixed", "threshold = \"fixed\"");
    let ceiling = |report: &imost::pipeline::report::RunReport| report.threshold_ceiling.clone().unwrap();
    let decided: Vec<(&str, (imost::pipeline::report::RunReport, Vec<u8>))> = [
        ("otsu", "threshold = \"otsu\""),
        ("nearest_nodes", "threshold = \"nearest_nodes\""),
        ("nearest_nodes_before", "threshold = \"nearest_nodes\"\nbefore_refiner = true"),
        ("levels_by_share", "threshold = \"levels_by_share\""),
        ("otsu_before", "threshold = \"otsu\"\nbefore_refiner = true"),
    ]
    .into_iter()
    .map(|(name, decision)| (name, run_as(name, decision)))
    .collect();
    // Decided before the refiner (033): the same learner, another decision.
    let (otsu, before) = (&decided[0].1.0, &decided[4].1.0);
    assert_ne!(before.overall.iou, otsu.overall.iou, "deciding before the refiner moved the decision");
    for (rule, (decided, weights)) in &decided[..4] {
        assert_eq!(weights, &fixed_weights, "{rule}: the decision is not part of training");
        assert_eq!((&decided.stream, &decided.memory), (&fixed.stream, &fixed.memory), "{rule}");
        assert_ne!(decided.overall.iou, fixed.overall.iou, "{rule}: the decision moved");
        let (best, counts) = (ceiling(decided), ceiling(decided).overall);
        assert_eq!(counts.true_positive + counts.false_negative, decided.overall.positives, "{rule}");
        assert_eq!(counts.false_positive + counts.true_negative, decided.overall.negatives, "{rule}");
        for report in [decided, &fixed] {
            assert!(counts.miou().unwrap() >= report.overall.miou.unwrap(), "{rule}: {best:?}");
        }
        let moved = (counts.miou().unwrap() - ceiling(&fixed).overall.miou().unwrap()).abs();
        assert!(moved < 0.01, "{rule}: the ceiling moved by {moved}");
        assert!(best.per_scene.iter().all(|s| s.mean_threshold.is_some_and(|t| (0.0..=1.0).contains(&t))));
    }
}

/// The probe frames (issue 18): scored apart, they change nothing of the ordinary test
/// metrics; the report counts never-seen, non-traversable pixels in visited scenes and in
/// the unvisited one, and the gated map, whose scores are never higher, calls no more of
/// them traversable than the plain one.
#[test]
fn probe_frames_score_what_no_train_frame_showed_and_leave_the_test_metrics_alone() {
    let dir = tempfile::tempdir().unwrap();
    let with = Walk::open(&tiny_family_walk(dir.path(), "with", true)).unwrap();
    let without = Walk::open(&tiny_family_walk(dir.path(), "without", false)).unwrap();
    assert!(with.probe_frames().count() > 0 && without.probe_frames().count() == 0);
    // The fixed 0.5: with a threshold per map the gated one may call more pixels
    // traversable than the plain one (compared below).
    let shipped = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let config =
        PipelineConfig::from_toml(&shipped.replace("threshold = \"otsu\"", ""), "imost-embedded.toml").unwrap();
    let probed = run(&config, &with, &RunOptions::quiet(dir.path().join("probed"))).unwrap().without_timing();
    let plain = run(&config, &without, &RunOptions::quiet(dir.path().join("plain"))).unwrap().without_timing();
    assert_eq!(probed.overall, plain.overall);
    assert_eq!(probed.per_scene, plain.per_scene);
    assert_eq!(probed.continual, plain.continual);
    assert!(plain.unknown.is_none());
    let unknown = probed.unknown.expect("the walk has probe frames");
    assert_eq!(unknown.frames, with.probe_frames().count());
    assert!(unknown.pixels_in_visited_scenes > 0 && unknown.pixels_in_unvisited_scenes > 0, "{unknown:?}");
    let (ungated, gated) = (unknown.ungated, unknown.gated.expect("the memory calibrates"));
    for (u, g) in [(ungated.all, gated.all), (ungated.visited_scenes, gated.visited_scenes)] {
        let (u, g) = (u.unwrap(), g.unwrap());
        assert!((0.0..=1.0).contains(&u) && g <= u + 1e-12, "gated {g} against plain {u}");
    }
    assert!(unknown.mean_confidence.is_some_and(|c| (0.0..=1.0).contains(&c)));
    assert_eq!(unknown.reported(), &gated, "the shipped config reports the gated map");
    let probe_overlays = std::fs::read_dir(dir.path().join("probed/overlays"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("probe_loading_yard_"))
        .count();
    assert!(probe_overlays > 0, "the unvisited scene's probes are drawn");
}

/// One-class views (ledger 027): bands of the test frames that hold ground alone or no
/// ground are predicted as images of their own. Otsu's split of every image calls part of
/// a view of ground alone not traversable, where the fixed 0.5 does not; the one-class
/// tests keep such views at the fixed 0.5, and neither the views nor the tests change
/// anything the learner sees.
#[test]
fn one_class_views_show_what_splitting_every_image_costs_and_the_tests_win_it_back() {
    let dir = tempfile::tempdir().unwrap();
    let walk = five_scenes_walk(dir.path(), 160, 120, 0.2);
    let shipped = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let run_as = |name: &str, decision: &str| {
        let text = shipped.replace("threshold = \"otsu\"", decision);
        let config = PipelineConfig::from_toml(&text, name).unwrap();
        run(&config, &walk, &RunOptions::quiet(dir.path().join(name))).unwrap().without_timing()
    };
    let fixed = run_as("fixed", "threshold = \"fixed\"");
    let otsu = run_as("otsu", "threshold = \"otsu\"");
    let tested = run_as("tested", "threshold = \"otsu\"\nground_alone_above = 0.5\nno_ground_below = 0.3");
    let views = |report: &imost::pipeline::report::RunReport| report.one_class.expect("the walk has test frames");
    let (at_half, split, kept) = (views(&fixed), views(&otsu), views(&tested));
    assert!(split.ground.views > 0 && split.obstacles.views > 0, "{split:?}");
    assert_eq!((at_half.ground.pixels, kept.ground.pixels), (split.ground.pixels, split.ground.pixels));
    let share = |s: imost::pipeline::report::OneClassShare| s.called_right.unwrap();
    eprintln!("ground alone: 0.5 {at_half:?}\nOtsu {split:?}\ntested {kept:?}");
    assert!(share(split.ground) + 0.03 < share(at_half.ground), "Otsu splits views of ground alone");
    assert!(share(kept.ground) > share(split.ground) + 0.03, "the test keeps them whole");
    assert!(share(kept.obstacles) >= share(split.obstacles));
    for report in [&otsu, &tested] {
        assert_eq!((&report.stream, &report.memory), (&fixed.stream, &fixed.memory), "the decision is not learnt");
    }
}

#[test]
fn the_accuracy_matrix_can_be_turned_off() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let text = std::fs::read_to_string(repo_file("configs/wvn-fifo.toml")).unwrap() + "\n[eval]\ncontinual = false\n";
    let config = PipelineConfig::from_toml(&text, "no-continual").unwrap();
    let report = run(&config, &walk, &RunOptions::quiet(dir.path().join("run"))).unwrap();
    assert!(report.continual.is_none());
    assert!(report.overall.iou.is_some());
}

/// Scores `config` on `walk` against the floor of calling every pixel traversable:
/// `None` when its mIoU clears the floor by `margin` and both classes' recall is at
/// least `min_recall`, else the line saying how it fell short.
fn below_the_floor(
    config: &PipelineConfig,
    walk: &Walk,
    out: &std::path::Path,
    margin: f64,
    min_recall: f64,
) -> Option<String> {
    use imost::core::metrics::Confusion;
    let report = run(config, walk, &RunOptions::quiet(out.join(&config.name))).unwrap();
    let m = &report.overall;
    let floor = Confusion::everything_traversable(m.positives, m.negatives).miou().unwrap();
    let (miou, recall, other) =
        (m.miou.unwrap_or(0.0), m.recall.unwrap_or(0.0), m.recall_not_traversable.unwrap_or(0.0));
    let line = format!(
        "{}: mIoU {miou:.3} (floor {floor:.3} + {margin}), recall {recall:.3} on ground, {other:.3} elsewhere (≥ {min_recall})",
        config.name
    );
    eprintln!("{line}");
    (miou < floor + margin || recall < min_recall || other < min_recall).then_some(line)
}

/// The guard of issue 28: on the demo walk at the demo's size, the embedded default must
/// see both classes, clearly above the map that calls everything traversable (whose
/// traversable IoU alone reads 0.70 there). Run against the config of 9222a8f
/// (`outside = "unknown"`), it fails: mIoU 0.515 against a floor of 0.349, recall
/// 1.000 on the ground and 0.271 elsewhere; today's default: 0.786, 0.978 and 0.731.
#[test]
fn the_embedded_default_sees_both_classes_on_the_demo_walk() {
    let dir = tempfile::tempdir().unwrap();
    let walk = five_scenes_walk(dir.path(), 320, 240, 0.2);
    let config = load("configs/imost-embedded.toml");
    assert_eq!(config.name, "imost-embedded");
    if let Some(failure) = below_the_floor(&config, &walk, dir.path(), 0.25, 0.5) {
        panic!("the embedded default gave up on a class: {failure}");
    }
}

/// The same guard for every other shipped variant, at a looser margin (0.1, no recall
/// bound) and, to keep the suite's time, on the demo walk at half its size (160×120).
/// `imost.toml` is left out: its FastSAM needs a user's model file, and the test fixture
/// is an untrained network whose masks say nothing about quality.
#[test]
fn every_shipped_variant_clears_the_floor_on_the_demo_walk() {
    let dir = tempfile::tempdir().unwrap();
    let walk = five_scenes_walk(dir.path(), 160, 120, 0.2);
    let mut configs: Vec<std::path::PathBuf> = std::fs::read_dir(repo_file("configs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && !p.ends_with("imost.toml") && !p.ends_with("imost-embedded.toml"))
        .collect();
    configs.sort();
    assert_eq!(configs.len(), 9, "{configs:?}");
    let failures: Vec<String> = configs
        .iter()
        .filter_map(|path| below_the_floor(&PipelineConfig::from_file(path).unwrap(), &walk, dir.path(), 0.1, 0.0))
        .collect();
    assert!(failures.is_empty(), "variants that gave up on a class:\n{}", failures.join("\n"));
}

#[test]
fn the_ceilings_learn_from_exact_masks_and_refuse_a_walk_without_them() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let labels = load("configs/ceilings/oracle-labels.toml");
    let report = run(&labels, &walk, &RunOptions::quiet(dir.path().join("labels"))).unwrap();
    // The annotation is the ground truth itself.
    let annotation = report.annotation.clone().unwrap();
    assert_eq!((annotation.iou, annotation.miou), (Some(1.0), Some(1.0)), "{annotation:?}");
    // oracle-joint: every node kept, and its extra steps after the stream (fewer here).
    let text = std::fs::read_to_string(repo_file("configs/ceilings/oracle-joint.toml")).unwrap();
    assert!(text.contains("final_steps = 1000"));
    let joint = PipelineConfig::from_toml(&text.replace("final_steps = 1000", "final_steps = 30"), "joint").unwrap();
    let online = PipelineConfig::from_toml(&text.replace("final_steps = 1000", "final_steps = 0"), "joint").unwrap();
    let steps = |config: &PipelineConfig, name: &str| {
        run(config, &walk, &RunOptions::quiet(dir.path().join(name))).unwrap().stream.learner_steps
    };
    assert_eq!(steps(&joint, "joint"), steps(&online, "online") + 30);
    // A walk whose train frames carry no masks (a recording) is refused.
    use imost::core::walk::{NewFrame, WalkWriter};
    let bare = dir.path().join("bare");
    let mut writer = WalkWriter::create(&bare, &walk.meta).unwrap();
    for frame in walk.frames.iter() {
        let image = walk.load_image(frame).unwrap();
        let mask = walk.load_mask(frame).unwrap().filter(|_| frame.split != imost::core::walk::Split::Train);
        writer
            .write(&NewFrame {
                timestamp_s: frame.timestamp_s,
                split: frame.split,
                scene: &frame.scene,
                world_from_base: frame.world_from_base,
                image: &image,
                mask: mask.as_ref(),
                novel: None,
                jpeg_quality: None,
            })
            .unwrap();
    }
    writer.finish().unwrap();
    let error = run(&labels, &Walk::open(&bare).unwrap(), &RunOptions::quiet(dir.path().join("refused"))).unwrap_err();
    assert!(error.to_string().contains("`ground_truth` annotator"), "{error}");
}

#[test]
fn every_shipped_config_parses_and_builds() {
    for entry in std::fs::read_dir(repo_file("configs")).unwrap() {
        let path = entry.unwrap().path();
        // configs/import/ holds import TOMLs, read by the import tests.
        if path.is_dir() {
            continue;
        }
        let config = PipelineConfig::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let text = std::fs::read_to_string(&path).unwrap();
        match config.build() {
            // A config naming a user-supplied model builds where the model is; here it
            // must fail saying what is missing.
            Err(e) if text.contains("kind = \"fastsam\"") => {
                let message = e.to_string();
                let missing = if cfg!(feature = "ort") { "FastSAM-x.onnx" } else { "--features ort" };
                assert!(message.contains(missing), "{}: {message}", path.display());
            }
            built => {
                built.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            }
        }
    }
    let embedded = PipelineConfig::from_toml(imost::DEFAULT_CONFIG, "embedded").unwrap();
    assert_eq!(embedded.name, "imost-embedded");
}

/// The kinds the workspace's sources declare with `#[imost_core::plugin("kind", …)]`, in
/// the crates this build links (a backend behind a feature counts only with it).
fn declared_plugin_kinds() -> Vec<String> {
    let behind_features = [
        ("backends/burn", cfg!(feature = "burn")),
        ("backends/tch", cfg!(feature = "tch")),
        ("runtimes/ort", cfg!(feature = "ort")),
    ];
    let mut kinds = Vec::new();
    let mut folders = vec![repo_file("")];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            let relative = path.strip_prefix(repo_file("")).unwrap().to_string_lossy().into_owned();
            let skipped = ["target", "fuzz", "tests", "docs", "results", ".git"].contains(&relative.as_str())
                || behind_features.iter().any(|(crate_folder, on)| relative == *crate_folder && !on);
            if path.is_dir() && !skipped {
                folders.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).unwrap();
                for (_, rest) in text.match_indices("\n#[imost_core::plugin(").map(|(i, _)| text.split_at(i)) {
                    let kind = rest.split('"').nth(1).expect("a kind string after the attribute");
                    kinds.push(kind.to_owned());
                }
            }
        }
    }
    kinds.sort();
    kinds
}

#[test]
fn every_plugin_the_workspace_declares_is_linked_and_builds() {
    // build.rs links each plugin crate from the manifest; a crate it missed would be
    // declared here and absent from the registry.
    let mut registered: Vec<String> = plugins().iter().map(|p| p.kind.to_owned()).collect();
    registered.sort();
    assert_eq!(registered, declared_plugin_kinds());
    for family in Family::ALL {
        assert!(!kinds(family).is_empty(), "no {} registered", family.trait_name());
    }
    // Every registered kind deserialises with its defaults and builds: `#[plugin]` gave
    // typetag and the registry one name. Kinds that run a model file get a test
    // fixture, and build only where the ort runtime is linked.
    let fixture = |name: &str| repo_file(&format!("runtimes/ort/tests/fixtures/{name}")).display().to_string();
    let required = |kind: &str| match kind {
        "fastsam" => format!("model = {:?}\nimage_size = 64\n", fixture("fastsam_tiny.onnx")),
        "onnx" => {
            format!("model = {:?}\ninput_size = [32, 32]\nstride = 8\nchannels = 4\n", fixture("backbone_tiny.onnx"))
        }
        // HED's weights are fetched, not shipped: here its error path (tests in
        // extractors/hed/tests/hed.rs load real and synthetic weights).
        "hed" => "weights = \"absent/hed.safetensors\"\n".to_owned(),
        _ => String::new(),
    };
    for extractor in kinds(Family::Extractor) {
        for annotator in kinds(Family::Annotator) {
            for memory in kinds(Family::Memory) {
                for learner in kinds(Family::Learner) {
                    let text = format!(
                        "[extractor]\nkind = \"{extractor}\"\n{}[annotator]\nkind = \"{annotator}\"\n{}\
                         [memory]\nkind = \"{memory}\"\n[learner]\nkind = \"{learner}\"\n",
                        required(extractor),
                        required(annotator)
                    );
                    let config = PipelineConfig::from_toml(&text, "generated").unwrap();
                    match config.build() {
                        Err(e) if extractor == "hed" => {
                            let message = e.to_string();
                            assert!(
                                message.contains("absent/hed.safetensors") && message.contains("fetch-weights hed"),
                                "{message}"
                            );
                        }
                        Err(e) if (annotator == "fastsam" || extractor == "onnx") && !cfg!(feature = "ort") => {
                            let message = e.to_string();
                            assert!(message.contains(".runtime`") && message.contains("--features ort"), "{message}");
                        }
                        built => {
                            built.unwrap();
                        }
                    }
                }
            }
        }
    }
}

/// A variant with the embedded components and `extra` appended.
fn minimal_with(extra: &str) -> String {
    format!(
        "[extractor]\nkind = \"lab_texture\"\n[annotator]\nkind = \"felzenszwalb_prompt\"\n\
         [memory]\nkind = \"idm\"\n[learner]\nkind = \"imost_vae\"\n{extra}"
    )
}

#[test]
fn every_refiner_builds_and_a_bad_one_names_its_key() {
    for refiner in kinds(Family::Refiner) {
        let config = PipelineConfig::from_toml(&minimal_with(&format!("[refiner]\nkind = \"{refiner}\"\n")), "r.toml");
        assert!(config.unwrap().build().unwrap().refiner.is_some(), "{refiner}");
    }
    assert!(PipelineConfig::from_toml(&minimal_with(""), "r.toml").unwrap().build().unwrap().refiner.is_none());
    let error = |extra: &str| {
        PipelineConfig::from_toml(&minimal_with(extra), "r.toml")
            .and_then(|c| c.build().map(|_| ()))
            .unwrap_err()
            .to_string()
    };
    let unknown = error("[refiner]\nkind = \"segment_maen\"\n");
    assert!(unknown.contains("unknown refiner kind `segment_maen`; registered kinds: segment_mean"), "{unknown}");
    let bad = error("[refiner]\nkind = \"segment_mean\"\nscales = [1.0, 0.0]\n");
    assert!(bad.contains("r.toml") && bad.contains("`refiner.scales[1]`: must be positive"), "{bad}");
}

#[test]
fn config_errors_name_the_key() {
    let base = std::fs::read_to_string(repo_file("configs/wvn-slic.toml")).unwrap();
    let error = |edit: &dyn Fn(&str) -> String| {
        PipelineConfig::from_toml(&edit(&base), "x.toml").and_then(|c| c.build().map(|_| ())).unwrap_err().to_string()
    };
    assert!(error(&|t| t.replace("lab_texture", "lab_textur")).contains(
        "x.toml: `extractor.kind`: unknown extractor kind `lab_textur`; registered kinds: hed, lab_texture, onnx"
    ));
    assert!(
        error(&|t| t.replace("[annotator]\nkind = \"slic\"", "[annotator]")).contains("`annotator`: missing `kind`")
    );
    assert!(
        error(&|t| t.replace("learning_rate = 1e-3", "learning_rate = -0.1"))
            .contains("`learner.learning_rate`: must be a positive number")
    );
    assert!(error(&|t| t.replace("d_max_m = 5.0", "d_max_m = 0.0")).contains("`online.d_max_m`"));
    assert!(error(&|t| t.replace("seed = 0", "sede = 0")).contains("unknown field `sede`"));
    assert!(error(&|t| t.replace("[memory]", "[memory")).contains("x.toml"));
}

/// `nearest_nodes` (issue 29): each image takes the threshold its nearest memory nodes'
/// own labels give, so two scenes on different score scales are both split right.
mod scene_decision {
    use std::path::Path;

    use imost::core::decision::{DecisionConfig, ThresholdRule};
    use imost::core::metrics::DECISION_THRESHOLD;
    use imost::core::{
        FeatureMap, ImageNode, Label, Learner, Mask, Memory, NodeStats, PixelSamples, Pose, Result, ScoreMap,
        TrainReport,
    };
    use imost::decision::SceneDecision;
    use imost::memories::Fifo;
    use rand::RngCore;

    /// Scores a pixel by its first channel; the second says which scene it is in.
    struct FirstChannel;

    impl Learner for FirstChannel {
        fn train_step(&mut self, _: &[&ImageNode], _: &mut dyn RngCore) -> Result<TrainReport> {
            Ok(TrainReport { loss: 0.0, terms: vec![], node_losses: vec![] })
        }
        fn predict(&self, f: &FeatureMap) -> Result<ScoreMap> {
            ScoreMap::new(f.width(), f.height(), f.channel(0).to_vec())
        }
        fn reconstruction_error(&self, f: &FeatureMap) -> Result<ScoreMap> {
            ScoreMap::new(f.width(), f.height(), vec![0.0; f.pixel_count()])
        }
        fn save(&self, _: &Path) -> Result<()> {
            Ok(())
        }
        fn load(&mut self, _: &Path) -> Result<()> {
            Ok(())
        }
    }

    /// Four pixels of a scene at `marker`: two traversable at `ground`, two not at `other`.
    fn scene(ground: f32, other: f32, marker: f32) -> (FeatureMap, Mask) {
        let features = FeatureMap::new(2, 1, 4, vec![ground, ground, other, other, marker, marker, marker, marker]);
        let labels = vec![Label::Traversable, Label::Traversable, Label::NotTraversable, Label::NotTraversable];
        (features.unwrap(), Mask::new(4, 1, labels).unwrap())
    }

    fn node(id: u64, (features, mask): &(FeatureMap, Mask)) -> ImageNode {
        let mut rows = Vec::new();
        for pixel in 0..features.pixel_count() {
            rows.extend([features.channel(0)[pixel], features.channel(1)[pixel]]);
        }
        ImageNode {
            id,
            scene: String::new(),
            world_from_base: Pose::identity(),
            travel_m: 0.0,
            stats: NodeStats::of_traversable(features, mask).unwrap(),
            samples: PixelSamples::new(2, rows, mask.labels().to_vec()).unwrap(),
        }
    }

    #[test]
    fn each_scene_gets_the_threshold_its_own_labels_give() {
        // A dim scene (ground 0.3, the rest 0.1) and a bright one (ground 0.9, the rest
        // 0.6): 0.5 fails both, one threshold per scene serves each.
        let (dim, bright) = (scene(0.3, 0.1, 0.0), scene(0.9, 0.6, 10.0));
        let mut memory = Fifo::new(8);
        for id in 0..4 {
            memory.insert(node(id, if id % 2 == 0 { &dim } else { &bright }));
        }
        let config = DecisionConfig {
            threshold: ThresholdRule::NearestNodes,
            neighbours: 2,
            lowest: 0.05,
            highest: 0.95,
            ..DecisionConfig::default()
        };
        let mut rng = imost::core::init::rng_for(0, "test");
        let decision =
            SceneDecision::calibrate(&config, &memory, &FirstChannel, None, false, false, &mut rng).unwrap().unwrap();
        for (features, mask) in [&dim, &bright] {
            let plain = FirstChannel.predict(features).unwrap();
            let (decided, gated) = decision.decide(features, plain, None).unwrap();
            assert!(gated.is_none());
            let called: Vec<bool> = decided.values().iter().map(|&v| v >= DECISION_THRESHOLD).collect();
            let truth: Vec<bool> = mask.labels().iter().map(|&l| l == Label::Traversable).collect();
            assert_eq!(called, truth, "scores {:?}", decided.values());
        }
        let fixed = DecisionConfig::default();
        assert!(
            SceneDecision::calibrate(&fixed, &memory, &FirstChannel, None, false, false, &mut rng).unwrap().is_none()
        );
        // A ground context needs the decision's draw even at the fixed 0.5.
        let with_context = SceneDecision::calibrate(&fixed, &memory, &FirstChannel, None, false, true, &mut rng);
        assert!(with_context.unwrap().is_some_and(|d| d.context().is_some()));
    }
}

/// The ground context (ledger 038): the learner takes the extractor's channels twice, a
/// run goes through and predicts otherwise than without it, and prediction from weights,
/// which keeps no memory to read the context from, refuses it by name.
#[test]
fn a_ground_context_widens_the_learner_and_moves_the_prediction() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let shipped = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let text = shipped.replace("steps_per_frame = 2", "steps_per_frame = 2\nground_context = true");
    assert_ne!(text, shipped);
    let config = PipelineConfig::from_toml(&text, "ground-context.toml").unwrap();
    let components = config.build().unwrap();
    let channels = components.extractor.channels();
    let zeros = |c| imost::core::FeatureMap::zeros(c, 2, 3);
    assert!(components.learner.predict(&zeros(2 * channels)).is_ok());
    assert!(components.learner.predict(&zeros(channels)).is_err(), "the learner reads the context too");
    let with = run(&config, &walk, &RunOptions::quiet(dir.path().join("with"))).unwrap().without_timing();
    let plain = PipelineConfig::from_toml(&shipped, "imost-embedded.toml").unwrap();
    let without = run(&plain, &walk, &RunOptions::quiet(dir.path().join("without"))).unwrap().without_timing();
    assert_eq!(with.memory.nodes, without.memory.nodes, "the memory clusters the same statistics");
    assert_ne!(with.overall.iou, without.overall.iou, "the context moved the prediction");
    assert!(with.overall.miou.is_some_and(|m| (0.0..=1.0).contains(&m)));
    let weights = dir.path().join("with/learner.safetensors");
    let message = imost::pipeline::LivePredictor::load(&config, &weights).unwrap_err().to_string();
    assert!(message.contains("online.ground_context"), "{message}");
}
