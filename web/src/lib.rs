//! The browser build's JavaScript API (wasm-bindgen): the core's async predictor over the
//! page's WebGPU device, the image decoded and the planes coloured by bayesdepth-eval exactly
//! as the CLI decodes and colours them. web/app.js is the page that uses it.
//!
//! ```js
//! const p = await WebPredictor.create();              // the built-in demo model
//! const r = await p.predict(fileBytes, "room.png", 4, 7);
//! r.depth; r.epistemic; r.aleatoric; r.total;          // Float32Array, H*W, row-major
//! // An ensemble file with one member's weights on the device at a time, f32 weights:
//! const e = await WebPredictor.create(ensembleBytes, "f32", 1);
//! // Anytime MC dropout: at most 64 passes, as many as 2 s hold, or until the deviation settles:
//! const a = await p.predict(fileBytes, "room.png", 64, 7, 2000, 0.01);
//! a.samples;                                          // the passes that ran
//! ```

use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

use std::time::Duration;

use bayesdepth::{
    ContextOptions, GpuContext, GpuModel, Model, ModelConfig, Prediction, RunOptions, Session,
    WeightPrecision, Winograd,
};
use wasm_bindgen::prelude::*;

/// Panics (bugs) go to the console with their message instead of a bare `unreachable`.
#[wasm_bindgen(start)]
pub fn start() {
    std::panic::set_hook(Box::new(|info| {
        web_sys::console::error_1(&format!("bayesdepth panicked: {info}").into());
    }));
}

/// The error and its causes, each its own words ("a: b: c"), as the page shows it.
fn js_err(e: impl std::error::Error) -> JsError {
    let causes: Vec<String> =
        std::iter::successors(Some(&e as &dyn std::error::Error), |e| e.source())
            .map(|e| e.to_string())
            .collect();
    JsError::new(&causes.join(": "))
}

/// A message of the page's own.
fn js_msg(message: impl std::fmt::Display) -> JsError {
    JsError::new(&message.to_string())
}

/// MC dropout (or an ensemble) on the page's WebGPU adapter.
#[wasm_bindgen]
pub struct WebPredictor {
    /// None while a prediction has it (a second one at the same time is refused).
    inner: Rc<RefCell<Option<Session>>>,
    ctx: Arc<GpuContext>,
    model: String,
    /// The weights' precision asked for ("as-stored", "f32", "f16").
    weights: String,
}

#[wasm_bindgen]
impl WebPredictor {
    /// Opens the browser's WebGPU adapter and builds a predictor over `model`, a safetensors
    /// file's bytes (undefined: the built-in demo model; a file may hold an ensemble's
    /// members). `weights` is the precision the kernels read the weights in: "as-stored"
    /// (undefined), "f32" or "f16", as the CLI's `--weights`. `resident`, for an ensemble,
    /// keeps that many members' weights on the device and streams the others in per image
    /// (undefined: all resident), as the CLI's `--resident`. `winograd` runs the 3x3
    /// stride-1 convs as Winograd convs: "off", "f2" or "f4" (undefined: the device's
    /// choice), as `BAYESDEPTH_WINOGRAD` does for the CLI. Rejects with a message that names
    /// what failed: no WebGPU, a model that does not load, a bad option, a device error.
    pub async fn create(
        model: Option<Vec<u8>>,
        weights: Option<String>,
        resident: Option<u32>,
        winograd: Option<String>,
    ) -> Result<WebPredictor, JsError> {
        let mut options = ContextOptions::default();
        if let Some(name) = &winograd {
            options = options.with_winograd(Winograd::from_name(name).map_err(js_err)?);
        }
        let weights = weights.unwrap_or_else(|| "as-stored".to_string());
        let precision = WeightPrecision::from_name(&weights).map_err(js_err)?;
        let (model, name) = match model {
            Some(bytes) => (
                Model::from_bytes(&bytes, Path::new("the chosen model")).map_err(js_err)?,
                "the chosen model".to_string(),
            ),
            None => (
                Model::demo().map_err(js_err)?,
                bayesdepth::DEMO_MODEL_NAME.to_string(),
            ),
        };
        // The core's API shares the context through an Arc; the web has one thread, on which
        // the context (holding the pending error scopes) stays.
        #[allow(clippy::arc_with_non_send_sync)]
        let ctx = Arc::new(GpuContext::new_async(options).await.map_err(js_err)?);
        #[allow(clippy::arc_with_non_send_sync)]
        let model = Arc::new(
            GpuModel::new_async(
                ctx.clone(),
                &[model],
                ModelConfig::default()
                    .with_weights(precision)
                    .with_resident(resident),
            )
            .await
            .map_err(js_err)?,
        );
        let mut inner = model.session_async().await.map_err(js_err)?;
        // The browser has no clock of the standard library's: budgets read the page's.
        inner.set_clock(|| Duration::from_secs_f64(js_sys::Date::now() / 1e3));
        Ok(WebPredictor {
            inner: Rc::new(RefCell::new(Some(inner))),
            ctx,
            model: name,
            weights,
        })
    }

