//! Integration tests of the metrics (whole and merged from parts) and ICP against numpy and
//! Open3D fixtures (one binary).

mod icp;
mod merge;
mod metrics;
