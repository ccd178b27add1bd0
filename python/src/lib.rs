//! The extension module `bayesdepth._native` behind the Python package `bayesdepth`
//! (python/bayesdepth/, which re-exports it and adds the Ray module): the crate's
//! [`bayesdepth::Session`] behind numpy arrays, and in `eval` the dataset folders, metrics
//! and output files of the CLI.
//!
//! Nothing here computes: images go in as they are (uint8 HxWx3 arrays, or files decoded by
//! `bayesdepth_eval::read_rgb` as the CLI decodes them), the four planes come back as the
//! runtime wrote them. The GIL is released while files load and while the GPU works. Errors
//! become Python exceptions carrying the runtime's message (bayesdepth/_native.pyi lists
//! them).

mod eval;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use bayesdepth::{
    ContextOptions, ErrorKind, GpuContext, GpuModel, Model as CoreModel, ModelConfig, RgbImage,
    RunOptions,
};
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray2, PyArrayDescrMethods, PyReadonlyArray3, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyException, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PyString};

pyo3::create_exception!(
    bayesdepth,
    BayesDepthError,
    PyException,
    "An error of the bayesdepth runtime (the base of ModelError and DeviceError)."
);
pyo3::create_exception!(
    bayesdepth,
    ModelError,
    BayesDepthError,
    "A weight file that is malformed or does not fit the architecture."
);
pyo3::create_exception!(
    bayesdepth,
    DeviceError,
    BayesDepthError,
    "No adapter, out of GPU memory, a device limit, or another device failure."
);

/// The runtime's error as the Python exception a caller would catch: bad arguments are
/// ValueError, unreadable files OSError, bad weight files ModelError, the device DeviceError.
fn core_err(e: bayesdepth::Error) -> PyErr {
    let text = chain(&e);
    match e.kind() {
        ErrorKind::InvalidInput => PyValueError::new_err(text),
        ErrorKind::InvalidModel => ModelError::new_err(text),
        ErrorKind::Io => PyOSError::new_err(text),
        ErrorKind::NoAdapter
        | ErrorKind::OutOfMemory
        | ErrorKind::DeviceLimit
        | ErrorKind::Device
        | ErrorKind::DeviceLost
        | ErrorKind::Timeout => DeviceError::new_err(text),
        _ => BayesDepthError::new_err(text),
    }
}

fn eval_err(e: bayesdepth_eval::Error) -> PyErr {
    match e {
        bayesdepth_eval::Error::Core(core) => core_err(core),
        bayesdepth_eval::Error::Io { .. } => PyOSError::new_err(chain(&e)),
        other => PyValueError::new_err(chain(&other)),
    }
}

/// An error and its causes on one line, each once, as the CLI prints them.
fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let causes: Vec<String> = std::iter::successors(Some(e), |e| e.source())
        .map(|e| e.to_string())
        .collect();
    causes.join(": ")
}

/// Where a model comes from: a file, or a weight file's bytes.
enum ModelSource {
    Path(PathBuf),
    Bytes(Vec<u8>),
}

impl ModelSource {
    fn extract(item: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(bytes) = item.cast::<PyBytes>() {
            return Ok(ModelSource::Bytes(bytes.as_bytes().to_vec()));
        }
        item.extract::<PathBuf>()
            .map(ModelSource::Path)
            .map_err(|_| {
                PyTypeError::new_err(format!(
                    "models: expected a path, bytes, or a list of them, got {}",
                    type_name(item)
                ))
            })
    }

