//! `imost ablate` through the library: the plan, identical numbers whatever the
//! parallelism, resuming without redoing runs, the files it writes, and its errors.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use imost::ablation::{
    AblationConfig, AblationOptions, Selection, Unfinished, ablate, ablate_part, merge, plan, plan_of,
};
use imost::report::RunReport;

use crate::common::{family_ablation, fast_variant, first_difference, repo_file, results_without_timings};

/// A small walk (2 train frames and 2 test frames per scene at 64×48), a fast variant
/// (FIFO + WVN's MLP on footprint labels) and an ablation over it with two seeds and a
/// one-point sweep: four runs, each looking at one unlabelled picture.
fn setup(dir: &Path) -> PathBuf {
    let walk = dir.join("walk");
    imost::sim::builtin_walk("five-scenes").unwrap().scaled(64, 48, 0.02).render(&walk, None).unwrap();
    fast_variant(dir);
    image::RgbImage::from_pixel(90, 60, image::Rgb([90, 140, 60])).save(dir.join("picture.png")).unwrap();
    let ablation = dir.join("ablation.toml");
    std::fs::write(
        &ablation,
        "name = \"small\"\nseeds = [0, 1]\nlook_at = [\"picture.png\"]\n[walk]\npath = \"walk\"\n[[variant]]\nconfig = \"fast.toml\"\n\
         [[sweep]]\nvariant = \"wvn-fifo\"\nkey = \"memory.capacity\"\nvalues = [3]\n",
    )
    .unwrap();
    ablation
}

fn options(out: &Path, jobs: usize) -> AblationOptions {
    AblationOptions { out: out.to_owned(), jobs, full: false, quiet: true, look_at: Vec::new(), textures: None }
}

/// A run's numbers without its timing.
fn numbers(report: RunReport) -> RunReport {
    report.without_timing()
}

#[test]
fn the_plan_expands_variants_sweeps_and_seeds_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let ablation = setup(dir.path());
    let config = AblationConfig::from_file(&ablation).unwrap();
    let runs = plan(&config, dir.path(), &dir.path().join("out")).unwrap();
    let labels: Vec<(String, u64)> = runs.iter().map(|r| (r.point.clone(), r.seed)).collect();
    let expected = [("base", 0), ("base", 1), ("memory.capacity=3", 0), ("memory.capacity=3", 1)];
    assert_eq!(labels, expected.map(|(p, s)| (p.to_owned(), s)));
    assert!(runs[2].config_text.contains("capacity = 3") && runs[2].config_text.contains("seed = 0"));
    assert!(runs[0].config_text.contains("capacity = 150") && runs[1].config_text.contains("seed = 1"));
    assert_eq!(runs[3].sweep, Some(("memory.capacity".to_owned(), 3.0)));
    assert!(runs[3].dir.ends_with("runs/wvn-fifo/memory.capacity=3/seed-1"));

    // A sweep value equal to the base config is the base run itself: one folder.
    std::fs::write(&ablation, std::fs::read_to_string(&ablation).unwrap().replace("values = [3]", "values = [3, 150]"))
        .unwrap();
    let config = AblationConfig::from_file(&ablation).unwrap();
    let runs = plan(&config, dir.path(), &dir.path().join("out")).unwrap();
    assert_eq!(runs.len(), 6);
    assert_eq!((runs[4].point.as_str(), &runs[4].dir), ("memory.capacity=150", &runs[0].dir));
}

