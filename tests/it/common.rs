//! Helpers shared by the integration tests.

use bayesdepth::GpuContext;

/// A device, or None (with a loud message) where there is no adapter. Panics when
/// `BAYESDEPTH_REQUIRE_GPU=1`, so that CI cannot pass by skipping.
pub fn gpu() -> Option<GpuContext> {
    match GpuContext::new() {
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

pub use bayesdepth_testkit::*;
