//! The visual log (`imost::pipeline::visual_log`): a run hands it every train frame once
//! learnt from, in order, and every test frame's prediction after each stage, and learns
//! exactly what a run without one learns; with the `rerun` feature, `imost run --rerun`
//! writes it as a rerun recording that rerun's own reader takes back.

use std::sync::{Arc, Mutex};

use imost::core::walk::Walk;
use imost::pipeline::visual_log::{LearntFrame, StreamLog, TestPrediction};
use imost::pipeline::{RunOptions, run};

use crate::common::{default_config, repo_file, tiny_walk};

/// What a log was handed, in order.
#[derive(Debug, Default)]
struct Recorded {
    /// (sequence, id, scene, with a loss, with a cluster) of each learnt frame.
    learnt: Vec<(u64, u64, String, bool, bool)>,
    /// (after, test frame id) of each test prediction.
    tested: Vec<(u64, u64)>,
    finished: usize,
}

impl StreamLog for Recorded {
    fn learnt(&mut self, frame: &LearntFrame<'_>) -> imost::core::Result<()> {
        let (width, height) = (frame.image.width() as usize, frame.image.height() as usize);
        assert_eq!((frame.prediction.width(), frame.prediction.height()), (width, height));
        assert_eq!((frame.annotation.width(), frame.annotation.height()), (width, height));
        assert!(frame.prediction.values().iter().all(|v| (0.0..=1.0).contains(v)));
        for &(x, y) in frame.footprints {
            assert!((0.0..width as f64).contains(&x) && (0.0..height as f64).contains(&y), "({x}, {y})");
        }
        if let Some(loss) = &frame.loss {
            assert!(loss.steps > 0 && loss.total.is_finite() && !loss.terms.is_empty());
        }
        self.learnt.push((
            frame.sequence,
            frame.id,
            frame.scene.to_owned(),
            frame.loss.is_some(),
            frame.cluster.is_some(),
        ));
        Ok(())
    }

    fn test_prediction(&mut self, prediction: &TestPrediction<'_>) -> imost::core::Result<()> {
        let (width, height) = (prediction.image.width() as usize, prediction.image.height() as usize);
        assert_eq!((prediction.prediction.width(), prediction.prediction.height()), (width, height));
        assert_eq!((prediction.truth.width(), prediction.truth.height()), (width, height));
        self.tested.push((prediction.after, prediction.id));
        Ok(())
    }

    fn finish(&mut self) -> imost::core::Result<()> {
        self.finished += 1;
        Ok(())
    }
}

#[test]
fn a_run_hands_every_learnt_frame_and_stage_prediction_to_its_log_and_learns_what_a_run_without_one_does() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Walk::open(&tiny_walk(dir.path())).unwrap();
    let config = default_config();
    let plain = run(&config, &walk, &RunOptions::quiet(dir.path().join("plain"))).unwrap();
    let recorded = Arc::new(Mutex::new(Recorded::default()));
    let options = RunOptions { log: Some(recorded.clone()), ..RunOptions::quiet(dir.path().join("logged")) };
    let logged = run(&config, &walk, &options).unwrap();

    // The log changes nothing that is learnt or scored.
    for file in ["learner.safetensors", "events.jsonl"] {
        let read = |run: &str| std::fs::read(dir.path().join(run).join(file)).unwrap();
        assert!(read("plain") == read("logged"), "{file} differs with a log");
    }
    assert_eq!(plain.overall, logged.overall);
    assert_eq!(plain.stream.learner_steps, logged.stream.learner_steps);

    let recorded = recorded.lock().unwrap();
    let train: Vec<_> = walk.train_frames().collect();
    assert_eq!(recorded.learnt.len(), train.len(), "every train frame is learnt from and logged");
    for (i, ((sequence, id, scene, _, _), frame)) in recorded.learnt.iter().zip(&train).enumerate() {
        assert_eq!((*sequence, *id, scene.as_str()), (i as u64, frame.index, frame.scene.as_str()));
    }
    let with_cluster = recorded.learnt.iter().filter(|f| f.4).count();
    assert!(with_cluster > train.len() / 2, "{with_cluster} of {} frames made a node in a cluster", train.len());
    // A frame is learnt on (its loss logged) exactly when it made a node.
    assert!(recorded.learnt.iter().all(|f| !f.4 || f.3));
    assert_eq!(recorded.learnt.iter().filter(|f| f.3).count(), logged.stream.nodes_offered);

    // Each stage's end, then the stream's last frame: every test frame at each.
    let continual = logged.continual.as_ref().expect("the default evaluates after each stage");
    let ends: Vec<u64> = continual.after_train_frames.iter().map(|&end| end as u64 - 1).collect();
    let tests: Vec<u64> = walk.test_frames().map(|f| f.index).collect();
    let expected: Vec<(u64, u64)> = ends.iter().flat_map(|&after| tests.iter().map(move |&id| (after, id))).collect();
    assert_eq!(recorded.tested, expected);
    assert_eq!(recorded.finished, 1);
}

