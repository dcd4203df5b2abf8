//! The one-package builds (`cargo xtask`, the Python package) reuse the workspace's build.
//!
//! Cargo turns a dependency's features on from the packages a build selects, so `-p xtask`
//! or maturin's `-p imost-python` would build serde and most of the tree again with fewer
//! features than `cargo test --workspace`. `workspace-hack/` names the missing features;
//! this check compares every dependency node of the two packages' trees (its features and,
//! recursively, its dependencies', as cargo's fingerprint does) with the workspace's, and
//! names the first place where they part.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::Path;

use crate::tidy::cargo_tree;

/// The packages built alone that must share the workspace's build of their dependencies.
pub const BUILT_ALONE: [&str; 2] = ["xtask", "imost-python"];

/// One line of `cargo tree --prefix depth --format '{p}|{f}'`: a package with its features.
#[derive(Debug)]
struct Node {
    depth: usize,
    /// `name version [(source)]|feature,feature`
    line: String,
    /// A `(*)` repeat of a node expanded earlier.
    repeat: bool,
}

/// A node's identity as a build unit: its line and its dependencies' identities.
type Unit = u64;

/// A node printed with its dependencies.
#[derive(Debug)]
struct Expanded {
    line: String,
    unit: Unit,
    /// Its dependencies' lines.
    below: Vec<String>,
}

/// A parsed tree: each node's line, unit and the lines of its dependencies.
#[derive(Debug)]
struct Tree {
    /// Every expanded node (not the `(*)` repeats), in the order cargo printed them.
    nodes: Vec<Expanded>,
}

fn parse(text: &str) -> Vec<Node> {
    text.lines()
        .filter_map(|raw| {
            let digits = raw.chars().take_while(char::is_ascii_digit).count();
            let depth = raw[..digits].parse().ok()?;
            let body = raw[digits..].trim();
            let repeat = body.ends_with("(*)");
            let line = body.trim_end_matches("(*)").trim_end().to_owned();
            Some(Node { depth, line, repeat })
        })
        .collect()
}

impl Tree {
    fn build(text: &str) -> Tree {
        let nodes = parse(text);
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); nodes.len()];
        let mut open: Vec<usize> = Vec::new();
        for (index, node) in nodes.iter().enumerate() {
            while open.last().is_some_and(|&top| nodes[top].depth >= node.depth) {
                open.pop();
            }
            if let Some(&parent) = open.last() {
                children[parent].push(index);
            }
            open.push(index);
        }
        // A repeat stands for the first expansion of its line, which cargo printed earlier:
        // a depth-first pass in print order has always met it.
        let mut units: Vec<Option<Unit>> = vec![None; nodes.len()];
        let mut first: HashMap<String, Unit> = HashMap::new();
        for index in 0..nodes.len() {
            unit_of(index, &nodes, &children, &mut units, &mut first);
        }
        Tree {
            nodes: nodes
                .iter()
                .enumerate()
                .filter(|(_, node)| !node.repeat)
                .filter_map(|(index, node)| {
                    let unit = units[index]?;
                    let below = children[index].iter().map(|&child| nodes[child].line.clone()).collect();
                    Some(Expanded { line: node.line.clone(), unit, below })
                })
                .collect(),
        }
    }
}

fn unit_of(
    index: usize,
    nodes: &[Node],
    children: &[Vec<usize>],
    units: &mut [Option<Unit>],
    first: &mut HashMap<String, Unit>,
) -> Option<Unit> {
    if let Some(unit) = units[index] {
        return Some(unit);
    }
    let node = &nodes[index];
    let unit = if node.repeat {
        first.get(&node.line).copied()?
    } else {
        let mut below: Vec<Unit> =
            children[index].iter().filter_map(|&child| unit_of(child, nodes, children, units, first)).collect();
        below.sort_unstable();
        below.dedup();
        let unit = hash(&(node.line.as_str(), below));
        first.entry(node.line.clone()).or_insert(unit);
        unit
    };
    units[index] = Some(unit);
    Some(unit)
}

fn hash<T: std::hash::Hash>(value: &T) -> u64 {
    use std::hash::{DefaultHasher, Hasher};
    let mut hasher = DefaultHasher::new();
    value.hash(&mut hasher);
    hasher.finish()
}

/// A workspace crate's line names its path: `imost-core v0.1.0 (/…/core)`.
fn is_workspace_crate(line: &str, root: &str) -> bool {
    line.contains(&format!("({root}"))
}