    fn load(&self, index: usize) -> bayesdepth::Result<CoreModel> {
        match self {
            ModelSource::Path(p) => CoreModel::load(p),
            ModelSource::Bytes(b) => {
                CoreModel::from_bytes(b, Path::new(&format!("<bytes #{index}>")))
            }
        }
    }
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// The model sources of `models` (None: the built-in demo model).
fn model_sources(models: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<ModelSource>> {
    let Some(models) = models else {
        return Ok(Vec::new());
    };
    if let Ok(list) = models.cast::<PyList>() {
        if list.is_empty() {
            return Err(PyValueError::new_err(
                "models: an empty list (give None for the built-in demo model)",
            ));
        }
        return list.iter().map(|m| ModelSource::extract(&m)).collect();
    }
    if let Ok(tuple) = models.cast::<pyo3::types::PyTuple>() {
        return tuple.iter().map(|m| ModelSource::extract(&m)).collect();
    }
    ModelSource::extract(models).map(|m| vec![m])
}

/// An image argument as the runtime's RgbImage: a path is decoded (with the GIL released), an
/// array must be uint8 of shape (H, W, 3).
fn image_arg(py: Python<'_>, image: &Bound<'_, PyAny>) -> PyResult<RgbImage> {
    if image.is_instance_of::<PyString>() || image.hasattr("__fspath__")? {
        let path: PathBuf = image.extract()?;
        return py
            .detach(|| bayesdepth_eval::io::read_rgb(&path))
            .map_err(eval_err);
    }
    let array = image.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!(
            "image: expected a uint8 numpy array of shape (H, W, 3) or a path, got {}",
            type_name(image)
        ))
    })?;
    let shape = array.shape().to_vec();
    let shown = format!(
        "({})",
        shape
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let dtype = array.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<u8>(py)) {
        return Err(PyTypeError::new_err(format!(
            "image: expected a uint8 array of shape (H, W, 3), got dtype {} with shape {shown} \
             (convert floats in [0, 1] with (a * 255).round().astype(np.uint8))",
            dtype.str()?
        )));
    }
    if shape.len() != 3 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "image: expected shape (H, W, 3) of RGB bytes, got {shown}"
        )));
    }
    let (height, width) = (shape[0], shape[1]);
    let too_big = |n: usize| {
        u32::try_from(n)
            .map_err(|_| PyValueError::new_err(format!("image: {width}x{height} is too large")))
    };
    let (w, h) = (too_big(width)?, too_big(height)?);
    let typed: PyReadonlyArray3<'_, u8> = image.extract()?;
    let view = typed.as_array();
    let data = match view.as_slice() {
        Some(s) => s.to_vec(),
        // A strided view (a crop, a flipped or BGR-reversed array): its elements in order.
        None => view.iter().copied().collect(),
    };
    RgbImage::new(w, h, data).map_err(core_err)
}

/// One plane as a float32 (H, W) array.
fn plane<'py>(py: Python<'py>, h: u32, w: u32, v: Vec<f32>) -> PyResult<Bound<'py, PyArray2<f32>>> {
    Array2::from_shape_vec((h as usize, w as usize), v)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| BayesDepthError::new_err(format!("internal: a plane of the wrong size: {e}")))
}

/// Depth and uncertainty of one image.
#[pyclass(module = "bayesdepth", frozen, get_all)]
struct Prediction {
    /// Mean depth in metres, float32 (H, W).
    depth: Py<PyArray2<f32>>,
    /// Epistemic variance (population variance of the samples' depths), m^2.
    epistemic: Py<PyArray2<f32>>,
    /// Aleatoric variance (the mean of the samples' c b^2), m^2.
    aleatoric: Py<PyArray2<f32>>,
    /// Total variance, epistemic + aleatoric, m^2.
    total: Py<PyArray2<f32>>,
    /// Samples averaged: passes for MC dropout, members x passes for an ensemble.
    samples: u32,
    /// Wall-clock seconds: `seconds` for the whole call, `seconds_per_sample`.
    timings: Py<PyDict>,
}

