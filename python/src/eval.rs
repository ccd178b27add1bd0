//! What the Python package shares with `bayesdepth eval` and `bayesdepth predict` beyond the
//! predictor: dataset folders, metrics that merge across processes, the CLI's output files,
//! and the adapters there are. Each wraps the code the CLI runs, so that a dataset spread
//! over Ray workers (bayesdepth.ray) gives the CLI's numbers and files.

use std::path::PathBuf;
use std::sync::Mutex;

use bayesdepth::GpuContext;
use bayesdepth_eval::io::dataset::Dataset as CoreDataset;
use bayesdepth_eval::io::outputs::{write_prediction, AllOrNothing, Planes};
use bayesdepth_eval::metrics::{DepthRange, SetAccumulator};
use numpy::ndarray::Array3;
use numpy::{
    IntoPyArray, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};

use crate::{eval_err, json_value, BayesDepthError, Prediction};

/// A dataset folder (intrinsics.json, rgb/, depth/ in 16-bit millimetres), read as
/// `bayesdepth eval --data` reads it.
#[pyclass(module = "bayesdepth", frozen)]
pub struct Dataset {
    inner: CoreDataset,
}

impl Dataset {
    fn frame(&self, i: usize) -> PyResult<usize> {
        if i < self.inner.len() {
            Ok(i)
        } else {
            Err(PyIndexError::new_err(format!(
                "frame {i} of a dataset of {} frames",
                self.inner.len()
            )))
        }
    }
}

#[pymethods]
impl Dataset {
    #[new]
    fn new(py: Python<'_>, root: PathBuf) -> PyResult<Self> {
        let inner = py.detach(|| CoreDataset::open(&root)).map_err(eval_err)?;
        Ok(Dataset { inner })
    }

    /// The folder.
    #[getter]
    fn root(&self) -> PathBuf {
        self.inner.root.clone()
    }

    /// The frames' file names in rgb/, sorted (the order `bayesdepth eval` goes through).
    #[getter]
    fn frames(&self) -> Vec<String> {
        self.inner.frames.clone()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Frame i's image as a uint8 (H, W, 3) array, decoded as the CLI decodes it.
    fn rgb<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let i = self.frame(i)?;
        let img = py.detach(|| self.inner.rgb(i)).map_err(eval_err)?;
        let shape = (img.height as usize, img.width as usize, 3);
        Array3::from_shape_vec(shape, img.data)
            .map(|a| a.into_pyarray(py))
            .map_err(|e| {
                BayesDepthError::new_err(format!("internal: an image of the wrong size: {e}"))
            })
    }

    /// Frame i's ground-truth depth in metres (0: no measurement) as a float32 (H, W) array.
    fn depth<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let i = self.frame(i)?;
        let (w, h, d) = py.detach(|| self.inner.depth(i)).map_err(eval_err)?;
        crate::plane(py, h, w, d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset({:?}, {} frames)",
            self.inner.root.display().to_string(),
            self.inner.len()
        )
    }
}

/// A float32 (H, W) array's values, row-major.
fn values<'a>(name: &str, a: &'a PyReadonlyArray2<'_, f32>) -> PyResult<&'a [f32]> {
    a.as_slice().map_err(|_| {
        PyValueError::new_err(format!("{name}: expected a C-contiguous float32 array"))
    })
}

/// The depth and uncertainty metrics of a set of images, as `bayesdepth eval` computes them
/// for one model and one M: depth metrics averaged over images, AUCE and AUSE pooled over
/// every valid pixel. Parts of a set accumulated apart (one per worker) merge into the
/// metrics of the whole; `to_bytes` and pickling carry one between processes.
#[pyclass(module = "bayesdepth", frozen)]
pub struct EvalAccumulator {
    inner: Mutex<SetAccumulator>,
}

impl EvalAccumulator {
    fn with<T>(&self, f: impl FnOnce(&mut SetAccumulator) -> PyResult<T>) -> PyResult<T> {
        let mut guard = self
            .inner
            .lock()
            .map_err(|_| BayesDepthError::new_err("the accumulator failed in another thread"))?;
        f(&mut guard)
    }
}

#[pymethods]
impl EvalAccumulator {
    /// Valid ground truth lies strictly between min_depth and max_depth (metres); `capacity`
    /// pixels are kept for AUSE exactly (past it, a uniform sample).
    #[new]
    #[pyo3(signature = (min_depth=1e-3, max_depth=10.0, *, capacity=1 << 24))]
    fn new(min_depth: f64, max_depth: f64, capacity: usize) -> PyResult<Self> {
        if !(min_depth.is_finite() && max_depth.is_finite() && min_depth < max_depth) {
            return Err(PyValueError::new_err(format!(
                "expected finite min_depth < max_depth, got {min_depth} and {max_depth}"
            )));
        }
        if capacity == 0 {
            return Err(PyValueError::new_err(
                "capacity: expected at least 1 pixel, got 0",
            ));
        }
        let range = DepthRange {
            min_m: min_depth,
            max_m: max_depth,
        };
        Ok(EvalAccumulator {
            inner: Mutex::new(SetAccumulator::with_capacity(range, capacity)),
        })
    }

