//! Helpers shared by the integration tests.

use std::sync::Arc;

use bayesdepth::{ContextOptions, GpuContext, GpuModel, Model, ModelConfig, Session};

/// The options the environment asks for (CI reruns the tests with `BAYESDEPTH_CONV_PATH` and
/// `LP_NATIVE_VECTOR_WIDTH` set).
pub fn options() -> ContextOptions {
    ContextOptions::from_env().expect("the environment's bayesdepth variables are valid")
}

/// A device, or None (with a loud message) where there is no adapter. Panics when
/// `BAYESDEPTH_REQUIRE_GPU=1`, so that CI cannot pass by skipping.
pub fn gpu() -> Option<GpuContext> {
    match GpuContext::new(options()) {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            if std::env::var("BAYESDEPTH_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("BAYESDEPTH_REQUIRE_GPU=1 but no gpu context: {e}");
            }
            eprintln!("!!! GPU TEST SKIPPED: no adapter ({e}); set BAYESDEPTH_REQUIRE_GPU=1 to fail instead");
            None
        }
    }
}

/// `models` on `ctx` and one session on them.
pub fn session(
    ctx: Arc<GpuContext>,
    models: &[Model],
    config: ModelConfig,
) -> bayesdepth::Result<Session> {
    Arc::new(GpuModel::new(ctx, models, config)?).session()
}

pub use bayesdepth_testkit::*;
