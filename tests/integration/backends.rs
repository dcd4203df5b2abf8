//! Learner backends chosen by `learner.backend` in TOML: the ones this build has run,
//! the others are refused with the cargo feature that adds them. CI runs this file
//! with `--features burn,tch,ort` as well as without; FastSAM runs where `ort` is linked.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use imost::core::config::PipelineConfig;
use imost::core::walk::Walk;
use imost::pipeline::{RunOptions, run};

/// configs/imost-footprint.toml (IDM + VAE) with `backend` replaced.
fn config_on(backend: &str, learner: &str) -> PipelineConfig {
    let config = if learner == "imost_vae" { "configs/imost-footprint.toml" } else { "configs/wvn.toml" };
    let path = crate::common::repo_file(config);
    let text =
        std::fs::read_to_string(&path).unwrap().replace("backend = \"native\"", &format!("backend = \"{backend}\""));
    assert!(text.contains(&format!("backend = \"{backend}\"")), "the shipped config names its backend");
    PipelineConfig::from_toml(&text, &path.display().to_string()).unwrap()
}

fn build_error(backend: &str) -> Option<String> {
    config_on(backend, "imost_vae").build().err().map(|e| e.to_string())
}

#[test]
fn an_unknown_backend_is_refused_naming_the_key_and_the_linked_ones() {
    // Backends are open (any crate may register one), so the name is checked when the
    // learner is built, against what this build links.
    let message = build_error("cuda").expect("no backend called cuda");
    assert!(message.contains("learner.backend") && message.contains("no backend `cuda`"), "{message}");
    assert!(message.contains("candle") && message.contains("native"), "{message}");
}

#[test]
fn backends_outside_this_build_name_their_feature() {
    for (backend, linked) in [("burn", cfg!(feature = "burn")), ("tch", cfg!(feature = "tch"))] {
        match build_error(backend) {
            Some(message) => {
                assert!(!linked, "{backend} is linked but failed: {message}");
                assert!(message.contains(&format!("built without the `{backend}` backend")), "{message}");
                assert!(message.contains(&format!("--features {backend}")), "{message}");
            }
            None => assert!(linked, "{backend} built although this build lacks it"),
        }
    }
}

/// Every linked backend runs both learners through the whole online loop, and the
/// numbers agree with candle's to the conformance suite's tolerance, the confidence
/// map's calibration included.
#[test]
fn every_linked_backend_runs_the_pipeline_like_candle() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&crate::common::tiny_walk(dir.path())).unwrap();
    for learner in ["wvn_mlp", "imost_vae"] {
        let reference =
            run(&config_on("candle", learner), &walk, &RunOptions::quiet(dir.path().join(format!("candle-{learner}"))))
                .unwrap();
        for backend in imost::learners::linked_backends().into_iter().filter(|b| b.as_str() != "candle") {
            let report = run(
                &config_on(backend.as_str(), learner),
                &walk,
                &RunOptions::quiet(dir.path().join(format!("{backend}-{learner}"))),
            )
            .unwrap();
            let (auroc_a, auroc_b) = (reference.overall.auroc.unwrap(), report.overall.auroc.unwrap());
            assert!((auroc_a - auroc_b).abs() < 0.01, "{learner} on {backend}: AUROC {auroc_b} vs candle {auroc_a}");
            assert_eq!(report.stream.learner_steps, reference.stream.learner_steps);
            // The confidence map's calibration is the reconstruction error's, so it too
            // must agree: μ and σ within 5 %, the mean confidences within 0.02.
            let (a, b) = (reference.confidence.as_ref().unwrap(), report.confidence.as_ref().unwrap());
            let (ca, cb) = (a.calibration.unwrap(), b.calibration.unwrap());
            // IDM draws by loss, so a backend's last digits may swap a calibration node.
            let pixels = (ca.pixels as f64, cb.pixels as f64);
            assert!((pixels.0 - pixels.1).abs() <= 0.1 * pixels.0, "{learner} on {backend}: {pixels:?} pixels");
            for (what, x, y) in [("μ", ca.mean, cb.mean), ("σ", ca.std, cb.std)] {
                assert!((x - y).abs() <= 0.05 * x.abs().max(1e-6), "{learner} on {backend}: {what} {y} vs candle {x}");
            }
            for (x, y) in
                [(a.mean_on_traversable, b.mean_on_traversable), (a.mean_on_not_traversable, b.mean_on_not_traversable)]
            {
                assert!(
                    (x.unwrap() - y.unwrap()).abs() < 0.02,
                    "{learner} on {backend}: confidence {y:?} vs candle {x:?}"
                );
            }
        }
    }
}

/// With the ort runtime linked, FastSAM (the tiny fixture model) annotates a whole run;
/// without it, the FastSAM config is refused naming the feature.
#[test]
fn fastsam_runs_the_pipeline_where_the_ort_runtime_is_linked() {
    let path = crate::common::repo_file("configs/imost.toml");
    let fixture = crate::common::repo_file("runtimes/ort/tests/fixtures/fastsam_tiny.onnx");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("\"models/FastSAM-x.onnx\"", &format!("{:?}", fixture.display().to_string()))
        .replace("image_size = 1024", "image_size = 64");
    let config = PipelineConfig::from_toml(&text, "imost.toml").unwrap();
    if !cfg!(feature = "ort") {
        let message = config.build().err().map(|e| e.to_string()).unwrap_or_default();
        assert!(message.contains("`annotator.runtime`") && message.contains("--features ort"), "{message}");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&crate::common::tiny_walk(dir.path())).unwrap();
    let report = run(&config, &walk, &RunOptions::quiet(dir.path().join("fastsam"))).unwrap();
    assert!(report.stream.learner_steps > 0, "FastSAM's masks fed the learner");
    assert!(report.overall.auroc.is_some());
}
