//! House-rule checks over the source tree.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context as _;

/// Crates that only backend crates may depend on.
const BACKEND_CRATES: [&str; 6] = ["candle-core", "candle-nn", "burn", "ort", "tch", "torch-sys"];

/// The workspace root (the parent of `xtask/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_owned).unwrap_or_else(|| PathBuf::from("."))
}

/// Every violation found under `root`, as one line each.
pub fn check(root: &Path) -> anyhow::Result<Vec<String>> {
    let mut problems = core_depends_on_no_backend(root)?;
    problems.extend(file_rules(root)?);
    problems.extend(crate::shared_build::check(root)?);
    Ok(problems)
}

/// The per-file rules: module docs and workspace lints.
fn file_rules(root: &Path) -> anyhow::Result<Vec<String>> {
    let mut problems = Vec::new();
    let mut sources = Vec::new();
    let mut manifests = Vec::new();
    let mut configs = Vec::new();
    walk(root, &mut sources, &mut manifests, &mut configs)?;
    sources.sort();
    manifests.sort();
    for file in &sources {
        let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        if !text.trim_start().starts_with("//!") {
            problems.push(format!("{}: must start with a `//!` line saying what it is for", relative(root, file)));
        }
        if text.contains(SHARED_FOLDER) {
            problems.push(format!("{}: {NO_SHARED}", relative(root, file)));
        }
        if file.starts_with(root.join("src")) && (text.contains("#[test]") || text.contains("#[cfg(test)]")) {
            problems.push(format!(
                "{}: the facade builds no unit-test binary (`test = false` in Cargo.toml), so this test would never run; move it to tests/",
                relative(root, file)
            ));
        }
    }
    for other in [root.join(".ci/run")].iter().chain(&manifests).chain(&configs) {
        let text = std::fs::read_to_string(other).unwrap_or_default();
        if text.contains(SHARED_FOLDER) {
            problems.push(format!("{}: {NO_SHARED}", relative(root, other)));
        }
    }
    for manifest in &manifests {
        let text = std::fs::read_to_string(manifest).with_context(|| format!("cannot read {}", manifest.display()))?;
        // A manifest that is its own workspace (fuzz/) cannot inherit the workspace's lints.
        let own_workspace = text.contains("\n[workspace]");
        if text.contains("[package]") && !own_workspace && !text.contains("[lints]\nworkspace = true") {
            problems.push(format!("{}: must set `[lints] workspace = true`", relative(root, manifest)));
        }
    }
    Ok(problems)
}

/// `cargo tree -p imost-core` must list no backend crate.
fn core_depends_on_no_backend(root: &Path) -> anyhow::Result<Vec<String>> {
    let tree = cargo_tree(root, &["-p", "imost-core", "-e", "normal,build", "--prefix", "none", "--format", "{p}"])?;
    Ok(tree
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .filter(|name| BACKEND_CRATES.contains(name))
        .map(|name| {
            format!("imost-core depends on the backend crate `{name}`; backends depend on the core, never the reverse")
        })
        .collect())
}

/// `cargo tree` with `args` in the workspace at `root`: its output.
pub fn cargo_tree(root: &Path, args: &[&str]) -> anyhow::Result<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let output =
        Command::new(cargo).current_dir(root).arg("tree").args(args).output().context("cannot run `cargo tree`")?;
    if !output.status.success() {
        anyhow::bail!("`cargo tree {}` failed: {}", args.join(" "), String::from_utf8_lossy(&output.stderr));
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// The read-only folder beside this project's own checkouts (spelt in two halves so this
/// file does not match itself).
const SHARED_FOLDER: &str = concat!("../", "shared");
const NO_SHARED: &str = "reads the folder beside the checkout, which a user's clone does not have; real data comes from `cargo xtask fetch-samples` (the cache)";

/// Rust sources, manifests and the other TOML files (configs, ablations) below `dir`.
fn walk(
    dir: &Path,
    sources: &mut Vec<PathBuf>,
    manifests: &mut Vec<PathBuf>,
    configs: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_dir() {
            if !name.starts_with('.') && name != "target" && name != "demo-out" {
                walk(&path, sources, manifests, configs)?;
            }
        } else if name.ends_with(".rs") {
            sources.push(path);
        } else if name == "Cargo.toml" {
            manifests.push(path);
        } else if name.ends_with(".toml") {
            configs.push(path);
        }
    }
    Ok(())
}

fn relative(root: &Path, path: &Path) -> String {
    path.strip_prefix(root).unwrap_or(path).display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_workspace_keeps_the_house_rules() {
        let problems = check(&workspace_root()).expect("tidy runs");
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }

    #[test]
    fn a_file_without_a_module_doc_or_lints_is_caught() {
        let dir = std::env::temp_dir().join(format!("imost-tidy-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("src")).expect("temp dir");
        std::fs::write(dir.join("src/lib.rs"), "fn main() {}\n").expect("write");
        std::fs::write(dir.join("src/main.rs"), "//! A binary.\n#[test]\nfn t() {}\n").expect("write");
        std::fs::write(dir.join("Cargo.toml"), "[package]\nname = \"x\"\n").expect("write");
        std::fs::write(dir.join("walk.toml"), format!("calibration_file = \"{SHARED_FOLDER}/data/a.yaml\"\n"))
            .expect("write");
        let problems = file_rules(&dir).expect("rules run");
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(problems.len(), 4, "{problems:?}");
        assert!(problems[0].contains("src/lib.rs: must start with a `//!` line"));
        assert!(problems[1].contains("src/main.rs: the facade builds no unit-test binary"));
        assert!(problems[2].contains("walk.toml: reads the folder beside the checkout"));
        assert!(problems[3].contains("Cargo.toml: must set `[lints] workspace = true`"));
    }
}