#[pymethods]
impl Prediction {
    /// Writes the files `bayesdepth predict --out OUT` writes for an image of stem `stem`
    /// (OUT/STEM_depth.png, _depth.npy, _epistemic.npy, _aleatoric.npy, _total.npy,
    /// _depth_color.png, _uncertainty_color.png), the same bytes, all of them or none.
    /// Creates `out` where it is missing; returns the paths written.
    fn save(&self, py: Python<'_>, out: PathBuf, stem: &str) -> PyResult<Vec<PathBuf>> {
        eval::save(self, py, out, stem)
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let shape = self.depth.bind(py).shape().to_vec();
        format!(
            "Prediction(shape=({}, {}), samples={}, depth/epistemic/aleatoric/total float32)",
            shape[0], shape[1], self.samples
        )
    }
}

/// MC dropout over one model, or a deep ensemble over several, on a device of its own.
#[pyclass(module = "bayesdepth", frozen)]
struct Predictor {
    /// None after close().
    inner: Mutex<Option<bayesdepth::Session>>,
    ctx: Arc<GpuContext>,
    names: Vec<String>,
    /// The name of its rows in `bayesdepth eval`: the file stem, or `ensemble(N)`.
    name: String,
}

impl Predictor {
    /// Runs `f` on the open predictor.
    fn with<T>(&self, f: impl FnOnce(&mut bayesdepth::Session) -> PyResult<T>) -> PyResult<T> {
        let mut guard = self
            .inner
            .lock()
            .map_err(|_| BayesDepthError::new_err("the predictor failed in another thread"))?;
        let p = guard
            .as_mut()
            .ok_or_else(|| BayesDepthError::new_err("the predictor is closed"))?;
        f(p)
    }
}

