//! Links every plugin crate this package depends on, so that a plugin is one crate and
//! one dependency line: inventory's registrations live in the plugin crates' statics,
//! and the linker drops a crate nothing references. For each path dependency in
//! `Cargo.toml` (an optional one under the feature that enables it) this writes an
//! `extern crate … as _;` line that `src/lib.rs` includes.

use std::fmt::Write as _;
use std::{env, fs, path::Path};

fn main() {
    println!("cargo::rerun-if-changed=Cargo.toml");
    let text = fs::read_to_string("Cargo.toml").expect("the package's own Cargo.toml is readable");
    let manifest: toml::Table = toml::from_str(&text).expect("Cargo.toml parses (cargo has read it)");
    let table = |value: Option<&toml::Value>| value.and_then(toml::Value::as_table).cloned().unwrap_or_default();
    let workspace = table(table(manifest.get("workspace")).get("dependencies"));
    let features = table(manifest.get("features"));
    let mut lines = String::new();
    for (name, spec) in table(manifest.get("dependencies")) {
        let inherited = spec.get("workspace").and_then(toml::Value::as_bool) == Some(true);
        let source = if inherited { workspace.get(&name) } else { Some(&spec) };
        if source.and_then(|s| s.get("path")).is_none() {
            continue;
        }
        if spec.get("optional").and_then(toml::Value::as_bool) == Some(true) {
            let enabling = features.iter().find(|(_, enables)| {
                enables.as_array().is_some_and(|list| list.iter().any(|e| e.as_str() == Some(&format!("dep:{name}"))))
            });
            // An optional dependency no feature enables cannot be linked.
            let Some((feature, _)) = enabling else { continue };
            writeln!(lines, "#[cfg(feature = {feature:?})]").expect("writing to a String");
        }
        writeln!(lines, "extern crate {} as _;", name.replace('-', "_")).expect("writing to a String");
    }
    let out = env::var("OUT_DIR").expect("cargo sets OUT_DIR for build scripts");
    fs::write(Path::new(&out).join("plugins.rs"), lines).expect("OUT_DIR is writable");
}