/// Where `alone` (a package's own tree) builds a dependency the workspace's tree does not,
/// one line each, the deepest such node only.
fn partings(workspace: &str, alone: &str, package: &str, root: &str) -> Vec<String> {
    let workspace = Tree::build(workspace);
    let alone = Tree::build(alone);
    let shared: HashSet<Unit> = workspace.nodes.iter().map(|node| node.unit).collect();
    let mut workspace_deps: HashMap<&str, Vec<&[String]>> = HashMap::new();
    let mut workspace_lines: HashMap<&str, BTreeSet<&str>> = HashMap::new();
    for node in &workspace.nodes {
        workspace_deps.entry(node.line.as_str()).or_default().push(&node.below);
        workspace_lines.entry(name_version(&node.line)).or_default().insert(node.line.as_str());
    }
    let own = |node: &&Expanded| !shared.contains(&node.unit) && !is_workspace_crate(&node.line, root);
    let parted: HashSet<&str> = alone.nodes.iter().filter(own).map(|node| node.line.as_str()).collect();
    let mut problems = BTreeSet::new();
    // Only the deepest: a node whose own dependencies all match the workspace's.
    for node in
        alone.nodes.iter().filter(own).filter(|node| !node.below.iter().any(|dep| parted.contains(dep.as_str())))
    {
        let line = &node.line;
        match workspace_deps.get(line.as_str()) {
            None => {
                let theirs: Vec<&str> =
                    workspace_lines.get(name_version(line)).into_iter().flatten().copied().collect();
                problems.insert(format!(
                    "`-p {package}` builds {line} (name|features); the workspace builds {}: name it in workspace-hack/Cargo.toml with the workspace's features",
                    if theirs.is_empty() { "no such package".to_owned() } else { theirs.join(" or ") }
                ));
            }
            Some(theirs) => {
                // The workspace's build of the same package and features closest to this one.
                let ours: BTreeSet<&str> = node.below.iter().map(String::as_str).collect();
                let closest = theirs
                    .iter()
                    .map(|deps| deps.iter().map(String::as_str).collect::<BTreeSet<&str>>())
                    .min_by_key(|theirs| ours.symmetric_difference(theirs).count())
                    .unwrap_or_default();
                let only_ours: Vec<&str> = ours.difference(&closest).copied().collect();
                let only_theirs: Vec<&str> = closest.difference(&ours).copied().collect();
                problems.insert(format!(
                    "`-p {package}` builds {line} on {} where the workspace has {}: name the dependency in workspace-hack/Cargo.toml with the workspace's features",
                    only_ours.join(", "),
                    only_theirs.join(", ")
                ));
            }
        }
    }
    problems.into_iter().collect()
}

/// `serde v1.0.230` of `serde v1.0.230|derive,std`.
fn name_version(line: &str) -> &str {
    line.split('|').next().unwrap_or(line).split(" (").next().unwrap_or(line)
}

/// Every place where a package of [`BUILT_ALONE`] would build a dependency again.
pub fn check(root: &Path) -> anyhow::Result<Vec<String>> {
    let tree =
        |selection: &[&str]| cargo_tree(root, &[selection, &["--prefix", "depth", "--format", "{p}|{f}"]].concat());
    let workspace = tree(&["--workspace", "-e", "normal,build,dev"])?;
    let root_text = root.canonicalize().unwrap_or_else(|_| root.to_owned()).display().to_string();
    let mut problems = Vec::new();
    for package in BUILT_ALONE {
        let alone = tree(&["-p", package, "-e", "normal,build"])?;
        problems.extend(partings(&workspace, &alone, package, &root_text));
    }
    Ok(problems)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The workspace: `app` and `tool` both on `lib`, which is on `base` with `std` (from `app`).
    const WORKSPACE: &str = "\
0app v0.1.0 (/ws/app)|
1lib v1.0.0|default
2base v2.0.0|std
0tool v0.1.0 (/ws/tool)|
1lib v1.0.0|default (*)
1base v2.0.0|std (*)
";

    #[test]
    fn a_tree_built_like_the_workspace_passes() {
        let alone = "0tool v0.1.0 (/ws/tool)|\n1lib v1.0.0|default\n2base v2.0.0|std\n1base v2.0.0|std (*)\n";
        assert!(partings(WORKSPACE, alone, "tool", "/ws").is_empty());
    }

    #[test]
    fn a_dependency_with_fewer_features_is_named_and_its_dependents_are_not() {
        let alone = "0tool v0.1.0 (/ws/tool)|\n1lib v1.0.0|default\n2base v2.0.0|\n1base v2.0.0| (*)\n";
        let problems = partings(WORKSPACE, alone, "tool", "/ws");
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(problems[0].contains("builds base v2.0.0|") && problems[0].contains("base v2.0.0|std"), "{problems:?}");
    }

    #[test]
    fn a_dependency_on_another_build_of_a_package_is_named() {
        // `base` with no features exists in the workspace (a build script's), but `lib` is
        // on the one with `std` there.
        let workspace = format!("{WORKSPACE}0gen v0.1.0 (/ws/gen)|\n1base v2.0.0|\n");
        let alone = "0tool v0.1.0 (/ws/tool)|\n1lib v1.0.0|default\n2base v2.0.0|\n";
        let problems = partings(&workspace, alone, "tool", "/ws");
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(
            problems[0].contains("builds lib v1.0.0|default on base v2.0.0| where the workspace has base v2.0.0|std"),
            "{problems:?}"
        );
    }
}
