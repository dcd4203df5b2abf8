//! Poses at image times: a time-ordered track of `world_from_base` samples interpolated
//! linearly in translation and by slerp in rotation, and the tf tree (`/tf` and
//! `/tf_static`) whose chain between two named frames gives such poses.

use std::collections::HashMap;

use imost_core::Pose;
use imost_core::geometry::pose_from_parts;
use nalgebra::{Isometry3, Translation3};

/// Timestamped poses, sorted by time.
#[derive(Debug, Clone, Default)]
pub struct PoseTrack {
    samples: Vec<(i64, Pose)>,
    sorted: bool,
}

impl PoseTrack {
    /// Adds a sample, refusing non-finite values and non-unit quaternions.
    pub fn push(&mut self, stamp_ns: i64, translation: [f64; 3], rotation_xyzw: [f64; 4]) -> Result<(), String> {
        let pose = pose_from_parts(translation, rotation_xyzw)?;
        self.samples.push((stamp_ns, pose));
        self.sorted = false;
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Sorts by time (stable, so of two samples at one stamp the later-recorded wins).
    pub fn sort(&mut self) {
        if !self.sorted {
            self.samples.sort_by_key(|(t, _)| *t);
            self.sorted = true;
        }
    }

    /// First and last stamp.
    pub fn range(&self) -> Option<(i64, i64)> {
        Some((self.samples.first()?.0, self.samples.last()?.0))
    }

    /// The pose at `stamp_ns`, interpolated between the samples around it; `None`
    /// outside the track. Call [`Self::sort`] first.
    pub fn at(&self, stamp_ns: i64) -> Option<Pose> {
        debug_assert!(self.sorted || self.samples.len() < 2);
        let after = self.samples.partition_point(|(t, _)| *t <= stamp_ns);
        if after == 0 {
            return None;
        }
        let (t0, p0) = self.samples[after - 1];
        if t0 == stamp_ns {
            return Some(p0);
        }
        let (t1, p1) = *self.samples.get(after)?;
        let s = (stamp_ns - t0) as f64 / (t1 - t0) as f64;
        let translation = p0.translation.vector.lerp(&p1.translation.vector, s);
        // Opposite hemispheres would take the long way round; slerp picks the short arc.
        let rotation = p0.rotation.try_slerp(&p1.rotation, s, 1e-9).unwrap_or(p0.rotation);
        Some(Isometry3::from_parts(Translation3::from(translation), rotation))
    }
}

/// One edge of the tf tree: `parent_from_child`, fixed or over time.
#[derive(Debug, Clone)]
enum Edge {
    Static(Pose),
    Dynamic(PoseTrack),
}

/// The tf tree, each frame knowing its parent.
#[derive(Debug, Clone, Default)]
pub struct TfTree {
    /// child → (parent, edge).
    edges: HashMap<String, (String, Edge)>,
}

fn strip(frame: &str) -> &str {
    frame.trim_start_matches('/')
}

impl TfTree {
    /// Adds a transform `parent_from_child`. A frame given a second parent keeps its first
    /// (tf forbids two parents; the message is refused).
    pub fn add(
        &mut self,
        parent: &str,
        child: &str,
        stamp_ns: i64,
        translation: [f64; 3],
        rotation_xyzw: [f64; 4],
        is_static: bool,
    ) -> Result<(), String> {
        let (parent, child) = (strip(parent).to_owned(), strip(child).to_owned());
        let entry = self.edges.entry(child.clone()).or_insert_with(|| {
            (
                parent.clone(),
                if is_static { Edge::Static(Pose::identity()) } else { Edge::Dynamic(PoseTrack::default()) },
            )
        });
        if entry.0 != parent {
            return Err(format!("frame `{child}` has parent `{}` and `{parent}`", entry.0));
        }
        match &mut entry.1 {
            Edge::Static(pose) => *pose = pose_from_parts(translation, rotation_xyzw)?,
            Edge::Dynamic(track) => track.push(stamp_ns, translation, rotation_xyzw)?,
        }
        Ok(())
    }

    /// Sorts every dynamic edge; call once all transforms are in.
    pub fn sort(&mut self) {
        for (_, edge) in self.edges.values_mut() {
            if let Edge::Dynamic(track) = edge {
                track.sort();
            }
        }
    }

    /// The frames from `frame` up to its root.
    fn ancestry<'a>(&'a self, mut frame: &'a str) -> Vec<&'a str> {
        let mut chain = vec![frame];
        while let Some((parent, _)) = self.edges.get(frame) {
            if chain.contains(&parent.as_str()) {
                break;
            }
            chain.push(parent);
            frame = parent;
        }
        chain
    }

