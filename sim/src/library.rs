//! Materials and the textures they are made of: the shipped photographs, the
//! procedural patterns and, optionally, a folder of fetched textures.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use imost_core::{Error, Result};

use crate::texture::{PROCEDURAL, Texture, procedural};

/// The greyscale photographs shipped in `sim/textures/` (CC0).
pub fn shipped_texture_bytes(name: &str) -> Option<&'static [u8]> {
    match name {
        "brick" => Some(include_bytes!("../textures/brick.png")),
        "grass" => Some(include_bytes!("../textures/grass.png")),
        "gravel" => Some(include_bytes!("../textures/gravel.png")),
        _ => None,
    }
}

const BUILTIN_MATERIALS: &str = include_str!("../materials.toml");

/// A material as `materials.toml` writes it, or as a generated walk carries it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// A shipped photograph, a procedural pattern or a fetched texture's file stem.
    pub texture: String,
    /// sRGB at texture value 0 and 1.
    pub dark: [f32; 3],
    pub light: [f32; 3],
    /// One texture width on the ground, metres.
    pub scale_m: f64,
    pub traversable: bool,
}

/// A ground, obstacle or foliage material.
#[derive(Debug, Clone)]
pub struct Material {
    pub name: String,
    pub texture: Arc<Texture>,
    pub dark: [f32; 3],
    pub light: [f32; 3],
    /// One texture width, metres.
    pub scale_m: f64,
    pub traversable: bool,
}

impl Material {
    /// The colour at surface coordinates (a, b) metres, for a pixel `footprint_m` wide
    /// on the surface.
    pub fn colour(&self, a: f64, b: f64, footprint_m: f64) -> [f32; 3] {
        let texels = footprint_m / self.scale_m * crate::texture::TEXTURE_SIZE as f64;
        let g = self.texture.sample(a / self.scale_m, b / self.scale_m, texels);
        std::array::from_fn(|c| self.dark[c] + (self.light[c] - self.dark[c]) * g)
    }
}

/// Every material a walk may name.
#[derive(Debug, Clone)]
pub struct Library {
    materials: BTreeMap<String, Arc<Material>>,
    /// The textures of the folders added ([`Library::with_texture_dir`]), by file stem,
    /// which later materials (a generated walk's) may use too.
    fetched: BTreeMap<String, Arc<Texture>>,
}

impl Library {
    /// The built-in materials (`sim/materials.toml`), from shipped and procedural textures.
    pub fn builtin() -> Result<Self> {
        let mut library = Self { materials: BTreeMap::new(), fetched: BTreeMap::new() };
        library.add_materials(BUILTIN_MATERIALS, "built-in materials.toml", &BTreeMap::new())?;
        Ok(library)
    }

    /// Adds the textures of a folder (every PNG/JPEG, by file stem) and the materials of
    /// its `materials.toml`, which may use them and the built-in textures.
    pub fn with_texture_dir(mut self, dir: &Path) -> Result<Self> {
        let mut extra = BTreeMap::new();
        let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for path in paths {
            let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            if matches!(ext.as_str(), "png" | "jpg" | "jpeg") {
                let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_owned();
                let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
                extra.insert(stem.clone(), Arc::new(Texture::decode(&bytes, &stem)?));
            }
        }
        let toml_path = dir.join("materials.toml");
        if toml_path.is_file() {
            let text = std::fs::read_to_string(&toml_path).map_err(|e| Error::io(&toml_path, e))?;
            self.add_materials(&text, &toml_path.display().to_string(), &extra)?;
        }
        self.fetched.extend(extra);
        Ok(self)
    }

    /// Adds (or replaces) `materials`, made of the built-in textures and those of the
    /// folders added before; `origin` names them in errors.
    pub fn with_materials(mut self, materials: &BTreeMap<String, MaterialSpec>, origin: &str) -> Result<Self> {
        let fetched = self.fetched.clone();
        self.insert(materials.clone(), origin, &fetched)?;
        Ok(self)
    }

    fn add_materials(&mut self, text: &str, origin: &str, extra: &BTreeMap<String, Arc<Texture>>) -> Result<()> {
        let raw: BTreeMap<String, MaterialSpec> =
            toml::from_str(text).map_err(|e| Error::parse(origin, None, None, e.to_string().trim_end()))?;
        self.insert(raw, origin, extra)
    }

    fn insert(
        &mut self,
        raw: BTreeMap<String, MaterialSpec>,
        origin: &str,
        extra: &BTreeMap<String, Arc<Texture>>,
    ) -> Result<()> {
        let mut cache: BTreeMap<String, Arc<Texture>> = BTreeMap::new();
        for (name, m) in raw {
            if !(m.scale_m.is_finite() && m.scale_m > 0.0) {
                return Err(Error::parse(
                    origin,
                    None,
                    Some(&format!("{name}.scale_m")),
                    format!("must be positive, found {}", m.scale_m),
                ));
            }
            let texture = match cache.get(&m.texture).or_else(|| extra.get(&m.texture)) {
                Some(t) => t.clone(),
                None => {
                    let t = Arc::new(load_builtin_texture(&m.texture).ok_or_else(|| {
                        Error::parse(
                            origin,
                            None,
                            Some(&format!("{name}.texture")),
                            format!(
                                "unknown texture `{}`; available: brick, grass, gravel, {}{}",
                                m.texture,
                                PROCEDURAL.join(", "),
                                extra.keys().map(|k| format!(", {k}")).collect::<String>()
                            ),
                        )
                    })??);
                    cache.insert(m.texture.clone(), t.clone());
                    t
                }
            };
            self.materials.insert(
                name.clone(),
                Arc::new(Material {
                    name,
                    texture,
                    dark: m.dark,
                    light: m.light,
                    scale_m: m.scale_m,
                    traversable: m.traversable,
                }),
            );
        }
        Ok(())
    }

    /// The material called `name`; the error lists the known ones.
    pub fn get(&self, name: &str) -> Result<Arc<Material>, String> {
        self.materials.get(name).cloned().ok_or_else(|| {
            format!(
                "unknown material `{name}`; known: {}",
                self.materials.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })
    }

    /// Material names, sorted.
    pub fn names(&self) -> Vec<&str> {
        self.materials.keys().map(String::as_str).collect()
    }
}

fn load_builtin_texture(name: &str) -> Option<Result<Texture>> {
    if let Some(bytes) = shipped_texture_bytes(name) {
        return Some(Texture::decode(bytes, name));
    }
    procedural(name).map(Ok)
}