#[pymethods]
impl Predictor {
    #[new]
    #[pyo3(signature = (models=None, *, dropout_p=None, dropout_sites=None, aleatoric_c=2.0, adapter=None, batch=None, weights="as-stored", resident=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        models: Option<&Bound<'_, PyAny>>,
        dropout_p: Option<f32>,
        dropout_sites: Option<&Bound<'_, PyAny>>,
        aleatoric_c: f32,
        adapter: Option<String>,
        batch: Option<u32>,
        weights: &str,
        resident: Option<u32>,
    ) -> PyResult<Self> {
        let precision = bayesdepth::WeightPrecision::from_name(weights).map_err(core_err)?;
        let sources = model_sources(models)?;
        let sites = match dropout_sites {
            None => None,
            Some(s) => Some(sites_arg(s)?),
        };
        if resident == Some(0) {
            return Err(PyValueError::new_err(
                "resident: expected at least 1 member's weights on the device, got 0",
            ));
        }
        if batch == Some(0) {
            return Err(PyValueError::new_err(
                "batch: expected at least 1 sample per dispatch, got 0",
            ));
        }
        let config = ModelConfig::default()
            .with_aleatoric_c(aleatoric_c)
            .with_dropout_p(dropout_p)
            .with_dropout_sites(sites)
            .with_batch(batch)
            .with_weights(precision)
            .with_resident(resident);
        py.detach(move || {
            let models = if sources.is_empty() {
                vec![CoreModel::demo()?]
            } else {
                sources
                    .iter()
                    .enumerate()
                    .map(|(i, s)| s.load(i))
                    .collect::<bayesdepth::Result<Vec<_>>>()?
            };
            // The environment's options (as the CLI reads them), the pipelines compiled on one
            // thread per core unless BAYESDEPTH_COMPILE_THREADS says.
            let mut options = ContextOptions::default()
                .with_compile_threads_per_core()
                .with_env()?;
            if let Some(name) = adapter {
                options = options.with_adapter(name);
            }
            let ctx = Arc::new(GpuContext::new(options)?);
            let names = models
                .iter()
                .map(|m| m.path.display().to_string())
                .collect();
            let name = bayesdepth_eval::metrics::model_name(&models);
            let inner = Arc::new(GpuModel::new(ctx.clone(), &models, config)?).session()?;
            Ok(Predictor {
                inner: Mutex::new(Some(inner)),
                ctx,
                names,
                name,
            })
        })
        .map_err(core_err)
    }

    /// Depth and uncertainty of `image` from `passes` samples (MC dropout) or `passes` per
    /// member (an ensemble), dropout masks from `seed`; with `budget_ms` or
    /// `until_converged`, MC dropout that stops early in whole batches (`samples` says how
    /// many ran).
    #[pyo3(signature = (image, *, passes=16, seed=0, budget_ms=None, until_converged=None))]
    fn predict(
        &self,
        py: Python<'_>,
        image: &Bound<'_, PyAny>,
        passes: u32,
        seed: u64,
        budget_ms: Option<f64>,
        until_converged: Option<f32>,
    ) -> PyResult<Prediction> {
        let mut opts = RunOptions::new(passes).with_seed(seed);
        if let Some(ms) = budget_ms {
            opts = opts
                .with_budget_ms(ms)
                .map_err(|e| PyValueError::new_err(format!("budget_ms: {e}")))?;
        }
        if let Some(tol) = until_converged {
            opts = opts.with_until_converged(tol);
        }
        let rgb = image_arg(py, image)?;
        let (p, seconds) = py.detach(|| {
            self.with(|pred| {
                let start = Instant::now();
                let p = pred.predict(&rgb, opts).map_err(core_err)?;
                Ok((p, start.elapsed().as_secs_f64()))
            })
        })?;
        let timings = PyDict::new(py);
        timings.set_item("seconds", seconds)?;
        timings.set_item("seconds_per_sample", seconds / f64::from(p.samples.max(1)))?;
        let (h, w) = (p.height, p.width);
        Ok(Prediction {
            depth: plane(py, h, w, p.depth)?.unbind(),
            epistemic: plane(py, h, w, p.epistemic)?.unbind(),
            aleatoric: plane(py, h, w, p.aleatoric)?.unbind(),
            total: plane(py, h, w, p.total)?.unbind(),
            samples: p.samples,
            timings: timings.unbind(),
        })
    }

    /// The device and how the runtime is laid over it.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = self.ctx.adapter_info();
        let d = PyDict::new(py);
        d.set_item("adapter", &info.name)?;
        d.set_item("backend", format!("{:?}", info.backend))?;
        d.set_item("device_type", format!("{:?}", info.device_type))?;
        d.set_item(
            "driver",
            format!("{} {}", info.driver, info.driver_info)
                .trim()
                .to_string(),
        )?;
        d.set_item("profile", json_value(py, &self.ctx.profile())?)?;
        d.set_item("conv", json_value(py, &self.ctx.conv_geometry())?)?;
        d.set_item("models", &self.names)?;
        d.set_item("name", &self.name)?;
        self.with(|p| {
            let drop = p.dropout();
            let dropout = PyDict::new(py);
            dropout.set_item("variant", &drop.variant)?;
            dropout.set_item("sites", drop.sites.iter().copied().collect::<Vec<u32>>())?;
            dropout.set_item("p", drop.p)?;
            dropout.set_item("mode", format!("{:?}", drop.mode).to_lowercase())?;
            d.set_item("dropout", dropout)?;
            d.set_item("members", p.model().member_count())?;
            d.set_item("resident_members", p.model().resident_members())?;
            d.set_item("batch", p.model().batch())?;
            Ok(())
        })?;
        Ok(d)
    }

    /// GPU memory held, in bytes by class, and their total.
    fn memory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.with(|p| Ok(p.memory()))?;
        let d = PyDict::new(py);
        d.set_item("weights", m.weights)?;
        d.set_item("activations", m.activations)?;
        d.set_item("input_textures", m.input_textures)?;
        d.set_item("winograd", m.winograd)?;
        d.set_item("accumulators", m.accumulators)?;
        d.set_item("staging", m.staging)?;
        d.set_item("uniforms", m.uniforms)?;
        d.set_item("total", m.total())?;
        Ok(d)
    }

    /// Frees the GPU resources now; the predictor refuses work afterwards.
    fn close(&self) -> PyResult<()> {
        let mut guard = self
            .inner
            .lock()
            .map_err(|_| BayesDepthError::new_err("the predictor failed in another thread"))?;
        guard.take();
        Ok(())
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_exc))]
    fn __exit__(&self, _exc: &Bound<'_, pyo3::types::PyTuple>) -> PyResult<bool> {
        self.close()?;
        Ok(false)
    }

    fn __repr__(&self) -> String {
        format!(
            "Predictor(models={:?}, adapter={:?})",
            self.names,
            self.ctx.adapter_info().name
        )
    }
}

