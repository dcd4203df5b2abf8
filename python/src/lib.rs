//! The Python module `imost._imost` (PyO3, abi3): a live session, runs and ablations.
//!
//! Images come in as `uint8` arrays of shape (H, W, 3) and maps go out as `float32`
//! arrays of shape (H, W) that own the map's buffer (no copy out); the GIL is released
//! while Rust computes; every error is an `imost.ImostError` with the message the CLI
//! prints. The package's Python half (`python/imost/`) holds the docstrings' home, the
//! type stubs and the JSON decoding of reports.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use imost::core::config::PipelineConfig;
use imost::core::walk::{Walk, WalkMeta};
use imost::core::{Label, Pose, RgbImage};
use imost::pipeline::{Prediction, RunOptions, Session, SessionOptions};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

create_exception!(_imost, ImostError, PyException, "An error of imost: bad input, a bad config or walk, a failed run.");

/// The message the CLI prints for `error` (`error: {e:#}`, without the prefix): the
/// error and its sources, joined by ": ".
fn message(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.contains(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

fn py_error(error: impl std::error::Error + 'static) -> PyErr {
    ImostError::new_err(message(&error))
}

fn invalid(text: impl Into<String>) -> PyErr {
    ImostError::new_err(text.into())
}

/// A config from a path or from TOML text: text when it has a newline or no file of that
/// name exists and it parses.
fn read_config(config: &str) -> PyResult<PipelineConfig> {
    let path = Path::new(config);
    if !config.contains('\n') && path.is_file() {
        return PipelineConfig::from_file(path).map_err(py_error);
    }
    if !config.contains('\n') && !config.contains('=') {
        return Err(invalid(format!("{config}: no such config file (give a path or the TOML text)")));
    }
    PipelineConfig::from_toml(config, "<toml string>").map_err(py_error)
}

/// The camera and robot of a walk's `walk.toml` (or a walk folder holding one).
fn read_rig(rig: &Path) -> PyResult<WalkMeta> {
    let file = if rig.is_dir() { rig.join("walk.toml") } else { rig.to_owned() };
    if !file.is_file() {
        return Err(invalid(format!(
            "rig: {} does not exist (give a walk's walk.toml, or the walk folder holding it)",
            file.display()
        )));
    }
    WalkMeta::read(&file).map_err(py_error)
}

/// An (H, W, 3) `uint8` array as an image; the array's buffer is copied once, into the
/// image the pipeline reads.
fn image_of(image: &PyReadonlyArray3<'_, u8>) -> PyResult<RgbImage> {
    let shape = image.shape();
    if shape[2] != 3 {
        return Err(invalid(format!("image: expected shape (H, W, 3) of RGB, found {shape:?}")));
    }
    let (height, width) = (shape[0] as u32, shape[1] as u32);
    let pixels = match image.as_slice() {
        Ok(contiguous) => contiguous.to_vec(),
        Err(_) => image.as_array().iter().copied().collect(),
    };
    RgbImage::from_raw(width, height, pixels)
        .ok_or_else(|| invalid(format!("image: {width}×{height} does not match its buffer")))
}

/// A pose from a 4×4 homogeneous matrix or a `(t, q)` pair (q as x, y, z, w); a matrix
/// that is not a rigid transform, or a quaternion far from unit length, is refused.
fn pose_of(pose: &Bound<'_, PyAny>) -> PyResult<Pose> {
    use imost::core::geometry::{pose_from_matrix, pose_from_parts};
    if let Ok(matrix) = pose.extract::<PyReadonlyArray2<'_, f64>>() {
        let shape = matrix.shape();
        if shape != [4, 4] {
            return Err(invalid(format!("pose: expected a 4×4 matrix, found shape {shape:?}")));
        }
        let m = matrix.as_array();
        let rows: [[f64; 4]; 4] = std::array::from_fn(|r| std::array::from_fn(|c| m[[r, c]]));
        return pose_from_matrix(&rows).map_err(|e| invalid(format!("pose: {e}")));
    }
    if let Ok((t, q)) = pose.extract::<(PyReadonlyArray1<'_, f64>, PyReadonlyArray1<'_, f64>)>() {
        return parts(t.as_array().to_vec(), q.as_array().to_vec());
    }
    if let Ok((t, q)) = pose.extract::<(Vec<f64>, Vec<f64>)>() {
        return parts(t, q);
    }
    return Err(invalid("pose: give a 4×4 matrix (numpy float64) or a (t, q) pair: t = (x, y, z), q = (x, y, z, w)"));

    fn parts(t: Vec<f64>, q: Vec<f64>) -> PyResult<Pose> {
        let (Ok(t), Ok(q)) = (<[f64; 3]>::try_from(t.as_slice()), <[f64; 4]>::try_from(q.as_slice())) else {
            return Err(invalid("pose: t needs 3 values and q 4 (x, y, z, w)"));
        };
        pose_from_parts(t, q).map_err(|e| invalid(format!("pose: {e}")))
    }
}

fn map_array<'py>(py: Python<'py>, map: &imost::core::ScoreMap) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let array = Array2::from_shape_vec((map.height(), map.width()), map.values().to_vec())
        .map_err(|e| invalid(format!("map: {e}")))?;
    Ok(array.into_pyarray(py))
}

