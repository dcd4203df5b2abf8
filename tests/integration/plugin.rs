//! A new memory policy is one crate and one line (issue 19): a throwaway crate written
//! into a copy of this workspace, with one dependency line in the root manifest and
//! nothing else edited, shows up in `imost list`, is accepted in a variant's TOML and
//! passes the memory conformance suite.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{repo_file, tiny_walk};

const CRATE_MANIFEST: &str = r#"[package]
name = "imost-memory-every-other"
version.workspace = true
edition.workspace = true

[dependencies]
imost-core.workspace = true
imost-memories.workspace = true
serde.workspace = true
typetag.workspace = true
"#;

const CRATE_SOURCE: &str = r#"//! `kind = "every_other"`: keeps every second node offered, the newest `capacity` of them.

use imost_core::config::{BuildContext, MemoryConfig};
use imost_core::{ConfigError, ImageNode, Memory, MemoryEvent, Result};

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EveryOtherConfig {
    pub capacity: usize,
}

impl Default for EveryOtherConfig {
    fn default() -> Self {
        Self { capacity: 40 }
    }
}

#[imost_core::plugin("every_other", "every second node offered, the newest `capacity` kept, uniform sampling")]
impl MemoryConfig for EveryOtherConfig {
    fn build(&self, _: &BuildContext) -> std::result::Result<Box<dyn Memory>, ConfigError> {
        imost_core::error::require_at_least("capacity", self.capacity, 1)?;
        Ok(Box::new(EveryOther { capacity: self.capacity, offered: 0, nodes: Vec::new() }))
    }
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct EveryOther {
    capacity: usize,
    offered: u64,
    nodes: Vec<ImageNode>,
}

impl Memory for EveryOther {
    fn insert(&mut self, node: ImageNode) -> Vec<MemoryEvent> {
        self.offered += 1;
        if self.offered.is_multiple_of(2) {
            return vec![MemoryEvent::Dropped { node: node.id, reason: "an even-numbered offer".into() }];
        }
        let mut events = Vec::new();
        if self.nodes.len() == self.capacity {
            events.push(MemoryEvent::Evicted { node: self.nodes.remove(0).id, cluster: 0 });
        }
        events.push(MemoryEvent::Joined { node: node.id, cluster: 0, distance: None });
        self.nodes.push(node);
        events
    }

    imost_memories::uniform_single_cluster!(nodes);

    fn save(&self, path: &std::path::Path) -> Result<()> {
        imost_memories::save_state(path, "every_other", self)
    }

    fn load(&mut self, path: &std::path::Path) -> Result<()> {
        *self = imost_memories::load_state(path, "every_other")?;
        Ok(())
    }
}
"#;

const CRATE_TEST: &str = r#"//! The suite every memory passes.

use imost_core::config::{BuildContext, MemoryConfig};
use imost_memories::conformance::{Limits, check_all};

#[test]
fn every_other_conforms() {
    let make = || imost_memory_every_other::EveryOtherConfig { capacity: 25 }
        .build(&BuildContext { seed: 0, feature_channels: 3 })
        .expect("valid config");
    check_all(&make, Limits { per_cluster: Some(25), total: Some(25) });
}
"#;

/// The `target` folder this test binary was built in (`target/debug/deps/integration-…`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.ancestors().nth(3).expect("target/<profile>/deps/<binary>").to_path_buf()
}

fn run(command: &mut Command) -> String {
    let output = command.output().unwrap_or_else(|e| panic!("{command:?}: {e}"));
    let (stdout, stderr) = (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "{command:?} failed:\n{stdout}\n{stderr}");
    // What cargo rebuilt, for whoever wonders why this test took as long as it did.
    for line in stderr.lines().filter(|l| l.trim_start().starts_with("Compiling")) {
        eprintln!("{line}");
    }
    stdout.into_owned()
}