    /// Adds an image: ground truth (metres, 0 or out of range: no measurement), predicted
    /// depth and total variance, float32 arrays of one shape.
    fn add(
        &self,
        py: Python<'_>,
        gt: PyReadonlyArray2<'_, f32>,
        depth: PyReadonlyArray2<'_, f32>,
        total: PyReadonlyArray2<'_, f32>,
    ) -> PyResult<()> {
        if gt.shape() != depth.shape() || gt.shape() != total.shape() {
            return Err(PyValueError::new_err(format!(
                "gt, depth and total differ in shape: {:?}, {:?}, {:?}",
                gt.shape(),
                depth.shape(),
                total.shape()
            )));
        }
        let (g, d, t) = (
            values("gt", &gt)?,
            values("depth", &depth)?,
            values("total", &total)?,
        );
        py.detach(|| self.with(|acc| acc.add(g, d, t).map_err(eval_err)))
    }

    /// Folds in another part of the same set (the same range and capacity).
    fn merge(&self, py: Python<'_>, other: &EvalAccumulator) -> PyResult<()> {
        if std::ptr::eq(self, other) {
            return Err(PyValueError::new_err("an accumulator cannot merge itself"));
        }
        let theirs = other.with(|acc| Ok(acc.clone()))?;
        py.detach(|| self.with(|acc| acc.merge(&theirs).map_err(eval_err)))
    }

    /// Images added so far (with a valid pixel).
    #[getter]
    fn images(&self) -> PyResult<usize> {
        self.with(|acc| Ok(acc.depth.images))
    }

    /// The metrics, as `bayesdepth eval --json` writes a row's `images`, `depth` and
    /// `uncertainty`; None while no image had a valid pixel.
    fn finish<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let metrics = py.detach(|| self.with(|acc| Ok(acc.finish())))?;
        metrics.map(|m| json_value(py, &m)).transpose()
    }

    /// The state as bytes, for `from_bytes` in another process.
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let bytes = self.with(|acc| Ok(acc.to_bytes()))?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// The accumulator `to_bytes` wrote; other bytes are a ValueError saying what is wrong.
    #[staticmethod]
    fn from_bytes(py: Python<'_>, data: &[u8]) -> PyResult<Self> {
        let acc = py
            .detach(|| SetAccumulator::from_bytes(data))
            .map_err(eval_err)?;
        Ok(EvalAccumulator {
            inner: Mutex::new(acc),
        })
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let from_bytes = slf.get_type().getattr("from_bytes")?;
        Ok((from_bytes, (slf.get().to_bytes(slf.py())?,)))
    }
}

/// [`Prediction::save`]: the files of `bayesdepth predict --out OUT` for stem `stem`.
pub fn save(p: &Prediction, py: Python<'_>, out: PathBuf, stem: &str) -> PyResult<Vec<PathBuf>> {
    if stem.is_empty() || stem.contains(['/', '\\']) {
        return Err(PyValueError::new_err(format!(
            "stem: expected a file name without a folder, got {stem:?}"
        )));
    }
    let read = |a: &Py<PyArray2<f32>>| {
        a.bind(py)
            .try_readonly()
            .map_err(|e| PyValueError::new_err(format!("a plane is borrowed for writing: {e}")))
    };
    let (depth, epistemic, aleatoric, total) = (
        read(&p.depth)?,
        read(&p.epistemic)?,
        read(&p.aleatoric)?,
        read(&p.total)?,
    );
    let shape = depth.shape().to_vec();
    let planes = Planes {
        width: shape[1] as u32,
        height: shape[0] as u32,
        depth: values("depth", &depth)?,
        epistemic: values("epistemic", &epistemic)?,
        aleatoric: values("aleatoric", &aleatoric)?,
        total: values("total", &total)?,
    };
    py.detach(|| {
        std::fs::create_dir_all(&out).map_err(|source| bayesdepth_eval::Error::Write {
            path: out.clone(),
            source,
        })?;
        let mut set = AllOrNothing::default();
        write_prediction(&mut set, &out, stem, planes, None)?;
        set.commit()
    })
    .map_err(eval_err)
}

/// The lavapipe variables (name, value) the package should set before any Predictor opens an
/// instance (`bayesdepth::lavapipe_env`, as the CLI does); `__init__.py` sets them through
/// `os.environ`.
#[pyfunction]
#[pyo3(name = "_lavapipe_env")]
pub fn lavapipe_env(py: Python<'_>) -> Vec<(&'static str, String)> {
    py.detach(bayesdepth::lavapipe_env)
        .into_iter()
        .map(|s| (s.var, s.value))
        .collect()
}

/// The adapters wgpu enumerates, in its order: name, backend, device_type, driver and
/// pci_bus_id (what Predictor(adapter=...) matches, by part of the name or the whole bus id).
#[pyfunction]
pub fn adapters(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    // The backends a Predictor looks in (the environment's choice, as the CLI reads it).
    let backends = bayesdepth::ContextOptions::default()
        .with_env()
        .map_err(crate::core_err)?
        .backends;
    let infos = py.detach(|| GpuContext::adapters(backends));
    let list = PyList::empty(py);
    for info in infos {
        let d = PyDict::new(py);
        d.set_item("name", &info.name)?;
        d.set_item("backend", format!("{:?}", info.backend))?;
        d.set_item("device_type", format!("{:?}", info.device_type))?;
        d.set_item(
            "driver",
            format!("{} {}", info.driver, info.driver_info).trim(),
        )?;
        d.set_item("pci_bus_id", &info.device_pci_bus_id)?;
        list.append(d)?;
    }
    Ok(list)
}