#[test]
fn numbers_do_not_depend_on_parallelism_and_finished_runs_are_not_redone() {
    let dir = tempfile::tempdir().unwrap();
    let ablation = setup(dir.path());
    let parallel = ablate(&ablation, &options(&dir.path().join("two"), 2)).unwrap();
    assert_eq!((parallel.runs.len(), parallel.ran()), (4, 4));
    assert!(
        parallel.runs.iter().all(|r| r.report.look_at.len() == 1 && r.plan.dir.join("look-at/picture.png").is_file())
    );

    // Again into the same folder: nothing is run, the numbers are the same.
    let resumed = ablate(&ablation, &options(&dir.path().join("two"), 2)).unwrap();
    assert_eq!(resumed.ran(), 0);
    assert_eq!(resumed.summary, parallel.summary);

    // One run at a time into a fresh folder: every number but the timing is identical.
    let serial = ablate(&ablation, &options(&dir.path().join("one"), 1)).unwrap();
    assert_eq!(serial.ran(), 4);
    for (a, b) in parallel.runs.iter().zip(&serial.runs) {
        assert_eq!(numbers(a.report.clone()), numbers(b.report.clone()), "{} {}", a.plan.point, a.plan.seed);
    }
    // Two seeds give a mean and a spread; the continual columns are filled.
    let base = &parallel.summary.rows[0];
    assert_eq!(base.seeds, vec![0, 1]);
    let iou = base.metric("iou").unwrap();
    assert_eq!(iou.n, 2);
    let seeds: Vec<f64> = parallel.runs[..2].iter().map(|r| r.report.overall.iou.unwrap()).collect();
    assert!((iou.mean - (seeds[0] + seeds[1]) / 2.0).abs() < 1e-12);
    assert!((iou.std - (seeds[0] - seeds[1]).abs() / 2f64.sqrt()).abs() < 1e-12);
    assert!(base.metric("forgetting_iou").is_some() && base.iou_matrix.len() == 5);

    // The files a paper needs.
    let out = dir.path().join("two");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| wvn-fifo |") && report.contains("## Sweep of `memory.capacity`"), "{report}");
    assert!(report.contains("| after \\ on | park | brick_road | indoor | street | gravel_road |"), "{report}");
    // Annotation per scene: the base variant; a memory sweep point leaves the masks as they are.
    let annotation = report.split("## Annotation IoU per scene").nth(1).expect("an annotation section");
    let annotation = annotation.split("\n## ").next().unwrap_or_default();
    assert!(annotation.contains("\n| wvn-fifo |"), "{annotation}");
    assert!(!annotation.contains("memory.capacity"), "{annotation}");
    let runs_csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert_eq!(runs_csv.lines().count(), 1 + 4);
    assert!(runs_csv.starts_with(
        "variant,point,seed,walk,auroc,beta,f1,precision,recall,iou,recall_not_traversable,iou_not_traversable,miou,ece,gated_iou"
    ));
    // Both classes: every run's mIoU is the mean of its two class IoUs.
    let header: Vec<&str> = runs_csv.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|c| *c == name).unwrap();
    for line in runs_csv.lines().skip(1) {
        let value = |name: &str| -> f64 { line.split(',').nth(column(name)).unwrap().parse().unwrap() };
        let mean = (value("iou") + value("iou_not_traversable")) / 2.0;
        assert!((value("miou") - mean).abs() < 1e-9, "{line}");
    }
    // The floors of the walk, from its test pixels: calling everything traversable
    // scores the traversable share as IoU and half of it as mIoU; nothing, 0 and the rest.
    let floors = report.split("## Floors").nth(1).expect("a floors section");
    let row = floors.lines().skip_while(|l| !l.starts_with("|---")).nth(1).unwrap_or_else(|| panic!("{floors}"));
    let cells: Vec<f64> = row.split('|').skip(2).filter_map(|c| c.trim().parse().ok()).collect();
    let [all_iou, _, all_miou, none_iou, none_miou] = cells[..] else { panic!("{row}") };
    assert!((all_miou - all_iou / 2.0).abs() < 1e-4 && none_iou == 0.0, "{row}");
    assert!((none_miou - (1.0 - all_iou) / 2.0).abs() < 1e-4, "{row}");
    assert!(report.contains("A default moves only when its `miou` gain"), "{report}");
    // Every run reports its calibration error.
    let ece_column = runs_csv.lines().next().unwrap().split(',').position(|c| c == "ece").unwrap();
    for line in runs_csv.lines().skip(1) {
        let ece: f64 = line.split(',').nth(ece_column).unwrap().parse().unwrap_or_else(|e| panic!("{line}: {e}"));
        assert!((0.0..=1.0).contains(&ece), "{line}");
    }
    let summary_csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(summary_csv.lines().count(), 1 + 2);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["runs"].as_array().map(Vec::len), Some(4));
    for plot in [
        "plots/sweep-memory.capacity.png",
        "plots/iou-over-time.png",
        "plots/matrix-wvn-fifo.png",
        "plots/reliability.png",
        "overlays.png",
    ] {
        let image = image::open(out.join(plot)).unwrap_or_else(|e| panic!("{plot}: {e}"));
        assert!(image.width() > 100 && image.height() > 20, "{plot}");
    }
    // The picture looked at, per variant: image | prediction | confidence at half size.
    let look_at = image::open(out.join("look-at.png")).unwrap();
    assert!([2 * 64 / 2, 3 * 64 / 2].contains(&look_at.width()), "{}", look_at.width());
}

