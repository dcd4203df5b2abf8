//! A scene made concrete: materials resolved, the path fitted, bushes placed, and the
//! geometric queries the renderer needs.

use std::sync::Arc;

use imost_core::init::rng_for;
use rand::Rng;

use crate::library::{Library, Material};
use crate::path::{PathCoordinates, PathCurve};
use crate::spec::{SceneSpec, ShadowSpec, Shape, Side};

/// A ground region with its material resolved.
#[derive(Debug, Clone)]
pub struct Region {
    pub material: Arc<Material>,
    pub shape: Shape,
}

/// A box obstacle: footprint centre, half extents (length, width, height), yaw.
#[derive(Debug, Clone)]
pub struct Obstacle {
    pub material: Arc<Material>,
    pub centre: [f64; 2],
    pub half: [f64; 3],
    pub yaw: f64,
}

/// A bush: a camera-facing disc of `radius_m` centred `radius_m` above the ground.
#[derive(Debug, Clone)]
pub struct Bush {
    pub material: Arc<Material>,
    pub centre: [f64; 2],
    pub radius_m: f64,
    pub seed: u32,
}

/// A person: feet at `centre`, `height_m` tall, three materials.
#[derive(Debug, Clone)]
pub struct Person {
    pub centre: [f64; 2],
    pub height_m: f64,
    pub shirt: Arc<Material>,
    pub trousers: Arc<Material>,
    pub skin: Arc<Material>,
}

/// Everything the renderer needs of one scene.
#[derive(Debug, Clone)]
pub struct World {
    pub spec: SceneSpec,
    pub path: PathCurve,
    pub ground: Arc<Material>,
    pub regions: Vec<Region>,
    pub obstacles: Vec<Obstacle>,
    pub bushes: Vec<Bush>,
    pub people: Vec<Person>,
    pub shadows: Vec<ShadowSpec>,
}

