//! The walked path: a Catmull–Rom spline through the waypoints, sampled densely, with
//! arc-length lookup and a grid for fast nearest-point queries.

/// Spacing of the polyline, metres (the chord of a 10 m radius bend strays 3 mm).
const SAMPLE_M: f64 = 0.5;
/// Cell size of the nearest-segment grid, metres.
const CELL_M: f64 = 2.0;
/// Rings of cells searched; farther points use a coarse copy of the path.
const GRID_REACH_CELLS: i64 = 4;
/// Every how many segments the coarse copy keeps a vertex.
const COARSE_STRIDE: usize = 8;

/// A dense polyline with cumulative arc length.
#[derive(Debug, Clone)]
pub struct PathCurve {
    points: Vec<[f64; 2]>,
    arc: Vec<f64>,
    grid: Grid,
    /// Indices into `points` of the coarse copy's vertices.
    coarse: Vec<usize>,
}

/// Where a ground point lies relative to the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathCoordinates {
    /// Path length of the nearest point, metres.
    pub along_m: f64,
    /// Signed distance from the path: positive on its left.
    pub lateral_m: f64,
}

impl PathCurve {
    /// Fits the spline; needs at least two distinct waypoints.
    pub fn new(waypoints: &[[f64; 2]]) -> Result<Self, String> {
        if waypoints.len() < 2 {
            return Err(format!("a path needs at least 2 waypoints, found {}", waypoints.len()));
        }
        if let Some(p) = waypoints.iter().find(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(format!("waypoints must be finite, found {p:?}"));
        }
        let mut points = vec![waypoints[0]];
        for i in 0..waypoints.len() - 1 {
            let p0 = waypoints[i.saturating_sub(1)];
            let (p1, p2) = (waypoints[i], waypoints[i + 1]);
            let p3 = waypoints[(i + 2).min(waypoints.len() - 1)];
            let length = dist(p1, p2);
            if length < 1e-6 {
                return Err(format!("waypoints {i} and {} coincide", i + 1));
            }
            let steps = (length / SAMPLE_M).ceil().max(1.0) as usize;
            for s in 1..=steps {
                points.push(catmull_rom(p0, p1, p2, p3, s as f64 / steps as f64));
            }
        }
        let mut arc = vec![0.0];
        for w in points.windows(2) {
            arc.push(arc[arc.len() - 1] + dist(w[0], w[1]));
        }
        let grid = Grid::new(&points);
        let mut coarse: Vec<usize> = (0..points.len()).step_by(COARSE_STRIDE).collect();
        if coarse.last() != Some(&(points.len() - 1)) {
            coarse.push(points.len() - 1);
        }
        Ok(Self { points, arc, grid, coarse })
    }

    /// Total length, metres.
    pub fn length(&self) -> f64 {
        self.arc[self.arc.len() - 1]
    }

    /// Position and heading (yaw, radians) at path length `s` (clamped to the path).
    pub fn at(&self, s: f64) -> ([f64; 2], f64) {
        let s = s.clamp(0.0, self.length());
        let i = match self.arc.binary_search_by(|a| a.total_cmp(&s)) {
            Ok(i) => i.min(self.points.len() - 2),
            Err(i) => i.saturating_sub(1).min(self.points.len() - 2),
        };
        let (a, b) = (self.points[i], self.points[i + 1]);
        let seg = (self.arc[i + 1] - self.arc[i]).max(1e-12);
        let t = ((s - self.arc[i]) / seg).clamp(0.0, 1.0);
        ([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t], (b[1] - a[1]).atan2(b[0] - a[0]))
    }

    /// The nearest point of the path to (x, y).
    pub fn coordinates(&self, x: f64, y: f64) -> PathCoordinates {
        let p = [x, y];
        let (cx, cy) = cell(p);
        if !self.grid.within_reach(cx, cy) {
            return self.far_coordinates(p);
        }
        let mut best: Option<(f64, usize)> = None; // (squared distance, segment)
        for ring in 0..=GRID_REACH_CELLS {
            for dx in -ring..=ring {
                for dy in -ring..=ring {
                    if dx.abs() != ring && dy.abs() != ring {
                        continue;
                    }
                    for &i in self.grid.segments(cx + dx, cy + dy) {
                        let d2 = squared_distance_to_segment(self.points[i as usize], self.points[i as usize + 1], p);
                        if best.is_none_or(|(bd, _)| d2 < bd) {
                            best = Some((d2, i as usize));
                        }
                    }
                }
            }
            // Cells beyond this ring are at least `ring` cells away.
            let reach = ring as f64 * CELL_M;
            if best.is_some_and(|(d2, _)| d2 <= reach * reach) {
                break;
            }
        }
        let Some((_, i)) = best else {
            return self.far_coordinates(p);
        };
        let (distance, t) = self.segment_distance(i, p);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let cross = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
        PathCoordinates {
            along_m: self.arc[i] + t * (self.arc[i + 1] - self.arc[i]),
            lateral_m: if cross >= 0.0 { distance } else { -distance },
        }
    }

    /// Far from the path (beyond the grid's reach) the coarse copy is close enough.
    fn far_coordinates(&self, p: [f64; 2]) -> PathCoordinates {
        let mut best = (f64::INFINITY, 0, 0.0);
        for (k, w) in self.coarse.windows(2).enumerate() {
            let (a, b) = (self.points[w[0]], self.points[w[1]]);
            let (d, t) = distance_to_segment(a, b, p);
            if d < best.0 {
                best = (d, k, t);
            }
        }
        let (distance, k, t) = best;
        let (i, j) = (self.coarse[k], self.coarse[(k + 1).min(self.coarse.len() - 1)]);
        let (a, b) = (self.points[i], self.points[j]);
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        PathCoordinates {
            along_m: self.arc[i] + t * (self.arc[j] - self.arc[i]),
            lateral_m: if cross >= 0.0 { distance } else { -distance },
        }
    }