/// dropout_sites: a variant name, "none", or a list of site ids.
fn sites_arg(sites: &Bound<'_, PyAny>) -> PyResult<Vec<u32>> {
    if let Ok(name) = sites.extract::<String>() {
        if name.eq_ignore_ascii_case("none") {
            return Ok(Vec::new());
        }
        return bayesdepth::diagnostics::variant_sites(&name).ok_or_else(|| {
            PyValueError::new_err(format!(
                "dropout_sites: `{name}` is no variant ({})",
                bayesdepth::meta::VARIANTS.join(", ")
            ))
        });
    }
    sites.extract::<Vec<u32>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "dropout_sites: expected a variant name or a list of site ids, got {}",
            type_name(sites)
        ))
    })
}

/// A serde value as the Python object json.loads makes of it.
fn json_value<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| BayesDepthError::new_err(format!("internal: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// What a weight file holds, without a device.
#[pyclass(module = "bayesdepth", frozen)]
struct Model;

#[pymethods]
impl Model {
    /// The metadata and widths of a weight file (a path or bytes; None: the built-in demo
    /// model), as a dict.
    #[staticmethod]
    #[pyo3(signature = (model=None))]
    fn inspect<'py>(
        py: Python<'py>,
        model: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let source = model.map(ModelSource::extract).transpose()?;
        let m = py
            .detach(move || match source {
                None => CoreModel::demo(),
                Some(s) => s.load(0),
            })
            .map_err(core_err)?;
        let meta = &m.meta;
        let d = PyDict::new(py);
        d.set_item("path", m.path.display().to_string())?;
        d.set_item("file_bytes", m.file_bytes)?;
        d.set_item("stored_dtype", m.stored_dtype.to_string())?;
        d.set_item("members", m.member_count())?;
        d.set_item("encoder_widths", m.widths.enc.to_vec())?;
        d.set_item("decoder_widths", m.widths.dec.to_vec())?;
        d.set_item("height", meta.height)?;
        d.set_item("width", meta.width)?;
        d.set_item("mean", meta.mean.to_vec())?;
        d.set_item("std", meta.std.to_vec())?;
        d.set_item("depth_activation", format!("{:?}", meta.depth))?;
        d.set_item("scale_activation", format!("{:?}", meta.scale))?;
        d.set_item("max_depth_m", meta.max_depth_m)?;
        let dropout = PyDict::new(py);
        dropout.set_item("variant", &meta.dropout.variant)?;
        dropout.set_item(
            "sites",
            meta.dropout.sites.iter().copied().collect::<Vec<u32>>(),
        )?;
        dropout.set_item("p", meta.dropout.p)?;
        dropout.set_item("mode", format!("{:?}", meta.dropout.mode).to_lowercase())?;
        d.set_item("dropout", dropout)?;
        d.set_item("parameters_per_member", m.param_count())?;
        Ok(d)
    }
}

#[pymodule]
#[pyo3(name = "_native")]
fn bayesdepth_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Predictor>()?;
    m.add_class::<Prediction>()?;
    m.add_class::<Model>()?;
    m.add_class::<eval::Dataset>()?;
    m.add_class::<eval::EvalAccumulator>()?;
    m.add_function(wrap_pyfunction!(eval::adapters, m)?)?;
    m.add_function(wrap_pyfunction!(eval::lavapipe_env, m)?)?;
    m.add("BayesDepthError", m.py().get_type::<BayesDepthError>())?;
    m.add("ModelError", m.py().get_type::<ModelError>())?;
    m.add("DeviceError", m.py().get_type::<DeviceError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