/// What rerun's own reader (the `rerun-sdk` Python package) finds in a recording: rows
/// per entity, and the entities logged static.
#[cfg(feature = "rerun")]
const READ_BACK: &str = r#"
import json, sys
from rerun.chunk import RrdReader
store = RrdReader(sys.argv[1]).store()
rows = {}
for chunk in store.stream().to_chunks():
    rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
static = sorted({c.entity_path for c in store.schema().component_columns() if c.is_static})
timelines = sorted(str(i.name) for i in store.schema().index_columns())
print(json.dumps({"rows": rows, "static": static, "timelines": timelines}))
"#;

#[cfg(feature = "rerun")]
#[test]
#[ignore = "needs IMOST_PYTHON, a Python with rerun-sdk (.ci/run makes one)"]
fn imost_run_rerun_writes_a_recording_rerun_reads_back_with_every_entity_and_a_row_per_frame() {
    use std::process::Command;
    let python = std::env::var_os("IMOST_PYTHON").expect("IMOST_PYTHON names a Python with rerun-sdk");
    let dir = tempfile::tempdir().unwrap();
    let walk_dir = tiny_walk(dir.path());
    let walk = Walk::open(&walk_dir).unwrap();
    let rrd = dir.path().join("run.rrd");
    let status = Command::new(env!("CARGO_BIN_EXE_imost"))
        .arg("run")
        .arg(repo_file("configs/imost-embedded.toml"))
        .arg("--walk")
        .arg(&walk_dir)
        .arg("--out")
        .arg(dir.path().join("run"))
        .arg("--quiet")
        .arg("--rerun")
        .arg(&rrd)
        .status()
        .unwrap();
    assert!(status.success());
    let output = Command::new(python).arg("-c").arg(READ_BACK).arg(&rrd).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let found: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let rows = |entity: &str| found["rows"][entity].as_u64().unwrap_or(0) as usize;

    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run/metrics.json")).unwrap()).unwrap();
    let train_frames = walk.train_frames().count();
    for entity in
        ["/camera/image", "/camera/traversability", "/camera/annotation", "/camera/footprints", "/memory/nodes"]
    {
        assert_eq!(rows(entity), train_frames, "{entity}: a row per train frame");
    }
    let offered = metrics["stream"]["nodes_offered"].as_u64().unwrap() as usize;
    assert_eq!(rows("/learner/loss"), offered, "a loss per frame learnt on");
    for term in ["trav", "reco"] {
        assert_eq!(rows(&format!("/learner/loss/{term}")), offered, "{term}");
    }
    assert!(rows("/memory/cluster") > 0 && rows("/memory/cluster") <= offered);
    let scenes = metrics["continual"]["stages"].as_array().unwrap().len();
    assert_eq!(rows("/stream/scene"), scenes, "a row per change of scene");
    // Each test frame: its image and truth once, static; its prediction at each stage.
    for frame in walk.test_frames() {
        let base = format!("/test/{}/{:06}", frame.scene, frame.index);
        assert_eq!(rows(&format!("{base}/traversability")), scenes, "{base}");
        for part in ["image", "truth"] {
            let entity = format!("{base}/{part}");
            assert!(found["static"].as_array().unwrap().iter().any(|e| e == entity.as_str()), "{entity} static");
        }
    }
    for timeline in ["frame", "stamp"] {
        assert!(found["timelines"].as_array().unwrap().iter().any(|t| t == timeline), "{timeline}: {found}");
    }
}

#[cfg(not(feature = "rerun"))]
#[test]
fn imost_run_rerun_without_the_feature_says_how_to_get_it_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_imost"))
        .arg("run")
        .arg(repo_file("configs/imost-embedded.toml"))
        .arg("--walk")
        .arg(dir.path().join("no-walk"))
        .arg("--out")
        .arg(dir.path().join("run"))
        .arg("--rerun")
        .arg(dir.path().join("run.rrd"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    let message = String::from_utf8_lossy(&output.stderr);
    assert!(message.contains("--features rerun"), "{message}");
    assert!(!dir.path().join("run").exists() && !dir.path().join("run.rrd").exists());
}
