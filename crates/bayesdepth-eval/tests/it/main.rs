//! Integration tests of the metrics and ICP against numpy and Open3D fixtures (one binary).

mod icp;
mod metrics;
