//! The learner conformance suite, run by every backend crate's tests: each learner
//! must learn a toy problem, be deterministic for a seed, round-trip its weights,
//! and refuse NaN input; and on every pair of backends the same config must give the
//! same initial parameters, the same loss curve over a fixed batch stream and the same
//! final predictions, within [`Tolerance`].
//!
//! The checks panic with a message naming the learner and backend, as test helpers do.

use imost_core::config::{BuildContext, LearnerConfig};
use imost_core::init::rng_for;
use imost_core::node::PixelSamples;
use imost_core::{FeatureMap, ImageNode, Learner, TrainReport};

use crate::testing::{probe_map, toy_node, two_pixel_map};
use crate::{BackendName, ImostVaeConfig, WvnMlpConfig};

/// How far two backends may drift apart. f32 sums in another order differ in the last
/// bits; Adam's division by √v̂ amplifies that a little over steps, so the loss curve
/// is compared relatively and predictions absolutely.
#[derive(Debug, Clone, Copy)]
pub struct Tolerance {
    /// |a − b| ≤ this × max(|a|, |b|, 1e-3) for each step's loss and loss term.
    pub loss_relative: f32,
    /// |a − b| ≤ this for each predicted probability and reconstruction error (relative
    /// above 1).
    pub prediction_absolute: f32,
}

impl Default for Tolerance {
    /// Measured differences between candle and burn are about 100× smaller (see the README).
    fn default() -> Self {
        Self { loss_relative: 1e-3, prediction_absolute: 1e-3 }
    }
}

/// Steps of the cross-backend comparison.
pub const COMPARE_STEPS: usize = 30;

/// Channels of the conformance data: wider than the toy's 2 so matrix products sum
/// over more terms, the way real features do.
pub const CHANNELS: usize = 8;

/// A learner of the suite: its config (which names its backend) and what to call it.
#[derive(Debug)]
pub struct Spec {
    pub name: String,
    pub config: Box<dyn LearnerConfig>,
}

impl Spec {
    fn new(kind: &str, backend: &BackendName, config: impl LearnerConfig + 'static) -> Self {
        Self { name: format!("{kind} on {backend}"), config: Box::new(config) }
    }
}

/// Both learners on `backend`, with a learning rate that learns the toy in a few hundred
/// steps.
pub fn specs(backend: &BackendName) -> Vec<Spec> {
    vec![
        Spec::new(
            "wvn_mlp",
            backend,
            WvnMlpConfig { backend: backend.clone(), learning_rate: 1e-2, ..Default::default() },
        ),
        Spec::new(
            "imost_vae",
            backend,
            ImostVaeConfig { backend: backend.clone(), learning_rate: 5e-3, ..Default::default() },
        ),
    ]
}

/// The learner of `spec` for `inputs` channels, built as a config file would build it.
fn build(spec: &Spec, inputs: usize, seed: u64) -> Box<dyn Learner> {
    let context = BuildContext { seed, feature_channels: inputs };
    spec.config.build(&context).unwrap_or_else(|e| panic!("{}: cannot build: {e}", spec.name))
}

/// Every single-backend check on both learners of `backend`.
pub fn check_backend(backend: BackendName) {
    for spec in specs(&backend) {
        learns_the_toy_problem(&spec);
        is_deterministic(&spec);
        weights_round_trip(&spec);
        checkpoint_round_trip(&spec);
        one_pass_gives_both_maps(&spec);
        refuses_bad_input(&spec);
    }
}

/// `predict_with_reconstruction` gives bit for bit the two maps of `predict` and
/// `reconstruction_error`.
pub fn one_pass_gives_both_maps(spec: &Spec) {
    let (_, trained) = train(spec, 3, 10);
    let probe = probe_map(CHANNELS, 8, 8, 5);
    let (scores, errors) = trained.predict_with_reconstruction(&probe).expect("one pass");
    let who = &spec.name;
    assert_eq!(scores.values(), trained.predict(&probe).expect("predict").values(), "{who}: traversability");
    let reconstruction = trained.reconstruction_error(&probe).expect("reconstruction");
    assert_eq!(errors.values(), reconstruction.values(), "{who}: reconstruction error");
}