    /// `ancestor_from_frame` along the chain, at `stamp_ns`; `None` where a dynamic
    /// edge has no sample around that time.
    fn up_to(&self, chain: &[&str], stamp_ns: i64) -> Option<Pose> {
        let mut pose = Pose::identity();
        for child in chain {
            let (_, edge) = self.edges.get(*child)?;
            let parent_from_child = match edge {
                Edge::Static(p) => *p,
                Edge::Dynamic(track) => track.at(stamp_ns)?,
            };
            pose = parent_from_child * pose;
        }
        Some(pose)
    }

    /// `target_from_source` at `stamp_ns`: `Ok(None)` when the chain exists but has no
    /// data at that time, an error naming the frames when they are not connected.
    pub fn lookup(&self, target: &str, source: &str, stamp_ns: i64) -> Result<Option<Pose>, String> {
        let (target, source) = (strip(target), strip(source));
        let up_from_source = self.ancestry(source);
        let up_from_target = self.ancestry(target);
        let Some(common) = up_from_source.iter().position(|f| up_from_target.contains(f)) else {
            let mut known: Vec<&str> = self.edges.keys().map(String::as_str).collect();
            known.extend(self.edges.values().map(|(p, _)| p.as_str()));
            known.sort_unstable();
            known.dedup();
            return Err(format!(
                "no tf chain from `{source}` to `{target}`; frames in the recording: {}",
                known.join(", ")
            ));
        };
        let meet = up_from_source[common];
        let target_depth = up_from_target.iter().position(|f| *f == meet).unwrap_or(0);
        let Some(meet_from_source) = self.up_to(&up_from_source[..common], stamp_ns) else {
            return Ok(None);
        };
        let Some(meet_from_target) = self.up_to(&up_from_target[..target_depth], stamp_ns) else {
            return Ok(None);
        };
        Ok(Some(meet_from_target.inverse() * meet_from_source))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    fn xyzw(q: UnitQuaternion<f64>) -> [f64; 4] {
        [q.i, q.j, q.k, q.w]
    }

    #[test]
    fn poses_interpolate_linearly_and_by_slerp_and_not_beyond_the_track() {
        let mut track = PoseTrack::default();
        let quarter = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        track.push(2_000, [2.0, 0.0, 0.0], xyzw(quarter)).unwrap();
        track.push(0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).unwrap();
        track.sort();
        let mid = track.at(500).unwrap();
        assert!(close(mid.translation.vector, Vector3::new(0.5, 0.0, 0.0)));
        assert!((mid.rotation.angle() - std::f64::consts::FRAC_PI_8).abs() < 1e-12);
        assert_eq!(track.at(2_000).unwrap().translation.vector.x, 2.0);
        assert!(track.at(-1).is_none() && track.at(2_001).is_none());
        assert!(track.push(3_000, [0.0; 3], [0.0, 0.0, 0.0, 2.0]).unwrap_err().contains("unit norm"));
        assert!(track.push(3_000, [f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).is_err());
    }

    #[test]
    fn a_tf_chain_composes_static_and_moving_edges_both_ways() {
        let mut tree = TfTree::default();
        let identity = [0.0, 0.0, 0.0, 1.0];
        tree.add("odom", "base", 0, [0.0, 0.0, 0.0], identity, false).unwrap();
        tree.add("odom", "base", 10, [1.0, 0.0, 0.0], identity, false).unwrap();
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        tree.add("/base", "camera", 0, [0.3, 0.0, 0.2], xyzw(yaw), true).unwrap();
        tree.add("map", "odom", 0, [0.0, 5.0, 0.0], identity, true).unwrap();
        tree.sort();
        let map_from_camera = tree.lookup("map", "camera", 5).unwrap().unwrap();
        assert!(close(map_from_camera.translation.vector, Vector3::new(0.8, 5.0, 0.2)), "{map_from_camera}");
        let camera_from_map = tree.lookup("camera", "map", 5).unwrap().unwrap();
        assert!((camera_from_map * map_from_camera).translation.vector.norm() < 1e-12);
        assert_eq!(tree.lookup("map", "camera", 11).unwrap(), None, "past the moving edge's samples");
        let error = tree.lookup("map", "lidar", 5).unwrap_err();
        assert!(error.contains("no tf chain from `lidar` to `map`") && error.contains("base, camera, map, odom"));
        assert!(
            tree.add("other", "base", 0, [0.0; 3], identity, false).unwrap_err().contains("parent `odom` and `other`")
        );
    }
}
