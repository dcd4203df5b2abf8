//! Prediction without learning (`LivePredictor`, `imost predict`): a finished run's
//! weights and calibration predict a picture exactly as the run's own evaluation did,
//! at whatever size the picture has, and a mismatched or incomplete run is refused.

use std::path::Path;

use imost::core::config::PipelineConfig;
use imost::core::walk::Walk;
use imost::pipeline::{LivePredictor, RunOptions, run};

use crate::common::{repo_file, tiny_walk};

/// The shipped default (gated by confidence, Otsu's threshold per image, the refiner).
fn default_config(edit: impl Fn(String) -> String) -> PipelineConfig {
    let text = edit(std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap());
    PipelineConfig::from_toml(&text, "imost-embedded.toml").unwrap()
}

fn mean(values: &[f32]) -> f64 {
    values.iter().map(|v| f64::from(*v)).sum::<f64>() / values.len() as f64
}

#[test]
fn a_run_s_weights_predict_a_picture_as_the_run_did_at_any_size_and_bad_runs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let walk_dir = tiny_walk(dir.path());
    let walk = Walk::open(&walk_dir).unwrap();
    let image = walk.load_image(walk.test_frames().next().unwrap()).unwrap();
    let picture = dir.path().join("picture.png");
    image.save(&picture).unwrap();
    let config = default_config(|t| t);
    let out = dir.path().join("run");
    let options = RunOptions { look_at: vec![picture.clone()], ..RunOptions::quiet(&out) };
    let report = run(&config, &walk, &options).unwrap();
    let seen = &report.look_at[0];

    let weights = out.join("learner.safetensors");
    let predictor = LivePredictor::load(&config, &weights).unwrap();
    let prediction = predictor.predict(&image).unwrap();
    let values = prediction.traversability.values();
    assert!((mean(values) - seen.mean_traversability).abs() < 1e-12, "{} vs {seen:?}", mean(values));
    let called = values.iter().filter(|v| **v >= 0.5).count() as f64 / values.len() as f64;
    assert_eq!(called, seen.called_traversable);
    let confidence = prediction.confidence.as_ref().expect("the default gates by confidence");
    assert!((mean(confidence.values()) - seen.mean_confidence.unwrap()).abs() < 1e-12);
    assert!(prediction.seconds.extract > 0.0 && prediction.seconds.predict > 0.0);

    // Any size in, the same size out.
    let large =
        imost::core::image::imageops::resize(&image, 200, 130, imost::core::image::imageops::FilterType::Triangle);
    let prediction = predictor.predict(&large).unwrap();
    let map = &prediction.traversability;
    assert_eq!((map.width(), map.height()), (200, 130));
    assert!(map.values().iter().all(|v| (0.0..=1.0).contains(v)));

    // Another variant's weights, a nodes threshold, a run folder without its state.
    let renamed = default_config(|t| t.replace("name = \"imost-embedded\"", "name = \"other\""));
    let message = LivePredictor::load(&renamed, &weights).unwrap_err().to_string();
    assert!(message.contains("belongs to the variant `imost-embedded`, not `other`"), "{message}");
    let nodes = default_config(|t| t.replace("threshold = \"otsu\"", "threshold = \"nearest_nodes\""));
    let message = LivePredictor::load(&nodes, &weights).unwrap_err().to_string();
    assert!(message.contains("decision.threshold") && message.contains("needs the memory"), "{message}");
    let shares = default_config(|t| t.replace("threshold = \"otsu\"", "threshold = \"levels_by_share\""));
    assert!(LivePredictor::load(&shares, &weights).unwrap_err().to_string().contains("needs the memory"));
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(&weights, bare.join("learner.safetensors")).unwrap();
    let message = LivePredictor::load(&config, &bare.join("learner.safetensors")).unwrap_err().to_string();
    assert!(message.contains("predictor.json"), "{message}");

    // The command: a table row per image and an overlay each; a broken image is refused
    // before anything is predicted.
    let drawn = dir.path().join("drawn");
    let large_path = dir.path().join("large.png");
    large.save(&large_path).unwrap();
    let args = |images: &[&Path]| {
        let mut args = vec![
            "predict".to_owned(),
            repo_file("configs/imost-embedded.toml").display().to_string(),
            "--weights".to_owned(),
            weights.display().to_string(),
            "--out".to_owned(),
            drawn.display().to_string(),
        ];
        args.extend(images.iter().map(|p| p.display().to_string()));
        args
    };
    let output =
        std::process::Command::new(env!("CARGO_BIN_EXE_imost")).args(args(&[&picture, &large_path])).output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(
        stdout.contains("| 80×60 |") && stdout.contains("| 200×130 |") && stdout.contains("median total"),
        "{stdout}"
    );
    assert!(drawn.join("picture.png").is_file() && drawn.join("large.png").is_file());
    // The scores themselves, to 1/65535, beside each overlay; the confidence too, since
    // the shipped config gates.
    let written = imost::core::image::open(drawn.join("large-traversability.png")).unwrap().to_luma16();
    assert_eq!(written.dimensions(), (200, 130));
    for (level, score) in written.pixels().zip(map.values()) {
        assert_eq!(level.0[0], (score * 65535.0).round() as u16);
    }
    assert!(drawn.join("large-confidence.png").is_file() && drawn.join("picture-confidence.png").is_file());
    let broken = dir.path().join("broken.png");
    std::fs::write(&broken, b"not a png").unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_imost")).args(args(&[&broken])).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("broken.png"), "{stderr}");
}
