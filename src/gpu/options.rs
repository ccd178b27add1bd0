//! [`ContextOptions`]: everything a [`GpuContext`](super::GpuContext) can be told, as a type.
//! The library reads no environment variable on its own; [`ContextOptions::from_env`] is the
//! one place that does, for callers (the CLI, the Python package, the tests) that ask it to,
//! beside `lavapipe_env`, which looks whether the driver's width and threads are set.

use super::context::{check_pixels, named, ConvPath, ConvReads, RegisterTile, Winograd};
use crate::{Error, Result};

/// The environment variable [`ContextOptions::from_env`] reads the adapter name from.
pub const ADAPTER_ENV: &str = "WGPU_ADAPTER_NAME";

/// The environment variable [`ContextOptions::from_env`] reads a forced [`ConvPath`] from
/// (`per-lane`, `subgroup`, `tiled`).
pub const CONV_PATH_ENV: &str = "BAYESDEPTH_CONV_PATH";

/// The environment variable [`ContextOptions::from_env`] reads forced [`ConvReads`] from
/// (`storage`, `texture`).
pub const CONV_READS_ENV: &str = "BAYESDEPTH_CONV_READS";

/// The environment variable [`ContextOptions::from_env`] reads forced pixels a lane of the
/// direct conv paths from (`16`, `32`, `64`).
pub const CONV_PIXELS_ENV: &str = "BAYESDEPTH_CONV_PIXELS";

/// The environment variable [`ContextOptions::from_env`] reads forced [`Winograd`] convs
/// from (`off`, `f2`, `f4`, `auto`).
pub const WINOGRAD_ENV: &str = "BAYESDEPTH_WINOGRAD";

/// The environment variable [`ContextOptions::from_env`] reads a forced [`RegisterTile`] of
/// the tiled path from (`4x4`, `4x8`, `8x4`, `8x8`).
pub const REGISTER_TILE_ENV: &str = "BAYESDEPTH_REGISTER_TILE";

/// The environment variable that, set to `portable`, makes [`ContextOptions::from_env`] ask
/// for the portable Philox generator.
pub const PHILOX_ENV: &str = "BAYESDEPTH_PHILOX";

/// The environment variable [`ContextOptions::from_env`] reads the pipeline compile threads
/// from (a count, or `auto` for one per core).
pub const COMPILE_THREADS_ENV: &str = "BAYESDEPTH_COMPILE_THREADS";

/// How a [`GpuContext`](super::GpuContext) is made. Start from [`ContextOptions::default`]
/// (the best adapter, its own conv path, no extra threads) and change what differs with the
/// `with_` methods, or read the environment with [`ContextOptions::from_env`].
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct ContextOptions {
    /// The first adapter whose name contains this (case-insensitive) or whose PCI bus id
    /// (`0000:01:00.0`, [`GpuContext::adapters`](super::GpuContext::adapters)) it is; None: the best one
    /// (a discrete GPU before an integrated one before a virtual one before a CPU adapter).
    /// Ignored by [`GpuContext::from_device`](super::GpuContext::from_device).
    pub adapter: Option<String>,
    /// The wgpu backends to look for adapters in (default all).
    pub backends: wgpu::Backends,
    /// The conv kernel to run instead of the device's choice (refused where it cannot run).
    pub conv_path: Option<ConvPath>,
    /// Where the direct conv paths read instead of the device's choice (the tiled path always
    /// reads buffers).
    pub conv_reads: Option<ConvReads>,
    /// Output pixels a lane of the direct conv paths computes instead of the device's choice
    /// (16, 32 or 64; [`ConvGeometry::pixels`](super::ConvGeometry::pixels)).
    pub conv_pixels: Option<u32>,
    /// Whether the 3x3 stride-1 convs run as Winograd convolutions instead of the device's
    /// choice.
    pub winograd: Option<Winograd>,
    /// The tiled path's register tile instead of the device's choice (refused where the
    /// device's workgroup storage cannot hold its tiles; the direct paths ignore it).
    pub register_tile: Option<RegisterTile>,
    /// Keep the Philox generator in 32-bit words on devices with 64-bit integers too (the same
    /// bits; to compare the two generators).
    pub portable_philox: bool,
    /// The limits to request. None (default): WebGPU's defaults, raised to the adapter's own
    /// for the bindings, buffers, textures and workgroups, up to what the largest image the
    /// runtime takes on the device needs ([`DEVICE_BINDING_BYTES`]). Ignored by `from_device`,
    /// which takes the host's device as it is.
    pub limits: Option<wgpu::Limits>,
    /// Threads that compile the conv pipelines when a model is loaded: 1 (default) compiles
    /// them on the calling thread and spawns none; more shortens a cold start on a multi-core
    /// CPU adapter (lavapipe), where most of it is naga and the driver compiling shaders.
    pub compile_threads: usize,
}

