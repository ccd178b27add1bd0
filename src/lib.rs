//! bayesdepth: Bayesian single-view depth (MC dropout and deep ensembles) on the GPU through
//! wgpu compute shaders. See README.md for use and ARCHITECTURE.md for the data flow.

pub mod error;
pub mod gpu;
pub mod kernels;

pub use error::{Error, Result};
pub use gpu::{GpuContext, RowLoads};
pub mod bayes;
pub mod graph;
pub mod icp;
pub mod io;
pub mod metrics;
pub mod model;

pub use bayes::{Prediction, Predictor, PredictorConfig, RunOptions};
pub use io::RgbImage;
pub use model::Model;
