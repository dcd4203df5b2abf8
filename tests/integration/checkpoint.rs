//! Checkpoint and resume through the binary: a run killed with SIGKILL at random
//! moments and resumed each time ends with the numbers, weights and memory events of an
//! uninterrupted run, bit for bit; corrupt and mismatched checkpoints are refused and
//! kept.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{repo_file, tiny_walk};
use imost::report::RunReport;
use rand::{Rng, SeedableRng};

fn run_command(config: &Path, walk: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_imost"));
    command
        .args(["run", config.to_str().unwrap(), "--walk", walk.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .arg("--quiet")
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

fn numbers(out: &Path) -> RunReport {
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    serde_json::from_str::<RunReport>(&text).unwrap().without_timing()
}

/// IDM + the VAE on lab_texture features with the embedded segmenter: every kind of
/// state a checkpoint holds (clusters, Adam moments, three RNG streams, the accuracy
/// matrix rows, annotation pixels).
fn config(dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    let path = dir.join("imost.toml");
    std::fs::write(&path, text.replace("capacity = 20", "capacity = 4")).unwrap();
    path
}

#[test]
fn a_run_killed_at_random_moments_and_resumed_ends_bit_for_bit_like_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let walk = tiny_walk(dir.path());
    let config = config(dir.path());
    let reference = dir.path().join("reference");
    let started = Instant::now();
    let output = run_command(&config, &walk, &reference, &[]).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let full_run = started.elapsed();

    let out = dir.path().join("killed");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (mut kills, mut resumed_from_checkpoint) = (0, 0);
    loop {
        assert!(kills < 40, "the run never finished");
        if out.join("checkpoint/state.json").exists() {
            resumed_from_checkpoint += 1;
        }
        let mut child = run_command(&config, &walk, &out, &["--checkpoint-every", "3", "--resume"]).spawn().unwrap();
        // Kill anywhere in the run, from its start-up to its last frames.
        let delay = full_run.mul_f64(rng.random_range(0.05..0.9));
        let deadline = Instant::now() + delay;
        let finished = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break Some(status);
            }
            if Instant::now() >= deadline {
                break None;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        match finished {
            Some(status) => {
                let mut stderr = String::new();
                std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
                assert!(status.success(), "{stderr}");
                break;
            }
            None => {
                child.kill().unwrap(); // SIGKILL
                child.wait().unwrap();
                kills += 1;
            }
        }
    }
    assert!(kills >= 3 && resumed_from_checkpoint >= 2, "{kills} kills, {resumed_from_checkpoint} resumes");
    assert_eq!(numbers(&out), numbers(&reference));
    for file in ["learner.safetensors", "events.jsonl"] {
        assert_eq!(std::fs::read(out.join(file)).unwrap(), std::fs::read(reference.join(file)).unwrap(), "{file}");
    }
    assert!(!out.join("checkpoint").exists(), "a finished run removes its checkpoint");
}

#[test]
fn corrupt_and_mismatched_checkpoints_are_refused_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let walk = tiny_walk(dir.path());
    let config = config(dir.path());
    let out = dir.path().join("run");
    // A run stopped after its first checkpoint: kill it once the checkpoint appears.
    let mut child = run_command(&config, &walk, &out, &["--checkpoint-every", "5"]).spawn().unwrap();
    let state = out.join("checkpoint/state.json");
    while !state.exists() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its first checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let memory = out.join("checkpoint/memory.json");
    let good = std::fs::read(&memory).unwrap();

    let refused = |config: &Path, walk: &Path| {
        let output = run_command(config, walk, &out, &["--checkpoint-every", "5", "--resume"]).output().unwrap();
        let message = String::from_utf8_lossy(&output.stderr).into_owned();
        assert_eq!(output.status.code(), Some(1), "{message}");
        assert!(!message.contains("panicked"), "{message}");
        message
    };
    // One flipped byte in the memory.
    let mut bad = good.clone();
    bad[good.len() / 2] ^= 0x20;
    std::fs::write(&memory, &bad).unwrap();
    let message = refused(&config, &walk);
    assert!(
        message.contains("checkpoint refused: memory.json is corrupt") && message.contains("state.json"),
        "{message}"
    );
    assert_eq!(std::fs::read(&memory).unwrap(), bad, "the checkpoint is left as it was");
    std::fs::write(&memory, &good).unwrap();

    // Another config (a different λ), another walk.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, std::fs::read_to_string(&config).unwrap().replace("lambda = 1.0", "lambda = 2.0")).unwrap();
    assert!(refused(&other, &walk).contains("written by another config"));
    let other_walk = dir.path().join("other-walk");
    std::fs::create_dir_all(&other_walk).unwrap();
    for file in ["walk.toml", "frames.csv"] {
        std::fs::copy(walk.join(file), other_walk.join(file)).unwrap();
    }
    crate::common::edit_line(&other_walk.join("frames.csv"), 2, |l| l.replacen(",train,", ",test,", 1));
    std::os::unix::fs::symlink(walk.join("images"), other_walk.join("images")).unwrap();
    std::os::unix::fs::symlink(walk.join("masks"), other_walk.join("masks")).unwrap();
    assert!(refused(&config, &other_walk).contains("written for another walk"));
    assert!(out.join("checkpoint/state.json").exists());

    // Untouched, it resumes and finishes.
    let output = run_command(&config, &walk, &out, &["--checkpoint-every", "5", "--resume"]).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
}

/// A finished run's checkpoint goes by a rename first: what a kill during the removal
/// leaves is a folder `--resume` never reads, not a checkpoint missing some of its files
/// (which `--resume` would refuse).
#[test]
fn a_finished_run_drops_every_checkpoint_folder_and_what_an_earlier_kill_left() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path();
    for name in ["checkpoint", "checkpoint.old", "checkpoint.discarded"] {
        std::fs::create_dir_all(out.join(name)).unwrap();
        std::fs::write(out.join(name).join("state.json"), b"{}").unwrap();
    }
    imost::pipeline::checkpoint::discard(out).unwrap();
    for name in ["checkpoint", "checkpoint.old", "checkpoint.discarded"] {
        assert!(!out.join(name).exists(), "{name}");
    }
    imost::pipeline::checkpoint::discard(out).unwrap();
}