    /// Distance from `p` to segment `i`, and the parameter of the nearest point.
    fn segment_distance(&self, i: usize, p: [f64; 2]) -> (f64, f64) {
        distance_to_segment(self.points[i], self.points[i + 1], p)
    }
}

fn squared_distance_to_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = (dx * dx + dy * dy).max(1e-18);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
    let (ex, ey) = (p[0] - a[0] - dx * t, p[1] - a[1] - dy * t);
    ex * ex + ey * ey
}

/// Segment indices by grid cell, stored densely over the path's bounding box.
#[derive(Debug, Clone)]
struct Grid {
    origin: (i64, i64),
    size: (i64, i64),
    /// Start of each cell's run in `segments`, plus one final end.
    offsets: Vec<u32>,
    segments: Vec<u32>,
}

impl Grid {
    fn new(points: &[[f64; 2]]) -> Self {
        let cells: Vec<(i64, i64)> = points.iter().map(|&p| cell(p)).collect();
        let (min_x, max_x) =
            (cells.iter().map(|c| c.0).min().unwrap_or(0), cells.iter().map(|c| c.0).max().unwrap_or(0));
        let (min_y, max_y) =
            (cells.iter().map(|c| c.1).min().unwrap_or(0), cells.iter().map(|c| c.1).max().unwrap_or(0));
        let (origin, size) = ((min_x, min_y), (max_x - min_x + 1, max_y - min_y + 1));
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); (size.0 * size.1) as usize];
        for (i, w) in cells.windows(2).enumerate() {
            for cx in w[0].0.min(w[1].0)..=w[0].0.max(w[1].0) {
                for cy in w[0].1.min(w[1].1)..=w[0].1.max(w[1].1) {
                    buckets[((cy - origin.1) * size.0 + cx - origin.0) as usize].push(i as u32);
                }
            }
        }
        let mut offsets = vec![0u32];
        let mut segments = Vec::new();
        for bucket in buckets {
            segments.extend(bucket);
            offsets.push(segments.len() as u32);
        }
        Self { origin, size, offsets, segments }
    }

    /// Whether cell (cx, cy) is within `GRID_REACH_CELLS` of the grid's cells.
    fn within_reach(&self, cx: i64, cy: i64) -> bool {
        let (x, y) = (cx - self.origin.0, cy - self.origin.1);
        x >= -GRID_REACH_CELLS
            && y >= -GRID_REACH_CELLS
            && x < self.size.0 + GRID_REACH_CELLS
            && y < self.size.1 + GRID_REACH_CELLS
    }

    fn segments(&self, cx: i64, cy: i64) -> &[u32] {
        let (x, y) = (cx - self.origin.0, cy - self.origin.1);
        if x < 0 || y < 0 || x >= self.size.0 || y >= self.size.1 {
            return &[];
        }
        let k = (y * self.size.0 + x) as usize;
        &self.segments[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }
}

fn distance_to_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> (f64, f64) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = (dx * dx + dy * dy).max(1e-18);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
    (dist(p, [a[0] + dx * t, a[1] + dy * t]), t)
}

fn cell(p: [f64; 2]) -> (i64, i64) {
    ((p[0] / CELL_M).floor() as i64, (p[1] / CELL_M).floor() as i64)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn catmull_rom(p0: [f64; 2], p1: [f64; 2], p2: [f64; 2], p3: [f64; 2], t: f64) -> [f64; 2] {
    let (t2, t3) = (t * t, t * t * t);
    std::array::from_fn(|k| {
        0.5 * (2.0 * p1[k]
            + (-p0[k] + p2[k]) * t
            + (2.0 * p0[k] - 5.0 * p1[k] + 4.0 * p2[k] - p3[k]) * t2
            + (-p0[k] + 3.0 * p1[k] - 3.0 * p2[k] + p3[k]) * t3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_path_coordinates_are_exact() {
        let path = PathCurve::new(&[[0.0, 0.0], [10.0, 0.0]]).unwrap();
        assert!((path.length() - 10.0).abs() < 1e-9);
        let c = path.coordinates(3.0, 2.0);
        assert!((c.along_m - 3.0).abs() < 1e-9 && (c.lateral_m - 2.0).abs() < 1e-9);
        let c = path.coordinates(7.0, -40.0);
        assert!((c.lateral_m + 40.0).abs() < 1e-9, "far points fall back to brute force: {c:?}");
        let (p, yaw) = path.at(4.0);
        assert!((p[0] - 4.0).abs() < 1e-9 && yaw.abs() < 1e-12);
    }

    #[test]
    fn spline_passes_through_its_waypoints() {
        let waypoints = [[0.0, 0.0], [5.0, 2.0], [10.0, -1.0], [15.0, 0.0]];
        let path = PathCurve::new(&waypoints).unwrap();
        for w in waypoints {
            assert!(path.coordinates(w[0], w[1]).lateral_m.abs() < 1e-9);
        }
        assert!(PathCurve::new(&[[0.0, 0.0]]).is_err());
        assert!(PathCurve::new(&[[0.0, 0.0], [0.0, 0.0]]).is_err());
    }
}