fn prediction_array<'py>(py: Python<'py>, prediction: Prediction) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let (width, height) = (prediction.traversability.width(), prediction.traversability.height());
    let values = prediction.traversability.into_values();
    let array = Array2::from_shape_vec((height, width), values).map_err(|e| invalid(format!("map: {e}")))?;
    Ok(array.into_pyarray(py))
}

/// A live session: frames and poses in as they come, traversability out.
#[pyclass(name = "Session", module = "imost")]
struct PySession {
    inner: Mutex<Session>,
}

impl PySession {
    fn lock(&self) -> MutexGuard<'_, Session> {
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[pymethods]
impl PySession {
    #[new]
    #[pyo3(signature = (config, *, rig, events = None))]
    fn new(py: Python<'_>, config: &str, rig: PathBuf, events: Option<PathBuf>) -> PyResult<Self> {
        let config = read_config(config)?;
        let meta = read_rig(&rig)?;
        let session = py
            .detach(|| Session::new(&config, meta, SessionOptions { events, annotations: None, log: None }))
            .map_err(py_error)?;
        Ok(Self { inner: Mutex::new(session) })
    }

    /// Resumes a session saved by `save` into `dir`.
    #[staticmethod]
    #[pyo3(signature = (config, dir, *, rig))]
    fn load(py: Python<'_>, config: &str, dir: PathBuf, rig: PathBuf) -> PyResult<Self> {
        let config = read_config(config)?;
        let meta = read_rig(&rig)?;
        let session =
            py.detach(|| Session::resume(&config, meta, &dir, SessionOptions::default())).map_err(py_error)?;
        Ok(Self { inner: Mutex::new(session) })
    }

    fn observe<'py>(
        &self,
        py: Python<'py>,
        image: PyReadonlyArray3<'py, u8>,
        pose: &Bound<'py, PyAny>,
        stamp: f64,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let image = image_of(&image)?;
        let pose = pose_of(pose)?;
        let prediction = py.detach(|| self.lock().observe(&image, pose, stamp)).map_err(py_error)?;
        prediction_array(py, prediction)
    }