/// Loss falls by half in 300 steps, traversable pixels score high and reconstruct better.
pub fn learns_the_toy_problem(spec: &Spec) {
    let nodes: Vec<ImageNode> = (0..4).map(|id| toy_node(id, 2)).collect();
    let batch: Vec<&ImageNode> = nodes.iter().collect();
    let mut model = build(spec, 2, 0);
    let mut rng = rng_for(0, "steps");
    let first = model.train_step(&batch, &mut rng).expect("step");
    let mut last = first.clone();
    for _ in 0..300 {
        last = model.train_step(&batch, &mut rng).expect("step");
    }
    let who = &spec.name;
    assert!(last.loss < 0.5 * first.loss, "{who}: loss {} → {}", first.loss, last.loss);
    let scores = model.predict(&two_pixel_map(2)).expect("predict");
    assert!(scores.values()[0] > 0.7 && scores.values()[1] < 0.3, "{who}: scores {:?}", scores.values());
    let reco = model.reconstruction_error(&two_pixel_map(2)).expect("reconstruction");
    assert!(reco.values()[0] < reco.values()[1], "{who}: traversable reconstructs better: {:?}", reco.values());
    let ids: Vec<u64> = last.node_losses.iter().map(|(id, _)| *id).collect();
    assert_eq!(ids, vec![0, 1, 2, 3], "{who}: every node with traversable rows gets a loss");
    assert!(last.node_losses.iter().all(|(_, l)| l.is_finite() && *l >= 0.0), "{who}: {:?}", last.node_losses);
}

/// The same seed and batch stream give bit-identical reports and predictions.
pub fn is_deterministic(spec: &Spec) {
    let run = || {
        let (reports, model) = train(spec, 5, 5);
        (reports, model.predict(&probe_map(CHANNELS, 3, 3, 1)).expect("predict"))
    };
    assert_eq!(run(), run(), "{}: two runs with one seed differ", spec.name);
}