#[test]
fn bad_ablations_are_refused_before_any_run_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let ablation = setup(dir.path());
    let text = std::fs::read_to_string(&ablation).unwrap();
    let refused = |edit: &dyn Fn(&str) -> String| {
        std::fs::write(&ablation, edit(&text)).unwrap();
        let out = dir.path().join("refused");
        let message = ablate(&ablation, &options(&out, 1)).unwrap_err().to_string();
        assert!(!out.join("runs").exists(), "{message}: a run started");
        message
    };
    let message = refused(&|t| t.replace("memory.capacity", "memory.capacitty"));
    assert!(message.contains("`memory.capacitty`") && message.contains("unknown field"), "{message}");
    let message = refused(&|t| t.replace("values = [3]", "values = [0]"));
    assert!(message.contains("`memory.capacity`: must be at least 1"), "{message}");
    let message = refused(&|t| t.replace("variant = \"wvn-fifo\"", "variant = \"wvn-fifa\""));
    assert!(message.contains("`wvn-fifa`") && message.contains("variants: wvn-fifo"), "{message}");
    let message = refused(&|t| t.replace("seeds = [0, 1]", "seeds = []"));
    assert!(message.contains("ablation.toml") && message.contains("`seeds`"), "{message}");
    let message = refused(&|t| t.replace("name = ", "nmae = "));
    assert!(message.contains("ablation.toml") && message.contains("nmae"), "{message}");
    let message = refused(&|t| t.replace("path = \"walk\"", "family = \"train\""));
    assert!(message.contains("`walk.family`") && message.contains("families: validation, test"), "{message}");
    let message = refused(&|t| t.replace("path = \"walk\"", "path = \"walk\"\nfamily = \"test\""));
    assert!(message.contains("exactly one of `builtin`, `path` and `family`"), "{message}");
    let message = refused(&|t| format!("reference = \"imost\"\n{t}"));
    assert!(message.contains("`reference` names the variant `imost`"), "{message}");
    let message = refused(&|t| t.replace("path = \"walk\"", "path = \"walk\"\nsensor_seeds = [1]"));
    assert!(message.contains("`walk.sensor_seeds`") && message.contains("a walk folder is not rendered"), "{message}");
    let message = refused(&|t| t.replace("path = \"walk\"", "builtin = \"five-scenes\"\nsensor_seeds = [0, 2, 2]"));
    assert!(message.contains("`walk.sensor_seeds`") && message.contains("2 is given twice"), "{message}");
    let message = refused(&|t| t.replace("path = \"walk\"", "builtin = \"five-scenes\"\nsensor_seeds = []"));
    assert!(message.contains("`walk.sensor_seeds`") && message.contains("at least one"), "{message}");
    let message =
        refused(&|t| t.replace("config = \"fast.toml\"", "config = \"fast.toml\"\nset = { \"memory.capacitty\" = 3 }"));
    assert!(message.contains("`memory.capacitty`") && message.contains("unknown field"), "{message}");
    let message = refused(&|t| {
        t.replace("config = \"fast.toml\"", "config = \"fast.toml\"\nset = { \"memory.capacity.x\" = 3 }")
    });
    assert!(message.contains("`memory.capacity.x`") && message.contains("`capacity` is not a table"), "{message}");
    let message = refused(&|t| t.replace("config = \"fast.toml\"", "config = \"fast.toml\"\nset = { seed = 7 }"));
    assert!(message.contains("`seed` comes from the ablation's `seeds`"), "{message}");
}