    /// The adapter, its profile, the conv geometry the kernels took, the model and the
    /// batch, as JSON.
    pub fn info(&self) -> Result<String, JsError> {
        let info = self.ctx.adapter_info();
        let guard = self.inner.borrow();
        let p = guard
            .as_ref()
            .ok_or_else(|| js_msg("a prediction is running"))?;
        let d = p.dropout();
        let memory = p.memory();
        let model = p.model();
        serde_json::to_string(&serde_json::json!({
            "adapter": info.name,
            "backend": format!("{:?}", info.backend),
            "device_type": format!("{:?}", info.device_type),
            "profile": self.ctx.profile(),
            "conv": self.ctx.conv_geometry(),
            "model": self.model,
            "dropout": { "variant": d.variant, "p": d.p, "sites": d.sites.len() },
            "batch": model.batch(),
            "members": model.member_count(),
            "resident_members": model.resident_members(),
            "weights": self.weights,
            "memory": { "weights": memory.weights, "total": memory.total() },
            "limits": {
                "max_storage_buffer_binding_size": self.ctx.limits().max_storage_buffer_binding_size,
                "max_compute_workgroup_storage_size": self.ctx.limits().max_compute_workgroup_storage_size,
                "max_compute_invocations_per_workgroup": self.ctx.limits().max_compute_invocations_per_workgroup,
                "max_storage_buffers_per_shader_stage": self.ctx.limits().max_storage_buffers_per_shader_stage,
            },
        }))
        .map_err(js_err)
    }

    /// Decodes `image` (a PNG or JPEG file's bytes; `name` names it in errors) and predicts
    /// depth and uncertainty from `passes` MC dropout passes (each member's, for an
    /// ensemble) with the masks of `seed`. With `budget_ms` or `until_converged` it is an
    /// anytime prediction, as the CLI's `--budget-ms` and `--until-converged`: at most
    /// `passes`, stopping in whole batches once one more would end past the budget or the
    /// per-pixel standard deviation has settled within the tolerance; the result's `samples`
    /// says how many ran, and its planes are those of `passes` set to that count. Resolves to
    /// a [`WebPrediction`]; rejects with the reason (an unreadable image, zero passes, a bad
    /// budget or tolerance, an ensemble with a budget, a device error, a prediction already
    /// running).
    pub fn predict(
        &self,
        image: Vec<u8>,
        name: String,
        passes: u32,
        seed: u32,
        budget_ms: Option<f64>,
        until_converged: Option<f32>,
    ) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let mut opts = RunOptions::new(passes).with_seed(u64::from(seed));
            if let Some(ms) = budget_ms {
                opts = opts.with_budget_ms(ms).map_err(js_err)?;
            }
            if let Some(tol) = until_converged {
                opts = opts.with_until_converged(tol);
            }
            let rgb = bayesdepth_eval::io::decode_rgb(&image, Path::new(&name)).map_err(js_err)?;
            let mut predictor = inner
                .borrow_mut()
                .take()
                .ok_or_else(|| js_msg("a prediction is already running"))?;
            let start = js_sys::Date::now();
            let result = predictor.predict_async(&rgb, opts).await;
            *inner.borrow_mut() = Some(predictor);
            let p = result.map_err(js_err)?;
            let seconds = (js_sys::Date::now() - start) / 1000.0;
            Ok(WebPrediction {
                p,
                rgb: rgb.data,
                seconds,
            }
            .into())
        })
    }
}

