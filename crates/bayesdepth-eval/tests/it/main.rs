//! Integration tests of the metrics and ICP against numpy and Open3D fixtures (one binary).

#[allow(dead_code)]
#[path = "../../../../tests/it/common.rs"]
mod common;
mod icp;
mod metrics;