/// A variant's `set` changes keys of its config as a sweep does, in either TOML spelling:
/// the shipped config with `set` resolves to the very config a candidate file that spells
/// the same change out does, so the candidate's committed runs are reused.
#[test]
fn a_variant_s_set_resolves_to_the_config_its_keys_spell_out() {
    let dir = tempfile::tempdir().unwrap();
    let resolved = |variant: &str| -> Vec<String> {
        let ablation = dir.path().join("set.toml");
        std::fs::write(
            &ablation,
            format!("name = \"set\"\nseeds = [0, 1]\n[walk]\nbuiltin = \"five-scenes\"\n[[variant]]\n{variant}\n"),
        )
        .unwrap();
        let config = AblationConfig::from_file(&ablation).unwrap();
        let runs = plan(&config, &repo_file("ablations"), &dir.path().join("out")).unwrap();
        assert!(runs.iter().all(|r| r.variant == "annotate-320"), "{variant}");
        runs.into_iter().map(|r| r.config_text).collect()
    };
    let shipped = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    assert!(shipped.contains("\n[resolution]\n"), "the test edits the shipped [resolution] table");
    let spelled_out = shipped
        .replace("name = \"imost-embedded\"", "name = \"annotate-320\"")
        .replace("\n[resolution]\n", "\n[resolution]\nannotate_width = 320\n");
    std::fs::write(dir.path().join("annotate-320.toml"), spelled_out).unwrap();
    let candidate = resolved(&format!("config = {:?}", dir.path().join("annotate-320.toml")));
    let quoted = resolved(
        "config = \"../configs/imost-embedded.toml\"\nset = { name = \"annotate-320\", \"resolution.annotate_width\" = 320 }",
    );
    let nested = resolved(
        "config = \"../configs/imost-embedded.toml\"\n[variant.set]\nname = \"annotate-320\"\nresolution = { annotate_width = 320 }",
    );
    assert_eq!(quoted, candidate);
    assert_eq!(nested, candidate);
    // Merged key by key: the rest of the shipped config's tables, its own [resolution]'s
    // keys among them, is kept.
    assert!(candidate[1].contains("annotate_width = 320") && candidate[1].contains("seed = 1"));
    assert!(candidate[0].contains("working_width = 640") && candidate[0].contains("downscale = \"nearest\""));
    assert!(candidate[0].contains("grow_distance = 0.1") && candidate[0].contains("d_max_m = 5.0"));
}