/// save → load into a differently seeded model → identical predictions; a file of
/// another shape is refused and changes nothing.
pub fn weights_round_trip(spec: &Spec) {
    let who = &spec.name;
    let (_, trained) = train(spec, 1, 20);
    let dir = tempfile_dir();
    let path = dir.join("weights.safetensors");
    trained.save(&path).expect("save");
    let probe = probe_map(CHANNELS, 4, 4, 2);
    let mut fresh = build(spec, CHANNELS, 2);
    assert_ne!(fresh.predict(&probe).expect("predict"), trained.predict(&probe).expect("predict"), "{who}");
    fresh.load(&path).expect("load");
    assert_eq!(fresh.predict(&probe).expect("predict"), trained.predict(&probe).expect("predict"), "{who}");
    assert_eq!(
        fresh.reconstruction_error(&probe).expect("reco"),
        trained.reconstruction_error(&probe).expect("reco"),
        "{who}"
    );

    let mut wider = build(spec, CHANNELS + 1, 0);
    let wide_probe = probe_map(CHANNELS + 1, 1, 1, 0);
    let before = wider.predict(&wide_probe).expect("predict");
    let message = wider.load(&path).expect_err("another shape must be refused").to_string();
    assert!(message.contains("expected") && message.contains("found"), "{who}: {message}");
    assert_eq!(wider.predict(&wide_probe).expect("predict"), before, "{who}: a refused load changes nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A checkpoint after some steps, loaded into a differently seeded model, goes on bit
/// for bit as the uninterrupted model does (weights, Adam's moments and step count).
pub fn checkpoint_round_trip(spec: &Spec) {
    let who = &spec.name;
    let (_, mut trained) = train(spec, 1, 12);
    let dir = tempfile_dir();
    let path = dir.join("checkpoint.safetensors");
    let mut fresh = build(spec, CHANNELS, 2);
    trained.save_checkpoint(&path).expect("save a checkpoint");
    fresh.load_checkpoint(&path).expect("load the checkpoint");
    let nodes: Vec<ImageNode> = (0..6).map(|id| toy_node(id, CHANNELS)).collect();
    let batch: Vec<&ImageNode> = nodes.iter().take(3).collect();
    let (mut a, mut b) = (rng_for(9, "after"), rng_for(9, "after"));
    for step in 0..3 {
        let (x, y) =
            (trained.train_step(&batch, &mut a).expect("step"), fresh.train_step(&batch, &mut b).expect("step"));
        assert_eq!(x, y, "{who}: step {step} after the checkpoint differs from the uninterrupted model's");
    }
    let probe = probe_map(CHANNELS, 3, 3, 4);
    assert_eq!(fresh.predict(&probe).expect("predict"), trained.predict(&probe).expect("predict"), "{who}");
    let mut wider = build(spec, CHANNELS + 1, 0);
    let message = wider.load_checkpoint(&path).expect_err("another shape must be refused").to_string();
    assert!(message.contains("expected") && message.contains("found"), "{who}: {message}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// NaN features and wrong widths are errors, at inference and in training.
pub fn refuses_bad_input(spec: &Spec) {
    let who = &spec.name;
    let mut model = build(spec, 2, 0);
    let nan = FeatureMap::new(2, 1, 1, vec![f32::NAN, 0.0]).expect("map");
    let message = model.predict(&nan).expect_err("NaN input").to_string();
    assert!(message.contains("non-finite"), "{who}: {message}");
    let message = model.predict(&FeatureMap::zeros(3, 1, 1)).expect_err("3 channels").to_string();
    assert!(message.contains("expected 2 channels"), "{who}: {message}");
    let mut node = toy_node(0, 2);
    let mut features = node.samples.features().to_vec();
    features.iter_mut().for_each(|f| *f = f32::NAN);
    node.samples = PixelSamples::new(2, features, node.samples.labels().to_vec()).expect("samples");
    assert!(model.train_step(&[&node], &mut rng_for(0, "x")).is_err(), "{who}: NaN training input");
    assert!(model.train_step(&[], &mut rng_for(0, "x")).is_err(), "{who}: empty batch");
    let narrow = toy_node(1, 3);
    assert!(model.train_step(&[&narrow], &mut rng_for(0, "x")).is_err(), "{who}: wrong width");
}

/// A fresh model of `spec` trained `steps` steps on the fixed conformance stream.
fn train(spec: &Spec, seed: u64, steps: usize) -> (Vec<TrainReport>, Box<dyn Learner>) {
    let nodes: Vec<ImageNode> = (0..6).map(|id| toy_node(id, CHANNELS)).collect();
    let mut model = build(spec, CHANNELS, seed);
    let mut rng = rng_for(seed, "conformance.steps");
    let reports = (0..steps)
        .map(|step| {
            // A batch stream that changes: 3 of the 6 nodes, rotating.
            let batch: Vec<&ImageNode> = (0..3).map(|i| &nodes[(step + i) % nodes.len()]).collect();
            model.train_step(&batch, &mut rng).unwrap_or_else(|e| panic!("{}: step {step}: {e}", spec.name))
        })
        .collect();
    (reports, model)
}

fn close(a: f32, b: f32, relative: f32) -> bool {
    (a - b).abs() <= relative * a.abs().max(b.abs()).max(1e-3)
}

/// The largest disagreement found by [`compare_backends`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Agreement {
    pub max_loss_relative: f32,
    pub max_prediction_absolute: f32,
}

/// Both learners on `reference` and `candidate` agree: same initial predictions, loss
/// curve and terms over [`COMPARE_STEPS`] steps, node losses, final predictions and
/// reconstruction errors; weights saved by one load into the other.
pub fn compare_backends(reference: BackendName, candidate: BackendName, tolerance: Tolerance) -> Agreement {
    let mut worst = Agreement::default();
    for (spec, other) in specs(&reference).into_iter().zip(specs(&candidate)) {
        let who = format!("{} vs {}", spec.name, candidate);
        let probe = probe_map(CHANNELS, 8, 8, 3);
        let a = build(&spec, CHANNELS, 7);
        let b = build(&other, CHANNELS, 7);
        worst.max_prediction_absolute =
            worst.max_prediction_absolute.max(compare_maps(&*a, &*b, &probe, tolerance, &who, "initial"));

        let (ra, a) = train(&spec, 7, COMPARE_STEPS);
        let (rb, b) = train(&other, 7, COMPARE_STEPS);
        for (step, (x, y)) in ra.iter().zip(&rb).enumerate() {
            let pairs = std::iter::once(("loss", x.loss, y.loss))
                .chain(x.terms.iter().zip(&y.terms).map(|((n, u), (_, v))| (*n, *u, *v)));
            for (term, u, v) in pairs {
                let diff = (u - v).abs() / u.abs().max(v.abs()).max(1e-3);
                worst.max_loss_relative = worst.max_loss_relative.max(diff);
                assert!(close(u, v, tolerance.loss_relative), "{who}: step {step} {term}: {u} vs {v}");
            }
            let names = |r: &TrainReport| r.terms.iter().map(|t| t.0).collect::<Vec<_>>();
            assert_eq!(names(x), names(y), "{who}: loss terms");
            assert_eq!(x.node_losses.len(), y.node_losses.len(), "{who}: step {step} node losses");
            for ((ia, la), (ib, lb)) in x.node_losses.iter().zip(&y.node_losses) {
                assert_eq!(ia, ib, "{who}: step {step} node ids");
                assert!(close(*la, *lb, tolerance.loss_relative), "{who}: step {step} node {ia} loss {la} vs {lb}");
            }
        }
        worst.max_prediction_absolute =
            worst.max_prediction_absolute.max(compare_maps(&*a, &*b, &probe, tolerance, &who, "final"));

        // Weights files are interchangeable.
        let dir = tempfile_dir();
        let path = dir.join("weights.safetensors");
        a.save(&path).expect("save");
        let mut loaded = build(&other, CHANNELS, 99);
        loaded.load(&path).expect("load another backend's weights");
        worst.max_prediction_absolute =
            worst.max_prediction_absolute.max(compare_maps(&*a, &*loaded, &probe, tolerance, &who, "cross-loaded"));
        let _ = std::fs::remove_dir_all(&dir);
    }
    worst
}

/// The largest difference between the predictions and reconstruction errors of `a` and
/// `b` on `probe` (relative above 1), asserting each is within tolerance.
fn compare_maps(
    a: &dyn Learner,
    b: &dyn Learner,
    probe: &FeatureMap,
    tolerance: Tolerance,
    who: &str,
    when: &str,
) -> f32 {
    let mut worst = 0.0f32;
    for (kind, pa, pb) in [
        ("prediction", a.predict(probe).expect("predict"), b.predict(probe).expect("predict")),
        (
            "reconstruction error",
            a.reconstruction_error(probe).expect("reco"),
            b.reconstruction_error(probe).expect("reco"),
        ),
    ] {
        for (i, (x, y)) in pa.values().iter().zip(pb.values()).enumerate() {
            let diff = (x - y).abs() / x.abs().max(y.abs()).max(1.0);
            worst = worst.max(diff);
            assert!(diff <= tolerance.prediction_absolute, "{who}: {when} {kind} of pixel {i}: {x} vs {y}");
        }
    }
    worst
}

/// A fresh scratch folder (the suite cannot depend on dev-only crates).
fn tempfile_dir() -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "imost-learner-conformance-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}
