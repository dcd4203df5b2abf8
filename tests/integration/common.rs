//! Helpers shared by the integration tests: tiny walks rendered by the tests themselves.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

// The plugin crates must be linked into every test binary for their registrations.
use imost as _;

/// Renders the five-scene walk at `width`×`height` with `frames_scale` of its frames into
/// `dir/walk`.
pub fn five_scenes(dir: &Path, width: u32, height: u32, frames_scale: f64) -> PathBuf {
    let walk = dir.join("walk");
    imost::sim::builtin_walk("five-scenes")
        .expect("the built-in walk resolves")
        .scaled(width, height, frames_scale)
        .render(&walk, None)
        .expect("the five-scene walk renders");
    walk
}

/// [`five_scenes`] rendered and opened.
pub fn five_scenes_walk(dir: &Path, width: u32, height: u32, frames_scale: f64) -> imost::core::walk::Walk {
    imost::core::walk::Walk::open(&five_scenes(dir, width, height, frames_scale)).expect("the rendered walk opens")
}

/// Renders the five-scene walk at 80×60 with a tenth of its frames (82 train, 2 test
/// per scene) into `dir`.
pub fn tiny_walk(dir: &Path) -> PathBuf {
    five_scenes(dir, 80, 60, 0.1)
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

/// A fast variant (FIFO + WVN's MLP on footprint labels, one step a frame, 128 pixels a
/// node) written to `dir/fast.toml`, the ablation tests' variant.
pub fn fast_variant(dir: &Path) -> PathBuf {
    let variant = std::fs::read_to_string(repo_file("configs/wvn-fifo.toml"))
        .expect("the shipped variant")
        .replace("steps_per_frame = 2", "steps_per_frame = 1\npixels_per_node = 128");
    let path = dir.join("fast.toml");
    std::fs::write(&path, variant).expect("a writable folder");
    path
}

/// `dir/family.toml`: `fast.toml` (see [`fast_variant`]) on the validation walks 1 and 2
/// at 48×36 with 3 % of their frames, seeds 0 and 1 (four runs), `extra` appended.
pub fn family_ablation(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("family.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"family\"\nseeds = [0, 1]\n[walk]\nfamily = \"validation\"\nfamily_seeds = [1, 2]\nwidth = 48\n\
             height = 36\nframes_scale = 0.03\n[[variant]]\nconfig = \"fast.toml\"\n{extra}"
        ),
    )
    .expect("a writable folder");
    path
}

/// The shipped default variant, `configs/imost-embedded.toml`.
pub fn default_config() -> imost::core::config::PipelineConfig {
    let text = std::fs::read_to_string(repo_file("configs/imost-embedded.toml")).unwrap();
    imost::core::config::PipelineConfig::from_toml(&text, "imost-embedded.toml").unwrap()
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

/// `results.json` of the results folder `out` without what depends on the machine's
/// speed or on how it was run (timings, frames/s, jobs), its own folder written `OUT`.
pub fn results_without_timings(out: &Path) -> serde_json::Value {
    fn strip(value: serde_json::Value) -> serde_json::Value {
        let timing = |name: &str| name.contains("seconds") || name.contains("per_second") || name == "jobs";
        match value {
            serde_json::Value::Object(map) => {
                map.into_iter().filter(|(key, _)| !timing(key)).map(|(key, value)| (key, strip(value))).collect()
            }
            // A summary's metrics are [name, statistics] pairs.
            serde_json::Value::Array(items) => items
                .into_iter()
                .filter(|item| !item.get(0).and_then(|name| name.as_str()).is_some_and(timing))
                .map(strip)
                .collect(),
            other => other,
        }
    }
    let text = std::fs::read_to_string(out.join("results.json")).unwrap().replace(&out.display().to_string(), "OUT");
    strip(serde_json::from_str(&text).unwrap())
}

/// The first place where `a` and `b` differ, as a JSON path, if any.
pub fn first_difference(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<String> {
    use serde_json::Value::{Array, Object};
    match (a, b) {
        (Object(x), Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| match (x.get(k), y.get(k)) {
                (Some(u), Some(v)) => first_difference(u, v, &format!("{path}.{k}")),
                _ => Some(format!("{path}.{k} (only on one side)")),
            })
        }
        (Array(x), Array(y)) if x.len() == y.len() => {
            x.iter().zip(y).enumerate().find_map(|(i, (u, v))| first_difference(u, v, &format!("{path}[{i}]")))
        }
        _ => (a != b).then(|| format!("{path}: {a} against {b}")),
    }
}