/// `[walk] sensor_seeds` repeats every run on other draws of a built-in walk's sensor
/// noise, each a walk of its own: rendered once into `walks/<walk>+sensor-<seed>`, the
/// same poses and masks as the walk's own render, other pixels, and the report's
/// interval over walks spans the draws.
#[test]
fn sensor_seeds_repeat_the_runs_on_other_draws_of_the_noise() {
    let dir = tempfile::tempdir().unwrap();
    setup(dir.path());
    let ablation = dir.path().join("sensor.toml");
    std::fs::write(
        &ablation,
        "name = \"sensor\"\nseeds = [0]\n[walk]\nbuiltin = \"five-scenes\"\nwidth = 48\nheight = 36\n\
         frames_scale = 0.03\nsensor_seeds = [0, 2]\n[[variant]]\nconfig = \"fast.toml\"\n",
    )
    .unwrap();
    let config = AblationConfig::from_file(&ablation).unwrap();
    assert_eq!(config.walk_names(), ["five-scenes", "five-scenes+sensor-2"]);
    let out = dir.path().join("out");
    let outcome = ablate(&ablation, &options(&out, 2)).unwrap();
    assert_eq!(outcome.runs.len(), 2);
    let walks: Vec<imost::core::walk::Walk> = ["five-scenes", "five-scenes+sensor-2"]
        .iter()
        .map(|name| imost::core::walk::Walk::open(&out.join("walks").join(name)).unwrap())
        .collect();
    assert_eq!(walks[1].meta.name, "five-scenes+sensor-2");
    let mut images_differ = false;
    for (own, other) in walks[0].frames.iter().zip(&walks[1].frames) {
        assert_eq!(own.world_from_base, other.world_from_base);
        assert_eq!(walks[0].load_mask(own).unwrap(), walks[1].load_mask(other).unwrap());
        images_differ |= walks[0].load_image(own).unwrap() != walks[1].load_image(other).unwrap();
    }
    assert!(images_differ, "the second draw rendered the same pixels");
    let row = outcome.summary.rows.iter().find(|r| r.variant == "wvn-fifo").unwrap();
    assert_eq!(outcome.summary.walks, ["five-scenes", "five-scenes+sensor-2"]);
    assert_eq!(row.over_walks("average_final_iou").unwrap().n, 2);
    // Asked again, nothing is rendered or run anew.
    let again = ablate(&ablation, &options(&out, 1)).unwrap();
    assert!(again.runs.iter().all(|r| r.reused));
}

#[test]
fn a_family_ablation_reports_intervals_over_walks_and_paired_tests() {
    let dir = tempfile::tempdir().unwrap();
    setup(dir.path());
    std::fs::write(
        dir.path().join("small-memory.toml"),
        std::fs::read_to_string(dir.path().join("fast.toml"))
            .unwrap()
            .replace("name = \"wvn-fifo\"", "name = \"wvn-fifo-3\"")
            .replace("capacity = 150", "capacity = 3"),
    )
    .unwrap();
    let ablation = family_ablation(dir.path(), "[[variant]]\nconfig = \"small-memory.toml\"\n");
    let out = dir.path().join("out");
    let outcome = ablate(&ablation, &options(&out, 2)).unwrap();
    // 2 variants × 2 seeds × 2 walks, each walk rendered once into walks/.
    assert_eq!(outcome.runs.len(), 8);
    for walk in ["validation-1", "validation-2"] {
        assert!(out.join("walks").join(walk).join("walk.toml").is_file(), "{walk}");
        assert!(out.join("runs").join(walk).join("wvn-fifo-3/base/seed-1/metrics.json").is_file(), "{walk}");
    }
    let summary = &outcome.summary;
    assert_eq!(summary.walks, ["validation-1", "validation-2"]);
    assert_eq!(summary.reference.as_deref(), Some("wvn-fifo"));
    let row = summary.rows.iter().find(|r| r.variant == "wvn-fifo").unwrap();
    // The interval over walks is of the two walks' means over seeds.
    let per_walk: Vec<f64> = ["validation-1", "validation-2"]
        .iter()
        .map(|w| {
            let values: Vec<f64> = outcome
                .runs
                .iter()
                .filter(|r| r.plan.variant == "wvn-fifo" && r.plan.walk_name == *w)
                .map(|r| r.report.continual.as_ref().unwrap().average_final_iou.unwrap())
                .collect();
            values.iter().sum::<f64>() / values.len() as f64
        })
        .collect();
    let interval = row.over_walks("average_final_iou").unwrap();
    assert_eq!(interval.n, 2);
    assert!((interval.mean - (per_walk[0] + per_walk[1]) / 2.0).abs() < 1e-12);
    assert!(interval.low <= interval.mean && interval.high >= interval.mean);
    assert_eq!(row.worst_walk().unwrap().1, per_walk[0].min(per_walk[1]));
    // The other variant against the reference, over its 4 matched runs.
    let paired = summary.paired.iter().find(|c| c.metric == "average_final_iou").unwrap();
    assert_eq!((paired.variant.as_str(), paired.pairs, paired.walks), ("wvn-fifo-3", 4, 2));
    assert!(paired.bootstrap_low <= paired.mean_difference && paired.mean_difference <= paired.bootstrap_high);
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## Over walks",
        "## Paired comparisons with `wvn-fifo`",
        "## Targets",
        "| wvn-fifo-3 | wvn-fifo | average_final_iou | 4 |",
    ] {
        assert!(report.contains(section), "{section}: {report}");
    }
    let runs_csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert!(runs_csv.lines().any(|l| l.starts_with("wvn-fifo,base,0,validation-2,")), "{runs_csv}");
}

