//! Integration tests, one binary with a module per area. GPU tests run on whatever adapter
//! `GpuContext::new` finds with the environment's options (lavapipe in CI). Without one they say so loudly and return; with
//! `BAYESDEPTH_REQUIRE_GPU=1` (set by .ci/run) they fail instead.

mod anytime;
mod arch;
mod bayes;
mod common;
mod kernels;
mod limits;
mod network;
mod philox;
mod session;
mod shaders;
mod weights;
mod winograd;