/// A colour bar `width` pixels wide and one high (RGBA), low values on the left: the colour
/// map of [`WebPrediction::colored`].
#[wasm_bindgen]
pub fn colorbar(width: u32) -> Vec<u8> {
    let n = width.max(2);
    (0..n)
        .flat_map(|i| {
            let [r, g, b] = bayesdepth_eval::io::png::colormap(i as f32 / (n - 1) as f32);
            [r, g, b, 255]
        })
        .collect()
}

/// Colours of one plane for a canvas (RGBA) and the value range the colours span.
#[wasm_bindgen]
pub struct ColorPlane {
    rgba: Vec<u8>,
    min: f32,
    max: f32,
}

#[wasm_bindgen]
impl ColorPlane {
    #[wasm_bindgen(getter)]
    pub fn rgba(&self) -> Vec<u8> {
        self.rgba.clone()
    }
    #[wasm_bindgen(getter)]
    pub fn min(&self) -> f32 {
        self.min
    }
    #[wasm_bindgen(getter)]
    pub fn max(&self) -> f32 {
        self.max
    }
}

fn rgba(rgb: &[u8]) -> Vec<u8> {
    rgb.chunks_exact(3)
        .flat_map(|c| [c[0], c[1], c[2], 255])
        .collect()
}

/// One prediction: the four planes (the CLI's npy files), the input and colour maps.
#[wasm_bindgen]
pub struct WebPrediction {
    p: Prediction,
    rgb: Vec<u8>,
    seconds: f64,
}

#[wasm_bindgen]
impl WebPrediction {
    #[wasm_bindgen(getter)]
    pub fn width(&self) -> u32 {
        self.p.width
    }
    #[wasm_bindgen(getter)]
    pub fn height(&self) -> u32 {
        self.p.height
    }
    /// Samples averaged (the passes).
    #[wasm_bindgen(getter)]
    pub fn samples(&self) -> u32 {
        self.p.samples
    }
    /// Wall-clock seconds of the prediction (upload, passes, readback).
    #[wasm_bindgen(getter)]
    pub fn seconds(&self) -> f64 {
        self.seconds
    }
    /// Mean depth, metres.
    #[wasm_bindgen(getter)]
    pub fn depth(&self) -> Vec<f32> {
        self.p.depth.clone()
    }
    /// Epistemic variance, m^2.
    #[wasm_bindgen(getter)]
    pub fn epistemic(&self) -> Vec<f32> {
        self.p.epistemic.clone()
    }
    /// Aleatoric variance, m^2.
    #[wasm_bindgen(getter)]
    pub fn aleatoric(&self) -> Vec<f32> {
        self.p.aleatoric.clone()
    }
    /// Total variance, m^2.
    #[wasm_bindgen(getter)]
    pub fn total(&self) -> Vec<f32> {
        self.p.total.clone()
    }
    /// The decoded input (EXIF orientation applied), RGBA.
    #[wasm_bindgen(getter)]
    pub fn input_rgba(&self) -> Vec<u8> {
        rgba(&self.rgb)
    }
    /// `plane` in colour, with its range: "depth" (metres), or "total", "epistemic" or
    /// "aleatoric" as standard deviations (metres), coloured as the CLI colours its PNGs.
    pub fn colored(&self, plane: &str) -> Result<ColorPlane, JsError> {
        let std = |v: &[f32]| v.iter().map(|x| x.max(0.0).sqrt()).collect::<Vec<f32>>();
        let values = match plane {
            "depth" => self.p.depth.clone(),
            "total" => std(&self.p.total),
            "epistemic" => std(&self.p.epistemic),
            "aleatoric" => std(&self.p.aleatoric),
            other => {
                return Err(js_msg(format!(
                    "no plane `{other}` (depth, total, epistemic, aleatoric)"
                )))
            }
        };
        let (rgb, min, max) = bayesdepth_eval::io::png::colorize(&values);
        Ok(ColorPlane {
            rgba: rgba(&rgb),
            min,
            max,
        })
    }
    /// The share of the total variance that is epistemic, over the image (sum over sum).
    #[wasm_bindgen(getter)]
    pub fn epistemic_share(&self) -> f64 {
        let e: f64 = self.p.epistemic.iter().map(|&v| f64::from(v)).sum();
        let t: f64 = self.p.total.iter().map(|&v| f64::from(v)).sum();
        if t > 0.0 {
            e / t
        } else {
            0.0
        }
    }
}