    fn predict<'py>(&self, py: Python<'py>, image: PyReadonlyArray3<'py, u8>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let image = image_of(&image)?;
        let prediction = py.detach(|| self.lock().predict(&image)).map_err(py_error)?;
        prediction_array(py, prediction)
    }

    /// The confidence map of `image` (1: like the ground learnt), or None when the
    /// config does not gate by confidence or nothing is learnt yet.
    fn confidence<'py>(
        &self,
        py: Python<'py>,
        image: PyReadonlyArray3<'py, u8>,
    ) -> PyResult<Option<Bound<'py, PyArray2<f32>>>> {
        let image = image_of(&image)?;
        let prediction = py.detach(|| self.lock().predict(&image)).map_err(py_error)?;
        prediction.confidence.as_ref().map(|c| map_array(py, c)).transpose()
    }

    fn flush(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| self.lock().flush()).map_err(py_error)
    }

    fn settle(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| self.lock().settle()).map_err(py_error)
    }

    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<()> {
        py.detach(|| self.lock().save(&dir)).map_err(py_error)
    }

    fn clusters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let clusters = self.lock().clusters();
        let list = PyList::empty(py);
        for cluster in clusters {
            let entry = PyDict::new(py);
            entry.set_item("id", cluster.id)?;
            entry.set_item("nodes", cluster.nodes)?;
            list.append(entry)?;
        }
        Ok(list)
    }

    /// The latest annotation: (frame number, (H, W) uint8 mask: 1 traversable, 0 not,
    /// 2 unknown, (N, 2) float64 footprint pixels (x, y)), or None before the first.
    #[allow(clippy::type_complexity)]
    fn last_annotation<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Option<(u64, Bound<'py, PyArray2<u8>>, Bound<'py, PyArray2<f64>>)>> {
        let Some(annotation) = self.lock().last_annotation().map_err(py_error)? else { return Ok(None) };
        let (frame, mask) = (annotation.frame, annotation.mask);
        let points: Vec<f64> = annotation.footprints.iter().flat_map(|(x, y)| [*x, *y]).collect();
        let points = Array2::from_shape_vec((annotation.footprints.len(), 2), points)
            .map_err(|e| invalid(e.to_string()))?
            .into_pyarray(py);
        let labels: Vec<u8> = mask
            .labels()
            .iter()
            .map(|l| match l {
                Label::NotTraversable => 0,
                Label::Traversable => 1,
                Label::Unknown => 2,
            })
            .collect();
        let array =
            Array2::from_shape_vec((mask.height(), mask.width()), labels).map_err(|e| invalid(e.to_string()))?;
        Ok(Some((frame, array.into_pyarray(py), points)))
    }

    /// The learning side's counters, as JSON (the package decodes it).
    fn _report(&self) -> PyResult<String> {
        let report = self.lock().report().map_err(py_error)?;
        serde_json::to_string(&report).map_err(py_error)
    }

    /// (frames observed, frames handed on to be learnt from).
    fn counts(&self) -> (u64, u64) {
        self.lock().counts()
    }
}

/// Runs `config` on the walk folder `walk` into `out`; returns `metrics.json`'s text.
#[pyfunction]
#[pyo3(signature = (config, walk, out))]
fn _run(py: Python<'_>, config: &str, walk: PathBuf, out: PathBuf) -> PyResult<String> {
    let config = read_config(config)?;
    let report = py
        .detach(|| {
            let walk = Walk::open(&walk)?;
            imost::pipeline::run(&config, &walk, &RunOptions::quiet(&out))
        })
        .map_err(py_error)?;
    serde_json::to_string(&report).map_err(py_error)
}

/// Runs the ablation file `ablation` into `out` (`jobs` runs at once); returns the
/// path of its `results.json`.
#[pyfunction]
#[pyo3(signature = (ablation, out, jobs = 1))]
fn _ablate(py: Python<'_>, ablation: PathBuf, out: PathBuf, jobs: usize) -> PyResult<PathBuf> {
    let options = imost::ablation::AblationOptions {
        out: out.clone(),
        jobs: jobs.max(1),
        full: false,
        quiet: true,
        look_at: Vec::new(),
        textures: None,
    };
    py.detach(|| imost::ablation::ablate(&ablation, &options)).map_err(py_error)?;
    Ok(out.join("results.json"))
}

/// Renders the built-in walk `name` (`imost sim`) into `out`, at `width`×`height` with
/// `frames_scale` of its frames and the sensor noise of `sensor_seed`.
#[pyfunction]
#[pyo3(signature = (name, out, width = 320, height = 240, frames_scale = 1.0, sensor_seed = 0))]
fn render_walk(
    py: Python<'_>,
    name: &str,
    out: PathBuf,
    width: u32,
    height: u32,
    frames_scale: f64,
    sensor_seed: u32,
) -> PyResult<()> {
    let plan = imost::sim::builtin_walk(name)
        .map_err(py_error)?
        .scaled(width, height, frames_scale)
        .with_sensor_seed(sensor_seed);
    py.detach(|| plan.render(&out, None)).map_err(py_error)?;
    Ok(())
}

#[pymodule]
fn _imost(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ImostError", m.py().get_type::<ImostError>())?;
    m.add_class::<PySession>()?;
    m.add_function(wrap_pyfunction!(_run, m)?)?;
    m.add_function(wrap_pyfunction!(_ablate, m)?)?;
    m.add_function(wrap_pyfunction!(render_walk, m)?)?;
    Ok(())
}