/// The workspace's files (tracked and untracked, not ignored) copied into `to` with
/// their times, so cargo finds the unchanged crates' builds fresh.
fn copy_workspace(to: &Path) {
    let repo = repo_file("");
    let files = run(Command::new("git").arg("-C").arg(&repo).args([
        "ls-files",
        "-z",
        "--cached",
        "--others",
        "--exclude-standard",
    ]));
    let mut tar = Command::new("tar")
        .arg("-C")
        .arg(&repo)
        .args(["--null", "-T", "-", "-cf", "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The list is written from a thread of its own while the second tar reads the
    // archive: written first, a list longer than a pipe's buffer deadlocks both tars.
    let mut list = tar.stdin.take().unwrap();
    let writer = std::thread::spawn(move || std::io::Write::write_all(&mut list, files.as_bytes()));
    let untar = Command::new("tar").arg("-C").arg(to).arg("-xf").arg("-").stdin(tar.stdout.take().unwrap()).status();
    writer.join().expect("the list's writer").expect("the list reaches tar");
    assert!(tar.wait().unwrap().success() && untar.unwrap().success(), "copying the workspace");
}

/// A target folder for the copy, seeded from this build's: the dependencies' artifacts
/// hard-linked (rustc replaces an output, never writes into it), cargo's fingerprints
/// and build-script outputs copied (cargo rewrites those in place). Cargo holds this
/// build's own target folder locked while the tests run.
fn seeded_target(parent: &Path) -> PathBuf {
    let target = parent.join("target");
    let profile = target_dir().join("debug");
    let seeded = target.join("debug");
    std::fs::create_dir_all(&seeded).unwrap();
    for (folder, flags) in [("deps", "-al"), ("incremental", "-al"), ("build", "-a"), (".fingerprint", "-a")] {
        if profile.join(folder).exists() {
            run(Command::new("cp").arg(flags).arg(profile.join(folder)).arg(&seeded));
        }
    }
    target
}

#[test]
#[ignore = "builds a copy of the workspace (minutes); CI runs it with --ignored"]
fn a_memory_crate_and_one_manifest_line_make_a_listed_conforming_plugin() {
    let scratch = tempfile::tempdir_in(target_dir()).unwrap();
    let workspace = scratch.path().join("workspace");
    std::fs::create_dir_all(&workspace).unwrap();
    copy_workspace(&workspace);
    let folder = workspace.join("memories/every-other");
    std::fs::create_dir_all(folder.join("src")).unwrap();
    std::fs::create_dir_all(folder.join("tests")).unwrap();
    std::fs::write(folder.join("Cargo.toml"), CRATE_MANIFEST).unwrap();
    std::fs::write(folder.join("src/lib.rs"), CRATE_SOURCE).unwrap();
    std::fs::write(folder.join("tests/conformance.rs"), CRATE_TEST).unwrap();
    // The one line: a dependency of the binary's package (a path inside the workspace
    // makes the crate a member, too).
    let manifest = workspace.join("Cargo.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let edited = text.replacen(
        "\n[dependencies]\n",
        "\n[dependencies]\nimost-memory-every-other = { path = \"memories/every-other\" }\n",
        1,
    );
    assert_ne!(edited, text, "the root manifest has a [dependencies] table");
    std::fs::write(&manifest, edited).unwrap();

    let target = seeded_target(scratch.path());
    let features: Vec<String> = [
        ("burn", cfg!(feature = "burn")),
        ("tch", cfg!(feature = "tch")),
        ("ort", cfg!(feature = "ort")),
        ("rerun", cfg!(feature = "rerun")),
    ]
    .into_iter()
    .filter(|(_, on)| *on)
    .map(|(name, _)| format!("imost/{name}"))
    .collect();
    let cargo = |args: &[&str]| {
        let mut command = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        command.current_dir(&workspace).env("CARGO_TARGET_DIR", &target);
        // The features go to cargo, after its subcommand and before any `--` (after it
        // they would be the test binary's arguments).
        let (subcommand, rest) = args.split_first().expect("a cargo subcommand");
        command.arg(subcommand);
        if !features.is_empty() {
            command.arg("--features").arg(features.join(","));
        }
        command.args(rest);
        command
    };
    // The same selection as the build that seeded the target (`cargo test --workspace`),
    // so cargo resolves the same features and rebuilds only the new crate and the
    // package whose manifest changed; this also runs the new crate's conformance test.
    let tests = run(&mut cargo(&["test", "--workspace", "--tests", "--", "every_other"]));
    assert!(tests.contains("test every_other_conforms ... ok"), "{tests}");
    let binary = target.join("debug/imost");
    let listed = run(Command::new(&binary).arg("list"));
    let line = listed.lines().find(|l| l.trim_start().starts_with("every_other")).unwrap_or_else(|| panic!("{listed}"));
    assert!(line.contains("every second node offered"), "{line}");
    let memories = listed.split("Memory").nth(1).and_then(|rest| rest.split("Learner").next()).unwrap();
    assert!(memories.contains("every_other"), "listed under Memory: {listed}");

    // A variant uses it by its kind: a misspelt key of its own is named, and it runs.
    let base = std::fs::read_to_string(workspace.join("configs/wvn-fifo.toml")).unwrap();
    let memory = base.find("[memory]").unwrap();
    let next = base[memory + 1..].find("\n[").map_or(base.len(), |i| memory + 2 + i);
    let variant = |table: &str| {
        let path = scratch.path().join("every-other.toml");
        std::fs::write(&path, format!("{}{table}{}", &base[..memory], &base[next..])).unwrap();
        path
    };
    let walk = tiny_walk(scratch.path());
    let out = scratch.path().join("out");
    let imost = |config: &Path| {
        Command::new(&binary)
            .arg("run")
            .arg(config)
            .arg("--walk")
            .arg(&walk)
            .arg("--out")
            .arg(&out)
            .arg("--quiet")
            .output()
            .unwrap()
    };
    let misspelt = imost(&variant("[memory]\nkind = \"every_other\"\ncapaciti = 3\n"));
    let message = String::from_utf8_lossy(&misspelt.stderr);
    assert!(!misspelt.status.success() && message.contains("`memory.capaciti`"), "{message}");
    let ran = imost(&variant("[memory]\nkind = \"every_other\"\ncapacity = 3\n"));
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let held = metrics["memory"]["nodes"].as_u64().unwrap();
    assert!((1..=3).contains(&held), "the run's memory held {held} nodes, its capacity is 3");
}
