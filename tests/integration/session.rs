//! The live session (`imost::pipeline::Session`): frames and poses fed one by one learn
//! what the walk runner learns from the same walk, predict its test frames as the run's
//! evaluation did, refuse bad input frame by frame and go on, and resume from a save.

use imost::core::config::PipelineConfig;
use imost::core::metrics::MetricsAccumulator;
use imost::core::walk::Walk;
use imost::core::{Pose, RgbImage};
use imost::pipeline::{RunOptions, Session, SessionOptions, run};

use crate::common::{default_config, repo_file, tiny_walk};

/// The test frames' reported maps scored against their truth, through `session.predict`.
fn scored(session: &mut Session, walk: &Walk) -> imost::core::metrics::BinaryMetrics {
    let mut accumulator = MetricsAccumulator::new();
    for frame in walk.test_frames() {
        let image = walk.load_image(frame).unwrap();
        let truth = walk.load_mask(frame).unwrap().unwrap();
        let prediction = session.predict(&image).unwrap();
        accumulator.push(prediction.traversability.values(), truth.labels()).unwrap();
    }
    accumulator.finish()
}

#[test]
fn a_live_session_learns_and_scores_what_the_walk_runner_does_refuses_bad_frames_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let config = default_config();
    let report = run(&config, &walk, &RunOptions::quiet(dir.path().join("run"))).unwrap();

    let mut session = Session::new(&config, walk.meta.clone(), SessionOptions::default()).unwrap();
    let train: Vec<_> = walk.train_frames().collect();
    let (width, height) = (walk.meta.camera.width, walk.meta.camera.height);
    for (i, frame) in train.iter().enumerate() {
        let image = walk.load_image(frame).unwrap();
        let prediction = session.observe(&image, frame.world_from_base, frame.timestamp_s).unwrap();
        let map = &prediction.traversability;
        assert_eq!((map.width() as u32, map.height() as u32), (width, height));
        assert!(map.values().iter().all(|v| (0.0..=1.0).contains(v)));
        if i == train.len() / 2 {
            // Bad frames are refused, one by one, and change nothing.
            let small = RgbImage::new(width / 2, height);
            let message = session.observe(&small, frame.world_from_base, frame.timestamp_s).unwrap_err().to_string();
            assert!(message.contains("image") && message.contains(&format!("{width}×{height}")), "{message}");
            let mut nan = frame.world_from_base;
            nan.translation.vector.x = f64::NAN;
            let message = session.observe(&image, nan, frame.timestamp_s).unwrap_err().to_string();
            assert!(message.contains("non-finite"), "{message}");
            let message =
                session.observe(&image, frame.world_from_base, frame.timestamp_s - 1.0).unwrap_err().to_string();
            assert!(message.contains("stamps go backwards"), "{message}");
        }
    }
    // The last frames wait for footprints that will never come until the walk ends.
    let (observed, handed_on) = session.counts();
    assert_eq!(observed, train.len() as u64);
    assert!(handed_on < observed, "the last {} frames should still wait", observed - handed_on);
    session.flush().unwrap();
    session.settle().unwrap();
    let live = session.report().unwrap();
    let batch = &report.stream;
    assert_eq!(live.train_frames, batch.train_frames);
    assert_eq!(live.nodes_offered, batch.nodes_offered);
    assert_eq!(live.learner_steps, batch.learner_steps);
    assert_eq!(live.frames_without_supervision, batch.frames_without_supervision);
    assert_eq!(live.final_loss, batch.final_loss, "the same steps on the same nodes, bit for bit");
    assert_eq!((live.supervised_early, live.supervision_dropped), (0, 0));
    let annotation = session.last_annotation().unwrap().expect("an annotation was made");
    assert_eq!(annotation.frame, train.len() as u64 - 1);
    assert_eq!((annotation.mask.width() as u32, annotation.mask.height() as u32), (width, height));
    let inside = |(x, y): &(f64, f64)| (0.0..f64::from(width)).contains(x) && (0.0..f64::from(height)).contains(y);
    assert!(annotation.footprints.iter().all(inside), "{:?}", annotation.footprints);
    let clusters = session.clusters();
    assert_eq!(clusters.iter().map(|c| c.nodes.len()).sum::<usize>(), report.memory.nodes);

    // The test frames, predicted by the session after its last frame, score as the run's
    // final evaluation did.
    let metrics = scored(&mut session, &walk);
    for (name, ours, theirs) in
        [("miou", metrics.miou, report.overall.miou), ("auroc", metrics.auroc, report.overall.auroc)]
    {
        let (ours, theirs) = (ours.unwrap(), theirs.unwrap());
        assert!((ours - theirs).abs() < 1e-9, "{name}: session {ours} against the run's {theirs}");
    }

    // Saved and resumed: the same counters and the same predictions.
    let saved = dir.path().join("session");
    session.save(&saved).unwrap();
    let mut resumed = Session::resume(&config, walk.meta.clone(), &saved, SessionOptions::default()).unwrap();
    let again = resumed.report().unwrap();
    assert_eq!(
        (again.nodes_offered, again.learner_steps, again.final_loss),
        (live.nodes_offered, live.learner_steps, live.final_loss)
    );
    let rescored = scored(&mut resumed, &walk);
    assert_eq!(rescored.miou, metrics.miou);
    assert_eq!(rescored.auroc, metrics.auroc);
    // It goes on learning from new frames.
    let last = train.last().unwrap();
    let image = walk.load_image(last).unwrap();
    let mut moved: Pose = last.world_from_base;
    moved.translation.vector.x += 0.1;
    resumed.observe(&image, moved, last.timestamp_s + 1.0).unwrap();
    // A config other than the one saved is refused, naming the checkpoint.
    let other = PipelineConfig::from_toml(
        &std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap().replace("seed = 0", "seed = 1"),
        "other.toml",
    )
    .unwrap();
    let message =
        Session::resume(&other, walk.meta.clone(), &saved, SessionOptions::default()).unwrap_err().to_string();
    assert!(message.contains("state.json") && message.contains("another config"), "{message}");
}

/// With a ground context (ledger 038) the live session predicts from its first frame,
/// while its memory is empty (a context of zeros), and after learning it scores the test
/// frames as the walk runner does.
#[test]
fn a_live_session_with_a_ground_context_predicts_before_and_after_it_learns() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let text = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let config = PipelineConfig::from_toml(
        &text.replace("steps_per_frame = 2", "steps_per_frame = 2\nground_context = true"),
        "c",
    )
    .unwrap();
    assert!(config.online.ground_context);
    let report = run(&config, &walk, &RunOptions::quiet(dir.path().join("run"))).unwrap();
    let mut session = Session::new(&config, walk.meta.clone(), SessionOptions::default()).unwrap();
    for frame in walk.train_frames() {
        let image = walk.load_image(frame).unwrap();
        let prediction = session.observe(&image, frame.world_from_base, frame.timestamp_s).unwrap();
        assert!(prediction.traversability.values().iter().all(|v| (0.0..=1.0).contains(v)));
    }
    session.flush().unwrap();
    session.settle().unwrap();
    let metrics = scored(&mut session, &walk);
    assert_eq!(metrics.miou, report.overall.miou);
}
