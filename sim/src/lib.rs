//! Simulated robot walks over textured ground with exact ground truth, written in the
//! `imost-walk/1` format.
//!
//! A walk file lists scenes (built-in presets or scene files); each scene is a ground of
//! materials by region (photographic and procedural textures, mip-mapped), boxes and
//! bushes beside a spline path, its own light and sensor. The robot trots along the
//! path; the image and the ground truth are rendered from its true pose, `frames.csv`
//! gets its odometry (optionally drifting). Test frames come from a second pass off the
//! centre line. Walk families ([`family`]) generate such walks from a name and a seed.

pub mod family;
pub mod library;
pub mod noise;
pub mod path;
pub mod render;
pub mod spec;
pub mod texture;
pub mod walk;
pub mod world;

pub use family::TextureSet;
pub use spec::{SceneSpec, WalkFile};
pub use walk::{WalkPlan, WalkSummary, sensor_walk_name};

/// The built-in scene presets, by name.
pub const PRESETS: [(&str, &str); 5] = [
    ("indoor", include_str!("../scenes/indoor.toml")),
    ("street", include_str!("../scenes/street.toml")),
    ("park", include_str!("../scenes/park.toml")),
    ("gravel_road", include_str!("../scenes/gravel_road.toml")),
    ("brick_road", include_str!("../scenes/brick_road.toml")),
];

/// The built-in walks, by name.
pub const WALKS: [(&str, &str); 1] = [("five-scenes", include_str!("../walks/five-scenes.toml"))];

/// A built-in scene preset.
pub fn preset(name: &str) -> Result<SceneSpec, String> {
    let (_, text) = PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .ok_or_else(|| format!("unknown scene preset `{name}`; presets: {}", PRESETS.map(|(n, _)| n).join(", ")))?;
    toml::from_str(text).map_err(|e| format!("preset `{name}`: {e}"))
}

/// A built-in walk, resolved: `five-scenes`, or a member of a walk family
/// (`validation-<seed>`, `test-<seed>`; see [`family`]).
pub fn builtin_walk(name: &str) -> imost_core::Result<WalkPlan> {
    builtin_walk_with(name, TextureSet::Builtin)
}

/// [`builtin_walk`], a family's walks made of `textures` (`five-scenes` is the same in
/// both sets).
pub fn builtin_walk_with(name: &str, textures: TextureSet) -> imost_core::Result<WalkPlan> {
    if let Some(plan) = family::family_walk_by_name_with(name, textures) {
        return plan;
    }
    let (_, text) = WALKS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
        imost_core::Error::InvalidInput(format!(
            "unknown built-in walk `{name}`; built-in walks: {}, and the families' {}",
            WALKS.map(|(n, _)| n).join(", "),
            family::FAMILIES.map(|f| format!("{f}-<seed>")).join(", ")
        ))
    })?;
    let file: WalkFile =
        toml::from_str(text).map_err(|e| imost_core::Error::InvalidInput(format!("built-in walk `{name}`: {e}")))?;
    WalkPlan::from_file(&file, std::path::Path::new("."))
}