/// The largest storage binding and buffer a context of its own requests: the output planes of
/// an 8192 x 8192 image (4 f32 planes). Larger images are resized on the host.
pub const DEVICE_BINDING_BYTES: u64 = 1 << 30;

impl Default for ContextOptions {
    fn default() -> Self {
        Self {
            adapter: None,
            backends: wgpu::Backends::all(),
            conv_path: None,
            conv_reads: None,
            conv_pixels: None,
            winograd: None,
            register_tile: None,
            portable_philox: false,
            limits: None,
            compile_threads: 1,
        }
    }
}

impl ContextOptions {
    /// The options the environment asks for over the defaults: `Self::default().with_env()`.
    pub fn from_env() -> Result<Self> {
        Self::default().with_env()
    }

    /// These options with what the environment asks for in their place, where it says
    /// anything (an unset or empty variable keeps the option): `WGPU_ADAPTER_NAME`,
    /// `WGPU_BACKEND`, `BAYESDEPTH_CONV_PATH`, `BAYESDEPTH_CONV_READS`, `BAYESDEPTH_CONV_PIXELS`,
    /// `BAYESDEPTH_WINOGRAD`, `BAYESDEPTH_REGISTER_TILE`, `BAYESDEPTH_PHILOX=portable` and `BAYESDEPTH_COMPILE_THREADS` (a count or `auto`). A
    /// value none of them takes is an error naming the variable.
    pub fn with_env(self) -> Result<Self> {
        let var = |name: &str| {
            std::env::var(name)
                .ok()
                .map(|v| v.trim().to_string())
                .filter(|v| !v.is_empty())
        };
        let mut options = self;
        if let Some(name) = var(ADAPTER_ENV) {
            options.adapter = Some(name);
        }
        if let Some(backends) = wgpu::Backends::from_env() {
            options.backends = backends;
        }
        if let Some(name) = var(CONV_PATH_ENV) {
            options.conv_path = Some(named(&ConvPath::NAMES, CONV_PATH_ENV, &name)?);
        }
        if let Some(name) = var(CONV_READS_ENV) {
            options.conv_reads = Some(named(&ConvReads::NAMES, CONV_READS_ENV, &name)?);
        }
        if let Some(value) = var(CONV_PIXELS_ENV) {
            let pixels = value
                .parse()
                .ok()
                .filter(|&p| check_pixels(p).is_ok())
                .ok_or_else(|| {
                    Error::invalid(CONV_PIXELS_ENV, format!("`{value}` is none of 16, 32, 64"))
                })?;
            options.conv_pixels = Some(pixels);
        }
        if let Some(name) = var(WINOGRAD_ENV) {
            options.winograd = Some(named(&Winograd::NAMES, WINOGRAD_ENV, &name)?);
        }
        if let Some(name) = var(REGISTER_TILE_ENV) {
            options.register_tile = Some(named(&RegisterTile::NAMES, REGISTER_TILE_ENV, &name)?);
        }
        if let Some(value) = var(PHILOX_ENV) {
            if value != "portable" {
                return Err(Error::invalid(
                    PHILOX_ENV,
                    format!("`{value}` is not `portable` (unset it for the device's own generator)"),
                ));
            }
            options.portable_philox = true;
        }
        if let Some(value) = var(COMPILE_THREADS_ENV) {
            options.compile_threads = match value.as_str() {
                "auto" => cores(),
                n => n.parse().ok().filter(|&n| n >= 1).ok_or_else(|| {
                    Error::invalid(
                        COMPILE_THREADS_ENV,
                        format!("expected a count of at least 1 or `auto`, got `{n}`"),
                    )
                })?,
            };
        }
        Ok(options)
    }