#[test]
fn every_shipped_ablation_file_plans() {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(repo_file("ablations")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue; // a folder of variant configs an ablation may name
        }
        let config = AblationConfig::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let runs = plan(&config, &repo_file("ablations"), dir.path()).unwrap();
        assert!(!runs.is_empty(), "{}", path.display());
    }
    // The benchmark: 7 variants, 2 ceilings and WVN with Otsu's threshold × 2 seeds × 5 test
    // walks, compared with imost-embedded.
    let benchmark = AblationConfig::from_file(&repo_file("ablations/benchmark.toml")).unwrap();
    assert_eq!(benchmark.walk_names(), ["test-0", "test-1", "test-2", "test-3", "test-4"]);
    assert_eq!(plan(&benchmark, &repo_file("ablations"), dir.path()).unwrap().len(), 100);
    assert_eq!(benchmark.reference.as_deref(), Some("imost-embedded"));
}

/// The fetched texture folder `cargo xtask fetch-textures` writes; the test fails naming
/// that command when it is missing.
fn fetched_textures() -> PathBuf {
    let dir = repo_file("textures-fetched/etr");
    imost::sim::family::check_fetched_textures(&dir).unwrap_or_else(|e| panic!("{e}"));
    dir
}

#[test]
#[ignore = "needs `cargo xtask fetch-textures`"]
fn a_family_ablation_on_the_fetched_set_renders_its_walks_of_it_and_keeps_the_sets_apart() {
    let textures = fetched_textures();
    let dir = tempfile::tempdir().unwrap();
    setup(dir.path());
    let ablation = dir.path().join("family.toml");
    std::fs::write(
        &ablation,
        "name = \"fetched\"\nseeds = [0]\n[walk]\nfamily = \"test\"\nfamily_seeds = [0]\nwidth = 48\n\
         height = 36\nframes_scale = 0.03\n[[variant]]\nconfig = \"fast.toml\"\n",
    )
    .unwrap();
    let (fetched_out, builtin_out) = (dir.path().join("fetched"), dir.path().join("builtin"));
    let fetched =
        ablate(&ablation, &AblationOptions { textures: Some(textures.clone()), ..options(&fetched_out, 1) }).unwrap();
    let builtin = ablate(&ablation, &options(&builtin_out, 1)).unwrap();
    assert_eq!((fetched.summary.textures.as_str(), builtin.summary.textures.as_str()), ("fetched", "builtin"));
    let report = std::fs::read_to_string(fetched_out.join("report.md")).unwrap();
    assert!(report.contains("made of the fetched texture set"), "{report}");
    let stamp = std::fs::read_to_string(fetched_out.join("walks/test-0.stamp.toml")).unwrap();
    assert!(stamp.contains("textures = \"fetched\""), "{stamp}");

    // The same walk (frames, poses, camera), of other ground.
    let (a, b) = (fetched_out.join("walks/test-0"), builtin_out.join("walks/test-0"));
    for file in ["walk.toml", "frames.csv"] {
        assert_eq!(std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap(), "{file}");
    }
    let image = |walk: &Path| image::open(walk.join("images/000000.jpg")).unwrap().to_rgb8();
    let (ia, ib) = (image(&a), image(&b));
    let differing = ia.pixels().zip(ib.pixels()).filter(|(p, q)| p != q).count();
    assert!(differing * 4 > ia.pixels().len(), "only {differing} pixels differ");
    assert_ne!(fetched.runs[0].report.overall, builtin.runs[0].report.overall);

    // A folder of one set refuses the other, naming its stamp.
    let error = ablate(&ablation, &options(&fetched_out, 1)).unwrap_err().to_string();
    assert!(error.contains("rendered with other settings") && error.contains("test-0.stamp.toml"), "{error}");
}

