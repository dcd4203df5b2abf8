//! Helpers shared by the integration tests: tiny walks rendered by the tests themselves.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

// The plugin crates must be linked into every test binary for their registrations.
use imost as _;

/// Renders the five-scene walk at 80×60 with a tenth of its frames (82 train, 2 test
/// per scene) into `dir`.
pub fn tiny_walk(dir: &Path) -> PathBuf {
    let walk = dir.join("walk");
    imost::sim::builtin_walk("five-scenes")
        .expect("the built-in walk resolves")
        .scaled(80, 60, 0.1)
        .render(&walk, None)
        .expect("the tiny walk renders");
    walk
}

/// Renders `test-1` of the walk families at 80×60 with a tenth of its frames, probe
/// frames included (things no train frame shows, and a scene never visited), into
/// `dir/<folder>`; without them when `probes` is false.
pub fn tiny_family_walk(dir: &Path, folder: &str, probes: bool) -> PathBuf {
    let walk = dir.join(folder);
    let mut plan = imost::sim::builtin_walk("test-1").expect("the family walk resolves").scaled(80, 60, 0.1);
    if !probes {
        plan.probes.clear();
    }
    plan.render(&walk, None).expect("the tiny family walk renders");
    walk
}

/// A repository file, by its path from the workspace root.
pub fn repo_file(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(relative)
}

/// Rewrites line `line` (1-based) of `path` with `edit`.
pub fn edit_line(path: &Path, line: usize, edit: impl Fn(&str) -> String) {
    let text = std::fs::read_to_string(path).expect("readable");
    let lines: Vec<String> =
        text.lines().enumerate().map(|(i, l)| if i + 1 == line { edit(l) } else { l.to_owned() }).collect();
    std::fs::write(path, lines.join("\n") + "\n").expect("writable");
}