    /// The first adapter whose name contains `name` (case-insensitive) or whose PCI bus id
    /// it is.
    pub fn with_adapter(mut self, name: impl Into<String>) -> Self {
        self.adapter = Some(name.into());
        self
    }

    /// The backends adapters are looked for in.
    pub fn with_backends(mut self, backends: wgpu::Backends) -> Self {
        self.backends = backends;
        self
    }

    /// Runs `path` instead of the device's choice of conv kernel.
    pub fn with_conv_path(mut self, path: ConvPath) -> Self {
        self.conv_path = Some(path);
        self
    }

    /// Reads the direct conv paths' weights and inputs through `reads`.
    pub fn with_conv_reads(mut self, reads: ConvReads) -> Self {
        self.conv_reads = Some(reads);
        self
    }

    /// Runs the 3x3 stride-1 convs as `winograd` says instead of the device's choice.
    pub fn with_winograd(mut self, winograd: Winograd) -> Self {
        self.winograd = Some(winograd);
        self
    }

    /// `tile` as the tiled path's register tile instead of the device's choice.
    pub fn with_register_tile(mut self, tile: RegisterTile) -> Self {
        self.register_tile = Some(tile);
        self
    }

    /// `pixels` output pixels a lane of the direct conv paths (16, 32 or 64; checked when the
    /// context is made).
    pub fn with_conv_pixels(mut self, pixels: u32) -> Self {
        self.conv_pixels = Some(pixels);
        self
    }

    /// The portable Philox generator (32-bit words only).
    pub fn with_portable_philox(mut self, portable: bool) -> Self {
        self.portable_philox = portable;
        self
    }

    /// Requests `limits` instead of the adapter's.
    pub fn with_limits(mut self, limits: wgpu::Limits) -> Self {
        self.limits = Some(limits);
        self
    }

    /// Compiles pipelines on one thread per core.
    pub fn with_compile_threads_per_core(self) -> Self {
        self.with_compile_threads(cores())
    }

    /// Compiles pipelines on `threads` threads (at least 1).
    pub fn with_compile_threads(mut self, threads: usize) -> Self {
        self.compile_threads = threads.max(1);
        self
    }
}

