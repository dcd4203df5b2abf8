//! Checkpoints of the online loop (`imost run --checkpoint-every N --resume`).
//!
//! A checkpoint is a folder `<out>/checkpoint/`: the learner (weights, Adam moments and
//! step count), the memory (nodes and clusters), the pixels of the annotation metric,
//! and `state.json` with the stream position, the counters, the three RNG states, the
//! accuracy-matrix rows so far, the length of `events.jsonl`, and the SHA-256 of every
//! other file and of the config and walk it belongs to. It is written into
//! `checkpoint.partial/` (each file fsynced), then swapped in by renames, so a kill at
//! any moment leaves the previous checkpoint or the new one, never a mix.

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use imost_core::init::SeededRng;
use imost_core::metrics::{BinaryMetrics, MetricsAccumulator};
use imost_core::walk::Walk;
use imost_core::{Error, Learner, Memory, Result};
use sha2::{Digest, Sha256};

/// The checkpoint format written here.
const FORMAT: &str = "imost-checkpoint/1";

/// Everything of the stream's own state a resumed run needs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StreamState {
    /// Train frames already learnt from.
    pub position: usize,
    pub without_supervision: usize,
    pub offered: usize,
    pub steps: usize,
    pub final_loss: Option<f32>,
    pub travel_m: f64,
    pub has_annotation_truth: bool,
    /// The annotation's per-scene pixel counts so far.
    #[serde(default)]
    pub annotation_per_scene: Vec<crate::report::AnnotationCounts>,
    pub node_rng: SeededRng,
    pub sample_rng: SeededRng,
    pub step_rng: SeededRng,
    pub stages: Vec<String>,
    pub stage_ends: Vec<usize>,
    pub stage_rows: Vec<Vec<BinaryMetrics>>,
    /// Online-loop seconds before the checkpoint, so frames/s covers the whole stream.
    pub seconds: f64,
    /// Bytes of `events.jsonl` at the checkpoint: a resumed run cuts it back to this.
    pub events_bytes: u64,
    /// Frames annotated before the robot had walked `d_max_m` past them, and frames whose
    /// supervision a live session dropped.
    #[serde(default)]
    pub supervised_early: usize,
    #[serde(default)]
    pub supervision_dropped: usize,
    /// A live session's last pose, when no frame was waiting at the checkpoint.
    #[serde(default)]
    pub last_pose: Option<imost_core::Pose>,
}

#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Manifest {
    format: String,
    config_sha256: String,
    walk_sha256: String,
    /// File name → SHA-256 of the other files.
    files: Vec<(String, String)>,
    state: StreamState,
}

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn read(path: &Path) -> Result<Vec<u8>> {
    fs::read(path).map_err(|e| Error::io(path, e))
}

/// What a checkpoint must match: the config's text and the walk's `walk.toml` and
/// `frames.csv`.
#[derive(Debug, Clone)]
pub struct Identity {
    config_sha256: String,
    walk_sha256: String,
}

impl Identity {
    /// A live session's: its config's text, and no walk.
    pub fn live(config_text: &str) -> Self {
        Self { config_sha256: sha256(config_text.as_bytes()), walk_sha256: "live".to_owned() }
    }

    pub fn of(config_text: &str, walk: &Walk) -> Result<Self> {
        let mut walk_bytes = read(&walk.root().join("walk.toml"))?;
        walk_bytes.extend(read(&walk.root().join("frames.csv"))?);
        Ok(Self { config_sha256: sha256(config_text.as_bytes()), walk_sha256: sha256(&walk_bytes) })
    }
}

pub fn folder(out: &Path) -> PathBuf {
    out.join("checkpoint")
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = fs::File::create(path).map_err(|e| Error::io(path, e))?;
    file.write_all(bytes).map_err(|e| Error::io(path, e))?;
    file.sync_all().map_err(|e| Error::io(path, e))
}

fn sync_dir(dir: &Path) -> Result<()> {
    fs::File::open(dir).and_then(|d| d.sync_all()).map_err(|e| Error::io(dir, e))
}