#[test]
fn tasks_in_any_order_and_at_once_merge_into_the_local_ablation_s_numbers() {
    let dir = tempfile::tempdir().unwrap();
    fast_variant(dir.path());
    let ablation = family_ablation(dir.path(), "");
    let local = dir.path().join("local");
    ablate(&ablation, &options(&local, 2)).unwrap();

    let out = dir.path().join("tasks");
    let planned = plan_of(&ablation, &options(&out, 1)).unwrap();
    let names: Vec<(u64, &str)> = planned.iter().map(|r| (r.seed, r.walk_name.as_str())).collect();
    assert_eq!(names, [(0, "validation-1"), (0, "validation-2"), (1, "validation-1"), (1, "validation-2")]);
    assert_eq!(plan_of(&ablation, &options(&out, 1)).unwrap().len(), 4, "the plan is deterministic");
    // Two tasks of the same walk at once: it is rendered once, safely.
    std::thread::scope(|scope| {
        for task in [3, 1] {
            let (ablation, out) = (&ablation, &out);
            scope.spawn(move || ablate_part(ablation, &options(out, 1), Selection::Task(task)).unwrap());
        }
    });
    assert!(out.join("walks/validation-2/walk.toml").is_file());
    assert!(!out.join("walks/validation-1").exists(), "a walk no task needed was rendered");
    let leftovers: Vec<_> = std::fs::read_dir(out.join("walks"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("rendering"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let message = ablate_part(&ablation, &options(&out, 1), Selection::Task(4)).unwrap_err().to_string();
    assert!(message.contains("--task 4") && message.contains("4 runs"), "{message}");

    // Run 0 started and died (its config, no metrics); run 2 never started.
    std::fs::create_dir_all(&planned[0].dir).unwrap();
    std::fs::write(planned[0].dir.join("config.toml"), &planned[0].config_text).unwrap();
    let partial = merge(&ablation, &options(&out, 1)).unwrap();
    let unfinished: Vec<(usize, Unfinished)> = partial.unfinished.iter().map(|(i, _, why)| (*i, *why)).collect();
    assert_eq!(unfinished, [(0, Unfinished::Failed), (2, Unfinished::Missing)]);
    assert_eq!(partial.outcome.runs.len(), 2);
    assert!(out.join("report.md").is_file());

    // The missing half as a shard, then the merge: the local ablation's numbers.
    let shard = ablate_part(&ablation, &options(&out, 1), Selection::Shard { index: 0, count: 2 }).unwrap();
    assert_eq!(
        shard.iter().map(|r| r.plan.dir.clone()).collect::<Vec<_>>(),
        [planned[0].dir.clone(), planned[2].dir.clone()]
    );
    let merged = merge(&ablation, &options(&out, 1)).unwrap();
    assert!(merged.unfinished.is_empty());
    let (tasks, local) = (results_without_timings(&out), results_without_timings(&local));
    assert_eq!(first_difference(&tasks, &local, ""), None);
}