impl World {
    /// Resolves `spec` against `library`; the error says which part of the scene is wrong.
    pub fn build(spec: &SceneSpec, library: &Library) -> Result<Self, String> {
        let scene = &spec.name;
        let path = PathCurve::new(&spec.waypoints).map_err(|e| format!("scene `{scene}`: {e}"))?;
        let get = |name: &str, what: &str| library.get(name).map_err(|e| format!("scene `{scene}`, {what}: {e}"));
        let ground = get(&spec.ground, "ground")?;
        let regions = spec
            .regions
            .iter()
            .enumerate()
            .map(|(i, r)| Ok(Region { material: get(&r.material, &format!("regions[{i}]"))?, shape: r.shape.clone() }))
            .collect::<Result<Vec<_>, String>>()?;
        let obstacles = spec
            .boxes
            .iter()
            .enumerate()
            .map(|(i, b)| {
                if b.size_m.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                    return Err(format!("scene `{scene}`, boxes[{i}]: sizes must be positive, found {:?}", b.size_m));
                }
                Ok(Obstacle {
                    material: get(&b.material, &format!("boxes[{i}]"))?,
                    centre: b.centre,
                    half: b.size_m.map(|s| 0.5 * s),
                    yaw: b.yaw_deg.to_radians(),
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let mut bushes = Vec::new();
        for (i, scatter) in spec.bushes.iter().enumerate() {
            let material = get(&scatter.material, &format!("bushes[{i}]"))?;
            let ordered = |r: [f64; 2]| r[0] <= r[1] && r[0] >= 0.0;
            if !ordered(scatter.lateral_m) || !ordered(scatter.radius_m) || scatter.radius_m[0] <= 0.0 {
                return Err(format!("scene `{scene}`, bushes[{i}]: ranges must be [min, max] with 0 < min ≤ max"));
            }
            let mut rng = rng_for(u64::from(spec.seed) << 16 | i as u64, "sim.bushes");
            for k in 0..scatter.count {
                let s = rng.random_range(0.0..path.length());
                let lateral = rng.random_range(scatter.lateral_m[0]..=scatter.lateral_m[1]);
                let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let (p, yaw) = path.at(s);
                let centre = [p[0] - yaw.sin() * lateral * side, p[1] + yaw.cos() * lateral * side];
                // Keep the walked strip clear wherever the path bends back.
                if path.coordinates(centre[0], centre[1]).lateral_m.abs() < scatter.lateral_m[0] * 0.9 {
                    continue;
                }
                bushes.push(Bush {
                    material: material.clone(),
                    centre,
                    radius_m: rng.random_range(scatter.radius_m[0]..=scatter.radius_m[1]),
                    seed: spec.seed.wrapping_mul(977).wrapping_add((i * 10_000 + k) as u32),
                });
            }
        }
        let people = spec
            .people
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if !(p.height_m.is_finite() && p.height_m > 0.0) {
                    return Err(format!(
                        "scene `{scene}`, people[{i}]: height_m must be positive, found {}",
                        p.height_m
                    ));
                }
                let part = |name: &str, part: &str| get(name, &format!("people[{i}].{part}"));
                Ok(Person {
                    centre: p.centre,
                    height_m: p.height_m,
                    shirt: part(&p.shirt, "shirt")?,
                    trousers: part(&p.trousers, "trousers")?,
                    skin: part(&p.skin, "skin")?,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        if let Some(i) = spec.shadows.iter().position(|s| !(s.darkness > 0.0 && s.darkness < 1.0)) {
            return Err(format!(
                "scene `{scene}`, shadows[{i}]: darkness must lie in (0, 1), found {}",
                spec.shadows[i].darkness
            ));
        }
        let shadows = spec.shadows.clone();
        let world = Self { spec: spec.clone(), path, ground, regions, obstacles, bushes, people, shadows };
        world.check_traversable_materials_are_walked()?;
        Ok(world)
    }

    /// The ground material at (x, y): the last region covering it, else the ground.
    pub fn material_at(&self, x: f64, y: f64) -> &Material {
        let mut coordinates = None;
        let mut material = &self.ground;
        for region in &self.regions {
            if self.covers(&region.shape, x, y, &mut coordinates) {
                material = &region.material;
            }
        }
        material
    }

    /// The share of light reaching the ground at (x, y): 1 outside every shadow.
    pub fn light_at(&self, x: f64, y: f64) -> f32 {
        let mut coordinates = None;
        self.shadows
            .iter()
            .filter(|shadow| self.covers(&shadow.shape, x, y, &mut coordinates))
            .fold(1.0, |light, shadow| light * (1.0 - shadow.darkness))
    }

    /// Whether `shape` covers (x, y); the path coordinates are computed once, when needed.
    fn covers(&self, shape: &Shape, x: f64, y: f64, coordinates: &mut Option<PathCoordinates>) -> bool {
        match shape {
            Shape::Path { width_m, along_m } => {
                let c = *coordinates.get_or_insert_with(|| self.path.coordinates(x, y));
                c.lateral_m.abs() <= 0.5 * width_m && along_m.is_none_or(|[a, b]| c.along_m >= a && c.along_m <= b)
            }
            Shape::Side { side, beyond_m } => {
                let c = *coordinates.get_or_insert_with(|| self.path.coordinates(x, y));
                match side {
                    Side::Left => c.lateral_m > *beyond_m,
                    Side::Right => c.lateral_m < -beyond_m,
                }
            }
            Shape::Circle { centre, radius_m } => (x - centre[0]).hypot(y - centre[1]) <= *radius_m,
            Shape::Polygon { points } => point_in_polygon(points, x, y),
        }
    }

    /// Every traversable ground material visible near the path must be stepped on by the
    /// walk, so footprint supervision can in principle find all of it.
    fn check_traversable_materials_are_walked(&self) -> Result<(), String> {
        let mut walked: Vec<&str> = Vec::new();
        let mut near: Vec<&str> = Vec::new();
        let length = self.path.length();
        let steps = (length / 0.1).ceil() as usize;
        for k in 0..=steps {
            let (p, yaw) = self.path.at(k as f64 * length / steps as f64);
            let name = self.material_at(p[0], p[1]).name.as_str();
            if !walked.contains(&name) {
                walked.push(name);
            }
            for lateral in [-8.0, -4.0, -2.0, -1.0, 1.0, 2.0, 4.0, 8.0] {
                let m = self.material_at(p[0] - yaw.sin() * lateral, p[1] + yaw.cos() * lateral);
                if m.traversable && !near.contains(&m.name.as_str()) {
                    near.push(m.name.as_str());
                }
            }
        }
        match near.iter().find(|m| !walked.contains(m)) {
            Some(missing) => Err(format!(
                "scene `{}`: traversable material `{missing}` lies beside the path but is never walked on (walked: {})",
                self.spec.name,
                walked.join(", ")
            )),
            None => Ok(()),
        }
    }
}

/// Even–odd point-in-polygon test.
fn point_in_polygon(points: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut inside = false;
    for (i, a) in points.iter().enumerate() {
        let b = points[(i + 1) % points.len()];
        if (a[1] > y) != (b[1] > y) && x < a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
            inside = !inside;
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_and_regions_resolve_in_order() {
        assert!(point_in_polygon(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]], 1.0, 1.0));
        assert!(!point_in_polygon(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]], 3.0, 1.0));
        let spec: SceneSpec = toml::from_str(
            r#"
            name = "t"
            ground = "lawn"
            waypoints = [[0, 0], [20, 0]]
            [[regions]]
            material = "gravel"
            shape = "path"
            width_m = 2.0
            along_m = [0, 10]
            [[regions]]
            material = "water"
            shape = "side"
            side = "left"
            beyond_m = 5.0
            [[regions]]
            material = "mud"
            shape = "circle"
            centre = [5, -6]
            radius_m = 1.0
            "#,
        )
        .unwrap();
        let world = World::build(&spec, &Library::builtin().unwrap()).unwrap();
        assert_eq!(world.material_at(5.0, 0.5).name, "gravel");
        assert_eq!(world.material_at(15.0, 0.5).name, "lawn");
        assert_eq!(world.material_at(15.0, 6.0).name, "water");
        assert_eq!(world.material_at(5.0, -6.5).name, "mud");
    }

    #[test]
    fn an_unwalked_traversable_material_is_refused() {
        let spec: SceneSpec = toml::from_str(
            r#"
            name = "t"
            ground = "mud"
            waypoints = [[0, 0], [20, 0]]
            [[regions]]
            material = "gravel"
            shape = "path"
            width_m = 2.0
            [[regions]]
            material = "lawn"
            shape = "side"
            side = "right"
            beyond_m = 3.0
            "#,
        )
        .unwrap();
        let error = World::build(&spec, &Library::builtin().unwrap()).unwrap_err();
        assert!(error.contains("`lawn` lies beside the path but is never walked on"), "{error}");
    }
}