/// Writes a checkpoint of the run in `out`, replacing the previous one only once the
/// new one is complete on disk.
pub fn save(
    out: &Path,
    identity: &Identity,
    state: &StreamState,
    memory: &dyn Memory,
    learner: &dyn Learner,
    annotation: &MetricsAccumulator,
) -> Result<()> {
    let partial = out.join("checkpoint.partial");
    if partial.exists() {
        fs::remove_dir_all(&partial).map_err(|e| Error::io(&partial, e))?;
    }
    fs::create_dir_all(&partial).map_err(|e| Error::io(&partial, e))?;
    memory.save(&partial.join("memory.json"))?;
    learner.save_checkpoint(&partial.join("learner.safetensors"))?;
    let annotation_path = partial.join("annotation.bin");
    fs::write(&annotation_path, annotation.to_bytes()).map_err(|e| Error::io(&annotation_path, e))?;
    let mut files = Vec::new();
    for name in ["memory.json", "learner.safetensors", "annotation.bin"] {
        let path = partial.join(name);
        // None of the three writers fsyncs; it is done here, on the handle
        // the hash is read through.
        let mut bytes = Vec::new();
        let mut file = fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
        file.sync_all()
            .and_then(|()| std::io::Read::read_to_end(&mut file, &mut bytes))
            .map_err(|e| Error::io(&path, e))?;
        files.push((name.to_owned(), sha256(&bytes)));
    }
    let manifest = Manifest {
        format: FORMAT.to_owned(),
        config_sha256: identity.config_sha256.clone(),
        walk_sha256: identity.walk_sha256.clone(),
        files,
        state: state.clone(),
    };
    let text = serde_json::to_vec_pretty(&manifest)
        .map_err(|e| Error::InvalidInput(format!("cannot encode the checkpoint: {e}")))?;
    write_synced(&partial.join("state.json"), &text)?;
    sync_dir(&partial)?;
    // Swap: current → old, partial → current, drop old. A kill between the renames
    // leaves `checkpoint.old`, which `load` falls back to.
    let (current, old) = (folder(out), out.join("checkpoint.old"));
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    }
    if current.exists() {
        fs::rename(&current, &old).map_err(|e| Error::io(&current, e))?;
    }
    fs::rename(&partial, &current).map_err(|e| Error::io(&partial, e))?;
    sync_dir(out)?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    }
    Ok(())
}

/// Drops the checkpoint of a finished run in `out`. Each folder `load` reads is first
/// renamed out of its reach, so a kill while the files go leaves no half-removed
/// checkpoint for `--resume` to refuse, only a folder `load` never reads.
pub fn discard(out: &Path) -> Result<()> {
    let discarded = out.join("checkpoint.discarded");
    let remove = || fs::remove_dir_all(&discarded).map_err(|e| Error::io(&discarded, e));
    // What an earlier kill left here.
    if discarded.exists() {
        remove()?;
    }
    for dir in [folder(out), out.join("checkpoint.old")] {
        if dir.exists() {
            fs::rename(&dir, &discarded).map_err(|e| Error::io(&dir, e))?;
            remove()?;
        }
    }
    Ok(())
}

/// Restores the checkpoint in `out` into `memory` and `learner`, returning the stream
/// state and the annotation pixels. `Ok(None)` when there is none. A checkpoint that is
/// corrupt, of another format, or of another config or walk is refused with an error
/// naming it, and left in place.
pub fn load(
    out: &Path,
    identity: &Identity,
    memory: &mut dyn Memory,
    learner: &mut dyn Learner,
) -> Result<Option<(StreamState, MetricsAccumulator)>> {
    let mut dir = folder(out);
    if !dir.exists() {
        dir = out.join("checkpoint.old");
        if !dir.exists() {
            return Ok(None);
        }
    }
    let state_path = dir.join("state.json");
    let refuse = |message: String| Error::parse(&state_path, None, None, format!("checkpoint refused: {message}"));
    let manifest: Manifest =
        serde_json::from_slice(&read(&state_path)?).map_err(|e| refuse(format!("not a checkpoint manifest: {e}")))?;
    if manifest.format != FORMAT {
        return Err(refuse(format!("format `{}`, expected `{FORMAT}`", manifest.format)));
    }
    if manifest.config_sha256 != identity.config_sha256 {
        return Err(refuse("it was written by another config; run without --resume, or into another --out".into()));
    }
    if manifest.walk_sha256 != identity.walk_sha256 {
        return Err(refuse("it was written for another walk (walk.toml or frames.csv differ)".into()));
    }
    for (name, digest) in &manifest.files {
        if sha256(&read(&dir.join(name))?) != *digest {
            return Err(refuse(format!("{name} is corrupt (its SHA-256 differs from the manifest's)")));
        }
    }
    memory.load(&dir.join("memory.json"))?;
    learner.load_checkpoint(&dir.join("learner.safetensors"))?;
    let annotation = MetricsAccumulator::from_bytes(&read(&dir.join("annotation.bin"))?)
        .ok_or_else(|| refuse("annotation.bin is malformed".into()))?;
    Ok(Some((manifest.state, annotation)))
}
