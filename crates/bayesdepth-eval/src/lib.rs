//! bayesdepth-eval: what is built around predictions rather than into them. The paper's depth
//! and uncertainty metrics (`metrics`), pseudo-RGBD ICP (`icp`) and the file formats the tool
//! reads and writes (`io`: images, npy, PNG outputs, PLY, the dataset folder). Pure CPU code,
//! f64 where precision matters; it never touches the GPU.

mod error;
pub mod icp;
pub mod io;
pub mod metrics;

pub use error::{Error, Result};