/// The cores this process may run on (1 where that is unknown).
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The limits a context of its own requests on an adapter with `adapter`'s limits: WebGPU's
/// defaults, raised to the adapter's own for what the runtime's sizes depend on, the bindings
/// and buffers up to [`DEVICE_BINDING_BYTES`].
pub(crate) fn requested_limits(adapter: &wgpu::Limits) -> wgpu::Limits {
    let base = wgpu::Limits::default();
    let mut limits = base.clone();
    limits.max_storage_buffer_binding_size = base
        .max_storage_buffer_binding_size
        .max(adapter.max_storage_buffer_binding_size.min(DEVICE_BINDING_BYTES));
    limits.max_buffer_size = base
        .max_buffer_size
        .max(adapter.max_buffer_size.min(DEVICE_BINDING_BYTES));
    // The rest up to the adapter's own.
    macro_rules! raise {
        ($($limit:ident),*) => {
            $(limits.$limit = base.$limit.max(adapter.$limit);)*
        };
    }
    raise!(
        max_texture_dimension_2d,
        max_compute_workgroup_storage_size,
        max_compute_invocations_per_workgroup,
        max_compute_workgroup_size_x,
        max_compute_workgroups_per_dimension
    );
    // What the adapter lacks it cannot be given (a downlevel adapter below the defaults).
    limits.or_worse_values_from(adapter)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn own_devices_request_the_adapters_limits_up_to_what_the_runtime_needs() {
        let big = wgpu::Limits {
            max_storage_buffer_binding_size: 80 << 30,
            max_buffer_size: 80 << 30,
            max_texture_dimension_2d: 32768,
            max_compute_workgroup_storage_size: 49152,
            max_compute_invocations_per_workgroup: 1024,
            max_compute_workgroup_size_x: 1024,
            ..wgpu::Limits::default()
        };
        let got = requested_limits(&big);
        assert_eq!(got.max_storage_buffer_binding_size, DEVICE_BINDING_BYTES);
        assert_eq!(got.max_buffer_size, DEVICE_BINDING_BYTES);
        assert_eq!(got.max_texture_dimension_2d, 32768);
        assert_eq!(got.max_compute_workgroup_storage_size, 49152);
        assert_eq!(got.max_compute_invocations_per_workgroup, 1024);
        // A middling adapter gets its own; one below the defaults cannot be given more.
        let middling = wgpu::Limits {
            max_storage_buffer_binding_size: 512 << 20,
            ..wgpu::Limits::default()
        };
        assert_eq!(
            requested_limits(&middling).max_storage_buffer_binding_size,
            512 << 20
        );
        let low = wgpu::Limits::downlevel_defaults();
        let got = requested_limits(&low);
        assert_eq!(got.max_storage_buffer_binding_size, low.max_storage_buffer_binding_size);
        assert_eq!(got.max_texture_dimension_2d, low.max_texture_dimension_2d);
    }

    #[test]
    fn the_environment_overrides_only_what_it_sets() {
        std::env::remove_var(COMPILE_THREADS_ENV);
        let base = ContextOptions::default().with_compile_threads(3);
        assert_eq!(base.clone().with_env().unwrap().compile_threads, 3);
        std::env::set_var(COMPILE_THREADS_ENV, "2");
        assert_eq!(base.clone().with_env().unwrap().compile_threads, 2);
        std::env::set_var(COMPILE_THREADS_ENV, "many");
        let err = base.with_env().unwrap_err().to_string();
        assert!(err.contains(COMPILE_THREADS_ENV) && err.contains("many"), "{err}");
        std::env::remove_var(COMPILE_THREADS_ENV);
    }

    #[test]
    fn conv_pixels_come_from_the_environment_and_bad_ones_are_named() {
        std::env::set_var(CONV_PIXELS_ENV, "32");
        assert_eq!(ContextOptions::from_env().unwrap().conv_pixels, Some(32));
        std::env::set_var(CONV_PIXELS_ENV, "24");
        let err = ContextOptions::from_env().unwrap_err().to_string();
        assert!(err.contains(CONV_PIXELS_ENV) && err.contains("24"), "{err}");
        std::env::remove_var(CONV_PIXELS_ENV);
        assert_eq!(ContextOptions::from_env().unwrap().conv_pixels, None);
    }

    #[test]
    fn register_tiles_come_from_the_environment_and_bad_ones_are_named() {
        std::env::set_var(REGISTER_TILE_ENV, "8x4");
        let tile = ContextOptions::from_env().unwrap().register_tile;
        assert_eq!(tile, Some(RegisterTile { pixels: 8, channels: 4 }));
        std::env::set_var(REGISTER_TILE_ENV, "2x2");
        let err = ContextOptions::from_env().unwrap_err().to_string();
        assert!(err.contains(REGISTER_TILE_ENV) && err.contains("2x2"), "{err}");
        std::env::remove_var(REGISTER_TILE_ENV);
        assert_eq!(ContextOptions::from_env().unwrap().register_tile, None);
    }

    #[test]
    fn the_default_options_spawn_no_threads_and_force_nothing() {
        let options = ContextOptions::default();
        assert_eq!(options.compile_threads, 1);
        assert_eq!(options.conv_path, None);
        assert_eq!(options.conv_reads, None);
        assert_eq!(options.conv_pixels, None);
        assert_eq!(options.register_tile, None);
        assert!(!options.portable_philox);
        assert_eq!(options.with_compile_threads(0).compile_threads, 1);
    }
}
