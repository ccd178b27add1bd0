//! The network as a plan of kernel launches for one input size (`plan`), and the executor
//! that binds the plan to GPU buffers and records it (`executor`). The plan knows shapes,
//! lifetimes and buffer reuse; the executor knows buffers and kernels; neither knows WGSL.

pub mod executor;
pub mod plan;

pub use executor::{prepare_pipelines, HostMember, MemberNet, MemberWeights, Workspace};
#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use plan::{OpKind, Plan};
