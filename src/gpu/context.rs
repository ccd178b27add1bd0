//! [`GpuContext`]: a wgpu device and queue, created by bayesdepth or borrowed from a host.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use wgpu::util::DeviceExt;

use super::options::{requested_limits, ContextOptions};
use crate::kernels::conv2d::tiled_workgroup_bytes;
use crate::kernels::philox;
use crate::{Error, Result};

/// A wgpu device and queue plus what bayesdepth keeps per device (the pipeline cache).
///
/// Create one with [`GpuContext::new`] (bayesdepth picks and owns the adapter) or
/// [`GpuContext::from_device`] (a host application shares its own device). bayesdepth needs
/// no optional feature and works within [`wgpu::Limits::default`]; it uses
/// [`wgpu::Features::TIMESTAMP_QUERY`] for `bench --profile` only where the device has it, and
/// [`wgpu::Features::SUBGROUP`] for faster loads only where the subgroup size is fixed at 8
/// to 64 lanes (see [`ConvPath`]).
/// Every resource bayesdepth creates is created inside an error scope, so validation errors
/// come back as [`Error::Gpu`] on the calling thread.
pub struct GpuContext {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    profile: DeviceProfile,
    conv: ConvGeometry,
    /// Why the conv path is what it is (`bayesdepth info` prints it).
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    conv_why: String,
    /// Threads [`GpuContext::prepare_pipelines`] may use ([`ContextOptions::compile_threads`];
    /// the web has none).
    #[cfg_attr(target_arch = "wasm32", allow(dead_code))]
    compile_threads: usize,
    /// Set by the device-lost callback of a device of our own: why it was lost.
    lost: Arc<Mutex<Option<String>>>,
    /// Pipelines multiply Philox words in 64 bits (the device has SHADER_INT64 and
    /// [`GpuContext::with_portable_philox`] was not asked for).
    int64: bool,
    pipelines: Mutex<HashMap<String, Arc<wgpu::ComputePipeline>>>,
    dummy: OnceLock<StorageBuffer>,
    dummy_texture: OnceLock<TexelTexture>,
    /// On the web, the error scopes of the calls since the last [`GpuContext::settle`]: their
    /// pops are promises, awaited together at the end of a step.
    #[cfg(target_arch = "wasm32")]
    deferred: std::cell::RefCell<Vec<(String, ScopePops)>>,
}

/// The pending pops of one call's validation and out-of-memory scopes (the web only).
#[cfg(target_arch = "wasm32")]
type ScopePops = std::pin::Pin<Box<dyn std::future::Future<Output = Option<wgpu::Error>>>>;

/// Which conv kernel a device runs, and how it loads the inputs that a workgroup shares.
///
/// Lavapipe (Mesa 22.3) loads from a storage buffer one lane at a time, even where every lane
/// reads the same address, so a row that all lanes need costs one scalar load per lane and
/// column. Where a workgroup is exactly one subgroup (a fixed subgroup size) each lane loads
/// every n-th column and `subgroupBroadcast` hands the columns round: 3x3 convs ran 1.8x
/// faster on lavapipe's subgroups of 8. GPUs get an implicit GEMM that stages its inputs in
/// workgroup memory instead.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ConvPath {
    /// shaders/conv2d.wgsl, every lane loading the whole row itself: any device.
    PerLane,
    /// shaders/conv2d.wgsl, each lane loading its share of the row and broadcasting it:
    /// devices with [`wgpu::Features::SUBGROUP`] enabled and a fixed subgroup size of 8 to 64
    /// lanes.
    Subgroup,
    /// shaders/conv2d_tiled.wgsl: an implicit GEMM on workgroups of 64-256 invocations with
    /// the input patches and weights staged through `var<workgroup>` tiles. The default for
    /// discrete and integrated GPUs; any device with 64 invocations and 8 KiB of workgroup
    /// storage per workgroup (WebGPU's defaults are 256 and 16 KiB) can be made to run it.
    Tiled,
}

impl ConvPath {
    /// The names `BAYESDEPTH_CONV_PATH` takes.
    pub const NAMES: [(&'static str, ConvPath); 3] = [
        ("per-lane", ConvPath::PerLane),
        ("subgroup", ConvPath::Subgroup),
        ("tiled", ConvPath::Tiled),
    ];

    /// The path named `name` (one of [`ConvPath::NAMES`]).
    pub fn from_name(name: &str) -> Result<Self> {
        named(&Self::NAMES, "conv path", name)
    }
}

/// The value `name` stands for in `names` (case and surrounding blanks ignored), or an error
/// under `what` that lists the names.
pub(super) fn named<T: Copy>(names: &[(&'static str, T)], what: &str, name: &str) -> Result<T> {
    names
        .iter()
        .find(|(n, _)| n.eq_ignore_ascii_case(name.trim()))
        .map(|&(_, value)| value)
        .ok_or_else(|| {
            let all: Vec<&str> = names.iter().map(|(n, _)| *n).collect();
            Error::invalid(what, format!("`{name}` is none of {}", all.join(", ")))
        })
}

/// The facts of a device that the kernels' geometry is chosen from (`bayesdepth info` prints
/// them).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[non_exhaustive]
pub struct DeviceProfile {
    /// wgpu's device type. Only `Cpu` decides anything: a CPU adapter (lavapipe, SwiftShader,
    /// WARP; the browser's fallback adapter) runs one invocation per SIMD lane, where
    /// workgroup memory is ordinary memory. Browsers report every real GPU as `Other`.
    #[serde(serialize_with = "debug_name")]
    pub device_type: wgpu::DeviceType,
    /// The subgroup sizes the adapter reports (min, max).
    pub subgroup_sizes: (u32, u32),
    /// Whether the device was created with [`wgpu::Features::SUBGROUP`].
    pub subgroups: bool,
    /// `max_compute_invocations_per_workgroup`.
    pub max_invocations: u32,
    /// `max_compute_workgroup_storage_size`, bytes.
    pub workgroup_storage_bytes: u32,
    /// `max_storage_buffer_binding_size`, bytes.
    pub max_storage_binding_bytes: u64,
    /// `max_storage_buffers_per_shader_stage`.
    pub max_storage_buffers: u32,
    /// Whether the adapter has `shader-f16`.
    pub shader_f16: bool,
    /// Whether the device was created with [`wgpu::Features::SHADER_INT64`] (the Philox
    /// generator then multiplies in 64 bits, see [`GpuContext::with_portable_philox`]).
    pub shader_int64: bool,
    /// The adapter's driver and its version (for lavapipe `Mesa 22.3.6 (LLVM 15.0.6)`).
    pub driver_info: String,
    /// `max_texture_dimension_2d`, texels.
    pub max_texture_dim: u32,
    /// Whether shaders may unpack f16 pairs (`unpack2x16float`, core WGSL; wgpu's GL backend
    /// may lack it, `DownlevelFlags::SHADER_F16_IN_F32`): the storage reads of f16 weights.
    pub f16_pairs: bool,
    /// The host CPU's widest vector ISA: what a CPU adapter (which runs in this process)
    /// compiles the kernels for.
    pub host_isa: HostIsa,
    /// Who made the host CPU: a choice measured on one maker's cores alone keys on it.
    pub host_vendor: HostVendor,
}

/// The widest x86 vector ISA of the CPU this process runs on. A CPU adapter's JIT compiles
/// for it, and the kernels were tuned on one of each: lavapipe keeps 16 vector registers
/// with AVX2 and 32 with AVX-512.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum HostIsa {
    Avx512,
    Avx2,
    /// An older x86 CPU, or another architecture.
    Other,
}

impl HostIsa {
    /// This process's CPU.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return HostIsa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return HostIsa::Avx2;
            }
        }
        HostIsa::Other
    }

    /// `AVX-512`, `AVX2`, `SSE4.2 or less`, or the architecture.
    pub fn name(self) -> &'static str {
        match self {
            HostIsa::Avx512 => "AVX-512",
            HostIsa::Avx2 => "AVX2",
            HostIsa::Other if cfg!(target_arch = "x86_64") => "SSE4.2 or less",
            HostIsa::Other => std::env::consts::ARCH,
        }
    }
}

/// Who made the CPU this process runs on (CPUID's vendor string).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum HostVendor {
    Amd,
    Intel,
    /// Another maker's x86 CPU, or another architecture.
    Other,
}

impl HostVendor {
    /// This process's CPU.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            // A safe function in recent Rust, an unsafe one in the oldest the workspace takes.
            #[allow(unused_unsafe)]
            let id = unsafe { std::arch::x86_64::__cpuid(0) };
            let mut name = [0u8; 12];
            for (bytes, word) in name.chunks_mut(4).zip([id.ebx, id.edx, id.ecx]) {
                bytes.copy_from_slice(&word.to_le_bytes());
            }
            match &name {
                b"AuthenticAMD" => return HostVendor::Amd,
                b"GenuineIntel" => return HostVendor::Intel,
                _ => {}
            }
        }
        HostVendor::Other
    }

    /// `AMD`, `Intel` or `other`.
    pub fn name(self) -> &'static str {
        match self {
            HostVendor::Amd => "AMD",
            HostVendor::Intel => "Intel",
            HostVendor::Other => "other",
        }
    }

    /// This process's x86 CPU family (CPUID leaf 1: the base family, plus the extended one
    /// where the base is 15; AMD's Zen 3 and 4 are 25, Zen 5 26); 0 on another architecture.
    pub fn family() -> u32 {
        #[cfg(target_arch = "x86_64")]
        {
            #[allow(unused_unsafe)]
            let eax = unsafe { std::arch::x86_64::__cpuid(1) }.eax;
            let base = (eax >> 8) & 0xf;
            if base == 0xf {
                base + ((eax >> 20) & 0xff)
            } else {
                base
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        0
    }
}

/// The environment variable Mesa's llvmpipe and lavapipe read their SIMD width from (bits),
/// when an instance loads the driver: set it before the instance is created.
pub const LAVAPIPE_WIDTH_ENV: &str = "LP_NATIVE_VECTOR_WIDTH";

/// The value of [`LAVAPIPE_WIDTH_ENV`] that [`lavapipe_env`] asks for.
pub const LAVAPIPE_WIDE_BITS: &str = "512";

/// The environment variable llvmpipe and lavapipe read their count of worker threads from
/// (by default one a CPU), when an instance loads the driver.
pub const LAVAPIPE_THREADS_ENV: &str = "LP_NUM_THREADS";

/// Worker threads a CPU that [`lavapipe_env`] asks lavapipe for where
/// [`lavapipe_prefers_more_threads`] holds.
pub const LAVAPIPE_THREADS_PER_CPU: u32 = 2;

/// The variables, with their values ([`LavapipeSetting`]), that a process which opens its
/// own instance should set before it does, each only where the user left it unset:
/// - [`LAVAPIPE_WIDTH_ENV`] = [`LAVAPIPE_WIDE_BITS`] where a Vulkan adapter wgpu enumerates is
///   one [`lavapipe_prefers_512_bits`] holds for;
/// - [`LAVAPIPE_THREADS_ENV`] = [`LAVAPIPE_THREADS_PER_CPU`] x the CPUs where one is a lavapipe
///   [`lavapipe_prefers_more_threads`] holds for.
///
/// The adapters are enumerated (once) only where the host passes one rule's cheap checks (an
/// AMD CPU of family 26 or later with AVX-512; at most 2 CPUs); their instance is gone when
/// this returns. The CLI and the Python package ask it first thing; the library itself sets
/// no variable.
#[cfg(not(target_arch = "wasm32"))]
pub fn lavapipe_env() -> Vec<LavapipeSetting> {
    let (isa, vendor, family) = (HostIsa::detect(), HostVendor::detect(), HostVendor::family());
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get() as u32);
    let unset = |name: &str| std::env::var_os(name).is_none();
    let widen = unset(LAVAPIPE_WIDTH_ENV) && wide_host(isa, vendor, family);
    let thread = unset(LAVAPIPE_THREADS_ENV) && few_cpus(cpus);
    if !widen && !thread {
        return Vec::new();
    }
    let adapters = GpuContext::adapters(wgpu::Backends::VULKAN);
    let mut env = Vec::new();
    if widen && adapters.iter().any(|info| lavapipe_prefers_512_bits(info, isa, vendor, family)) {
        env.push(LavapipeSetting {
            var: LAVAPIPE_WIDTH_ENV,
            value: LAVAPIPE_WIDE_BITS.to_string(),
            why: "512-bit vectors: Mesa 22 on an AMD Zen 5 or later with AVX-512",
        });
    }
    if thread && adapters.iter().any(|info| lavapipe_prefers_more_threads(info, cpus)) {
        env.push(LavapipeSetting {
            var: LAVAPIPE_THREADS_ENV,
            value: (LAVAPIPE_THREADS_PER_CPU * cpus).to_string(),
            why: "more worker threads than CPUs: Mesa 22 on at most 2 CPUs",
        });
    }
    env
}

/// One variable [`lavapipe_env`] asks to set: its name, its value, and the rule it comes from
/// in a few words (what the CLI's `info` and `bench` print).
#[cfg(not(target_arch = "wasm32"))]
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LavapipeSetting {
    pub var: &'static str,
    pub value: String,
    pub why: &'static str,
}

/// Whether lavapipe, enumerated as `info` on a host of `cpus` CPUs, measured faster with
/// [`LAVAPIPE_THREADS_PER_CPU`] worker threads a CPU than with its own one: Mesa 22 on a host
/// of at most 2 CPUs. On an AMD EPYC Zen 5 VM of 2 CPUs with Mesa 22.3.6 at 512 bits a lone
/// pass at 2 threads took 66-81 or 105-179 ms from run to run of one build (medians), and at
/// 4 threads 71.4-79.2 in four rounds where 2 took 76.4-125.3, the minima about even (70.1-77.2
/// against 70.8-75.1) and CEnc M = 8 517-587 ms against 523-710. The guess at the cause: its
/// workers take a dispatch's workgroups one at a time, most of the pass's dispatches are a
/// few workgroups (layer 4's convs 8 a sample), and where one of two workers is slowed (a
/// neighbour on a shared machine) the other waits at each dispatch's end
/// (docs/perf/amd-epyc-zen5/lavapipe_threads.txt). On Mesa 25.0.7 the runs steadied too but
/// the fastest were slower (88-92 ms against 82-86), so it is not asked for there. More CPUs
/// and other CPUs (Intel's) are not measured.
pub fn lavapipe_prefers_more_threads(info: &wgpu::AdapterInfo, cpus: u32) -> bool {
    lavapipe_22(info.device_type, &info.driver_info) && few_cpus(cpus)
}

/// Whether an adapter of `device_type` whose driver reports `driver_info` is lavapipe of Mesa
/// 22: the driver every lavapipe rule of 22.3 keys on.
fn lavapipe_22(device_type: wgpu::DeviceType, driver_info: &str) -> bool {
    device_type == wgpu::DeviceType::Cpu && mesa_version(driver_info).is_some_and(|(major, _)| major == 22)
}

/// The host half of [`lavapipe_prefers_more_threads`]: at most 2 CPUs.
fn few_cpus(cpus: u32) -> bool {
    cpus <= 2
}

/// Whether lavapipe, enumerated as `info` on a host of `isa`, `vendor` and CPU `family`
/// ([`HostVendor::family`]), measured faster at 512-bit vectors (16 lanes a subgroup) than at
/// the 256 it chose itself: Mesa 22 on an AMD CPU of family 26 or later (Zen 5) with AVX-512.
/// On an AMD EPYC Zen 5 with Mesa 22.3.6 the pass's kernels took 51.5 ms against 62.4 for one
/// pass and 190.7 against 248.2 for a batch of 4 (docs/perf/amd-epyc-zen5/lavapipe_width.txt);
/// on Mesa 25.0.7 the same host ran a batch of 4 2.5x slower at 512 bits, and on Intel's
/// AVX-512 (a Xeon, before the kernels' later changes) a pass was slower too. Zen 4 (family
/// 25 with AVX-512) is not measured. The CLI and the Python package set [`LAVAPIPE_WIDTH_ENV`]
/// where this holds and the variable is unset ([`lavapipe_env`]); an application that
/// opens its own instance can do the same before it does.
pub fn lavapipe_prefers_512_bits(
    info: &wgpu::AdapterInfo,
    isa: HostIsa,
    vendor: HostVendor,
    family: u32,
) -> bool {
    lavapipe_22(info.device_type, &info.driver_info)
        && info.name.contains("256 bits")
        && wide_host(isa, vendor, family)
}

/// The host half of [`lavapipe_prefers_512_bits`]: an AMD CPU of family 26 or later with
/// AVX-512.
fn wide_host(isa: HostIsa, vendor: HostVendor, family: u32) -> bool {
    isa == HostIsa::Avx512 && vendor == HostVendor::Amd && family >= 26
}

/// The Mesa release a driver string names (`Mesa 22.3.6 ...` is (22, 3)), if it names one.
fn mesa_version(driver_info: &str) -> Option<(u32, u32)> {
    let rest = driver_info.split("Mesa ").nth(1)?;
    let mut parts = rest.split(|c: char| !c.is_ascii_digit());
    let major = parts.next()?.parse().ok()?;
    let minor = parts.next()?.parse().ok()?;
    Some((major, minor))
}

impl DeviceProfile {
    fn read(device: &wgpu::Device, info: &wgpu::AdapterInfo) -> Self {
        let limits = device.limits();
        Self {
            device_type: info.device_type,
            subgroup_sizes: (info.subgroup_min_size, info.subgroup_max_size),
            subgroups: device.features().contains(wgpu::Features::SUBGROUP),
            max_invocations: limits.max_compute_invocations_per_workgroup,
            workgroup_storage_bytes: limits.max_compute_workgroup_storage_size,
            max_storage_binding_bytes: limits.max_storage_buffer_binding_size,
            max_storage_buffers: limits.max_storage_buffers_per_shader_stage,
            shader_f16: device.features().contains(wgpu::Features::SHADER_F16),
            shader_int64: device.features().contains(wgpu::Features::SHADER_INT64),
            driver_info: info.driver_info.clone(),
            max_texture_dim: limits.max_texture_dimension_2d,
            // No adapter to ask for its downlevel flags where the host lends its device: every
            // backend but GL has it.
            f16_pairs: info.backend != wgpu::Backend::Gl,
            host_isa: HostIsa::detect(),
            host_vendor: HostVendor::detect(),
        }
    }

    /// The Mesa release the driver reports (`Mesa 22.3.6 ...` is (22, 3)), if it is Mesa.
    pub fn mesa_version(&self) -> Option<(u32, u32)> {
        mesa_version(&self.driver_info)
    }

    /// Where the direct conv paths read on this device: through textures on CPU adapters whose
    /// driver is Mesa (lavapipe), where a storage load is a loop over the lanes and a texel
    /// one gather (one pass 2.4x faster on Mesa 22.3, 1.3x on Mesa 25.0; see
    /// docs/performance.md); else through storage buffers. A device whose 2-D textures are
    /// under [`WEIGHT_TEXTURE_WIDTH`] texels keeps the buffers.
    pub fn conv_reads(&self) -> ConvReads {
        let mesa = self.mesa_version().is_some();
        if self.is_cpu() && mesa && self.max_texture_dim >= WEIGHT_TEXTURE_WIDTH {
            ConvReads::Texture
        } else {
            ConvReads::Storage
        }
    }

    /// Output pixels a lane of the direct conv paths computes per layer ([`ConvGeometry::pixels`]):
    /// 16 on a CPU adapter of Mesa 23 or later, 64 elsewhere. Lavapipe compiles a pipeline
    /// at its first dispatch, and on Mesa 25 that compile grows faster than the unrolled
    /// pixels (LLVM's coroutine frame split and register allocation over every
    /// accumulator): a cold start of 118 s at 64 pixels, 29 s at 16 on the AMD EPYC
    /// (docs/performance.md). Mesa 22.3 compiles the same shaders about six times faster and
    /// keeps 64. Mesa 23 and 24 are not measured; they are taken to be like 25.
    pub fn direct_pixels(&self) -> u32 {
        if self.lavapipe_after_22() {
            16
        } else {
            ConvGeometry::DEFAULT_PIXELS
        }
    }

    /// Channel groups a lane of the direct paths' narrow 1x1 convs computes
    /// ([`ConvGeometry::lane_sets`]): 1 on a CPU adapter of Mesa 23 or later, 2 elsewhere. Two
    /// double a lane's accumulators, as more pixels would: on Mesa 22.3 (64 pixels a lane)
    /// that made layer 2's 1x1 shortcut 33% faster and the Winograd GEMMs of up to 128
    /// channels 3-20%; on Mesa 25 (16 pixels, for its compile times) those ran as before and
    /// the cold start without the shader cache took 20.5 s against 17.3
    /// (docs/perf/amd-epyc-zen3/lane_sets.txt). GPUs and SwiftShader keep the direct paths'
    /// other defaults too: not measured.
    pub fn lane_sets(&self) -> u32 {
        if self.lavapipe_after_22() {
            1
        } else {
            2
        }
    }

    /// How many times its pixels a 3x3 conv of one output channel a lane computes on the
    /// direct paths ([`ConvGeometry::one_channel_pixels`]): 4 on lavapipe of Mesa 22, where
    /// the direct paths read textures at 64 pixels a lane; 1 elsewhere. At 16 lanes (512-bit
    /// vectors on an AMD EPYC Zen 5) the decoder's 16-channel dec.upconv0 and dec.iconv0 were
    /// the only convs that 512 bits made slower, and four times the pixels took them 6.2 ->
    /// 4.6 and 12.9 -> 8.7 ms a batch of 4 (twice: 5.1 and 9.7); at 256 bits the demo widths'
    /// 8-channel ones ran 14-25% faster in two of three alternating rounds; a cold start
    /// without the shader cache took 0.6-1.9 s longer (docs/perf/amd-epyc-zen5/one_channel_pixels.txt).
    /// Mesa 25 (16 pixels for its compile times), GPUs and SwiftShader: not measured.
    pub fn one_channel_pixels(&self) -> u32 {
        if lavapipe_22(self.device_type, &self.driver_info) && self.conv_reads() == ConvReads::Texture {
            4
        } else {
            1
        }
    }

    /// Whether this is lavapipe of Mesa 23 or later (a CPU adapter whose driver is Mesa),
    /// whose JIT the kernels' geometry is chosen apart from 22.3's; 23 and 24 are not
    /// measured and taken to be like 25.
    fn lavapipe_after_22(&self) -> bool {
        self.is_cpu() && self.mesa_version().is_some_and(|v| v >= (23, 0))
    }

    /// Which convs run as Winograd convs on this device ([`Winograd`]): on CPU adapters of
    /// Mesa 23 and later (lavapipe) F4 on the layers large enough for it to measure faster
    /// there ([`WinogradAuto::MESA_25`]: one pass 200-205 ms against 254-326 direct on Mesa 25,
    /// docs/performance.md); on Mesa 22 where the host has AVX2 and no AVX-512, or AVX-512
    /// and is an AMD CPU, F4 on the layers of [`WinogradAuto::MESA_22`] (on an AMD EPYC Zen 3,
    /// AVX2, six alternating rounds: one pass least 126-147 ms against 148-164 direct in
    /// five, CEnc M = 8 922-1123 against 1115-1419 in all; a cold start without Mesa's shader
    /// cache about as long as direct's, mean +0.1 s over twelve paired rounds; on an AMD EPYC
    /// Zen 5, AVX-512, a batch of 4 in 293.9 ms against 341.4 direct, each of those layers
    /// faster and each of the others slower as F4, docs/perf/amd-epyc-zen5/winograd.txt),
    /// up to 24 x 32 pixels at 16 lanes ([`WinogradAuto::MESA_22_16_LANES`]);
    /// none elsewhere: Mesa 22 on an Intel CPU with AVX-512 (where the direct pass was tuned
    /// and Winograd has not run; `auto` there is asked for explicitly), GPUs and the
    /// browser's SwiftShader (not measured).
    pub fn winograd(&self) -> Winograd {
        if self.lavapipe_after_22() {
            return Winograd::Auto(WinogradAuto::MESA_25);
        }
        let measured_host = match self.host_isa {
            HostIsa::Avx2 => true,
            HostIsa::Avx512 => self.host_vendor == HostVendor::Amd,
            HostIsa::Other => false,
        };
        match self.mesa_version() {
            Some((22, _)) if self.is_cpu() && measured_host && self.subgroup_sizes == (16, 16) => {
                Winograd::Auto(WinogradAuto::MESA_22_16_LANES)
            }
            Some((22, _)) if self.is_cpu() && measured_host => Winograd::Auto(WinogradAuto::MESA_22),
            _ => Winograd::Off,
        }
    }

    /// Where a Winograd conv's transformed input lives on this device
    /// ([`ConvGeometry::winograd_input`]): a storage buffer on CPU adapters of Mesa 23 and
    /// later, whose JIT calls a function for every texture store where a storage store is
    /// inline (the input transforms 80.6 -> 42.2 ms a batch of 4 on Mesa 25, the GEMMs that
    /// then read storage 249.5 -> 244.0, the pass's kernels 526.9 -> 488.3 ms;
    /// docs/perf/amd-epyc-zen3/winograd_stores.txt), at a cost to the cold start without the
    /// shader cache (16.7-18.0 s against 14.0-17.7: those input transforms compile 3-4x
    /// slower); a texture elsewhere: on Mesa 22.3 the GEMMs reading storage took 3.4x as long
    /// (140.0 -> 476.1 ms).
    pub fn winograd_input(&self) -> ConvReads {
        if self.lavapipe_after_22() {
            ConvReads::Storage
        } else {
            ConvReads::Texture
        }
    }

    /// The register tile of the tiled path on this device for `tiled` (its lanes):
    /// [`RegisterTile::LARGE`] on discrete GPUs whose workgroup storage holds its tiles
    /// (16 KiB on 256 lanes), as desktop Vulkan GEMMs tile; [`RegisterTile::SMALL`] elsewhere,
    /// as the WebGPU runtimes do on every GPU (browsers report theirs as `Other`), integrated
    /// and mobile ones included. Neither has been timed on a GPU: scripts/device_bench.sh on
    /// one is how to choose (`BAYESDEPTH_REGISTER_TILE` forces one).
    pub fn register_tile(&self, tiled: ConvGeometry) -> RegisterTile {
        let large = tiled.with_register_tile(RegisterTile::LARGE);
        if self.device_type == wgpu::DeviceType::DiscreteGpu && self.holds_tiles(large) {
            RegisterTile::LARGE
        } else {
            RegisterTile::SMALL
        }
    }

    /// Whether this device's workgroup storage holds the patch and weight tiles of the tiled
    /// path on `tiled` (its lanes and register tile: `tiled_workgroup_bytes` in kernels::conv2d).
    pub fn holds_tiles(&self, tiled: ConvGeometry) -> bool {
        self.workgroup_storage_bytes >= tiled_workgroup_bytes(tiled)
    }

    /// Whether the adapter is a CPU adapter (see [`DeviceProfile::device_type`]).
    pub fn is_cpu(&self) -> bool {
        self.device_type == wgpu::DeviceType::Cpu
    }

    /// The conv kernels' geometry on this device ([`DeviceProfile::conv_choice`]).
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub fn conv_geometry(&self) -> ConvGeometry {
        self.conv_choice().0
    }

    /// The conv kernels' geometry on this device and why, from what the device can do: the
    /// tiled path wherever the adapter is not a CPU adapter and has the invocations and
    /// workgroup storage it needs (any GPU, the browser's included, whatever type it
    /// reports); else subgroup row loads where the subgroup size is fixed (min = max) at 8,
    /// 16, 32 or 64 lanes and fits a workgroup; else per-lane loads on workgroups of 8.
    pub fn conv_choice(&self) -> (ConvGeometry, &'static str) {
        let direct = |cause_subgroup: &'static str, cause_per_lane: &'static str| {
            match self.geometry_of(ConvPath::Subgroup) {
                Some(g) => (g, cause_subgroup),
                None => (ConvGeometry::PER_LANE, cause_per_lane),
            }
        };
        if self.is_cpu() {
            return direct(
                "a CPU adapter with a fixed subgroup size: a lane per output-channel group, \
                 each loading a share of the input rows and broadcasting it",
                "a CPU adapter without a fixed subgroup size: a lane per output-channel group, \
                 each loading the input rows itself",
            );
        }
        if let Some(tiled) = self.geometry_of(ConvPath::Tiled) {
            return (
                tiled,
                "a GPU with the invocations and workgroup storage of the tiled implicit GEMM",
            );
        }
        direct(
            "a GPU with too few invocations or too little workgroup storage for the tiled \
             path, and a fixed subgroup size",
            "a GPU with too few invocations or too little workgroup storage for the tiled \
             path, and no fixed subgroup size",
        )
    }

    /// A direct path's `geometry` with this device's knobs: its reads, pixels and lane sets
    /// a lane, and its Winograd tile and transformed input.
    fn direct_knobs(&self, geometry: ConvGeometry) -> ConvGeometry {
        geometry
            .with_reads(self.conv_reads())
            .with_pixels(self.direct_pixels())
            .with_lane_sets(self.lane_sets())
            .with_one_channel_pixels(self.one_channel_pixels())
            .with_winograd(self.winograd())
            .with_winograd_input(self.winograd_input())
    }

    /// The geometry `path` gets on this device, or None where the device cannot run it.
    pub fn geometry_of(&self, path: ConvPath) -> Option<ConvGeometry> {
        let (min, max) = self.subgroup_sizes;
        match path {
            ConvPath::PerLane => (ConvGeometry::PER_LANE.lanes <= self.max_invocations)
                .then(|| self.direct_knobs(ConvGeometry::PER_LANE)),
            ConvPath::Subgroup => (self.subgroups
                && min == max
                && [8, 16, 32, 64].contains(&min)
                && min <= self.max_invocations)
                .then(|| self.direct_knobs(ConvGeometry::subgroup(min))),
            ConvPath::Tiled => {
                let lanes = [256, 128, 64]
                    .into_iter()
                    .find(|&n| n <= self.max_invocations)?;
                let tiled = ConvGeometry::tiled(lanes);
                self.holds_tiles(tiled)
                    .then(|| tiled.with_register_tile(self.register_tile(tiled)))
            }
        }
    }
}

/// Serializes a value by its Debug name (wgpu's enums have no serde without its feature).
fn debug_name<T: std::fmt::Debug, S: serde::Serializer>(v: &T, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:?}"))
}

/// Refuses a pixel count [`ConvGeometry::pixels`] does not take.
pub(crate) fn check_pixels(pixels: u32) -> Result<()> {
    if ConvGeometry::PIXELS.contains(&pixels) {
        Ok(())
    } else {
        Err(Error::invalid(
            "conv pixels",
            format!("{pixels} is none of 16, 32, 64"),
        ))
    }
}

/// How the conv kernels are laid over a device: the kernel ([`ConvPath`]) and how many lanes
/// a workgroup has (per-lane and subgroup loads: one per group of output channels, the same
/// for every layer; tiled: the most a layer's workgroup gets, 64-256).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub struct ConvGeometry {
    pub path: ConvPath,
    pub lanes: u32,
    /// Where the direct paths read their weights and input rows (the tiled path: always
    /// storage buffers).
    pub reads: ConvReads,
    /// The direct paths: output pixels a lane computes per layer, 16, 32 or 64 (twice as
    /// many for layers of 2 channels per lane, half for the 7x7 stem): fewer compile
    /// faster, more share every weight load among more pixels. The tiled path: always
    /// [`ConvGeometry::DEFAULT_PIXELS`] (its own tile).
    pub pixels: u32,
    /// Which 3x3 stride-1 convs run as Winograd convolutions, and with which tile.
    pub winograd: Winograd,
    /// Where the direct paths read through textures, where a Winograd conv's transformed input
    /// lives between its input transform and its GEMM: a texture, or a storage buffer (that
    /// the GEMM reads as one); its sums stay textures. Where it is a texture, the output
    /// transform of a conv with a residual and no skip reads the residual from one too
    /// (`Conv2dSpec::residual_texture`). Where the direct paths read storage buffers,
    /// everything does.
    pub winograd_input: ConvReads,
    /// The tiled path: the outputs an invocation accumulates ([`DeviceProfile::register_tile`]);
    /// the direct paths ignore it.
    pub register_tile: RegisterTile,
    /// The direct paths: channel groups a lane of the narrow 1x1 convs computes (SETS in
    /// shaders/conv2d.wgsl, [`DeviceProfile::lane_sets`]), 1 or 2; a layer whose groups do not
    /// fill two workgroups, and every other conv, keeps 1 (`Conv2dSpec::lane_sets`).
    pub lane_sets: u32,
    /// The direct paths: how many times [`ConvGeometry::pixels`] a 3x3 conv of one output
    /// channel a lane computes (`Conv2dSpec::pixels`), 1 or 4 ([`DeviceProfile::one_channel_pixels`]).
    pub one_channel_pixels: u32,
}

/// The outputs one invocation of the tiled path accumulates: `pixels` neighbouring output
/// pixels of `channels` output channels (4 or 8 each), `pixels x channels / 4` vec4
/// registers. A workgroup is 16 invocations along the pixels, so that it computes 16 x
/// `pixels` pixels of a layer's channel block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub struct RegisterTile {
    pub pixels: u32,
    pub channels: u32,
}

impl RegisterTile {
    /// 4 x 4 (four vec4 accumulators), the WebGPU runtimes' tile (ONNX Runtime's and tfjs's
    /// vec4 convs).
    pub const SMALL: RegisterTile = RegisterTile {
        pixels: 4,
        channels: 4,
    };
    /// 8 x 8 (sixteen vec4 accumulators), the per-invocation share of the 128 x 128
    /// workgroup tiles on 256 invocations that desktop Vulkan GEMMs use (llama.cpp's conv2d).
    pub const LARGE: RegisterTile = RegisterTile {
        pixels: 8,
        channels: 8,
    };

    /// The names `BAYESDEPTH_REGISTER_TILE` takes (pixels x channels).
    pub const NAMES: [(&'static str, RegisterTile); 4] = [
        ("4x4", RegisterTile::SMALL),
        ("4x8", RegisterTile { pixels: 4, channels: 8 }),
        ("8x4", RegisterTile { pixels: 8, channels: 4 }),
        ("8x8", RegisterTile::LARGE),
    ];

    /// The tile named `name` (one of [`RegisterTile::NAMES`]; an error lists them).
    pub fn from_name(name: &str) -> Result<Self> {
        named(&Self::NAMES, "register tile", name)
    }
}

/// Whether the 3x3 stride-1 convs run as Winograd convolutions (src/kernels/winograd.rs): an
/// input transform, one GEMM per transformed tap (the direct kernel as a 1x1 conv) and an
/// output transform with the fused epilogue. `Off` leaves every conv direct; `F2` and `F4`
/// run every conv that can with that tile; `Auto` runs F4 on the layers large enough for it
/// to measure faster on the device, direct elsewhere. [`DeviceProfile::winograd`] chooses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Winograd {
    Off,
    /// F(2x2, 3x3): 4x4 input tiles, 2.25x fewer multiplications.
    F2,
    /// F(4x4, 3x3): 6x6 input tiles, 4x fewer multiplications.
    F4,
    /// F4 on the layers of at least these output channels and pixels.
    Auto(WinogradAuto),
}

/// The layers [`Winograd::Auto`] runs with F4: at least `channels` output channels and
/// `height` x `width` output pixels, and at most `largest`'s [height, width] where it is
/// Some; and of the others, those it runs with F2: at least `f2`'s [channels, height, width]
/// (none where `f2` is None).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub struct WinogradAuto {
    pub channels: u32,
    pub height: u32,
    pub width: u32,
    pub largest: Option<[u32; 2]>,
    pub f2: Option<[u32; 3]>,
}

impl WinogradAuto {
    /// Lavapipe 22.3 (AMD EPYC, scripts/bench_winograd.sh,
    /// docs/perf/amd-epyc-zen3/winograd.txt): F4 ran faster on the layers of 64 and more output
    /// channels at 24x32 pixels and more, 2.8x slower at 6x8 (too few tiles to fill the GEMM's
    /// workgroups), slower on the decoder's 16- and 32-channel convs (their GEMM lanes hold
    /// fewer channels; the transforms cost as much per pixel; measured again at 77e87b9:
    /// dec.iconv1 55.4 ms a batch of 4 direct against 60.0 as F4, the 16-channel ones 2-2.6x
    /// slower, docs/perf/amd-epyc-zen3/winograd_auto_mesa22_32ch.txt); at 12x16 even at first,
    /// 28% faster since the 3 x 4 grids are one GEMM row (of 16 at a46dacf, of 12 now), with
    /// two pipelines fewer: a cold start without the shader cache then about as long as
    /// direct's (mean +0.1 s over twelve paired rounds;
    /// docs/perf/amd-epyc-zen3/winograd_auto_mesa22_12x16.txt). F2 at 6x8 measured no faster
    /// there. The default on Mesa 22 where the host has AVX2 and no AVX-512
    /// ([`DeviceProfile::winograd`]), and what `BAYESDEPTH_WINOGRAD=auto` asks for on a device
    /// that has no thresholds of its own (Mesa 22 with AVX-512, GPUs, SwiftShader).
    pub const MESA_22: WinogradAuto = WinogradAuto {
        channels: 64,
        height: 12,
        width: 16,
        largest: None,
        f2: None,
    };
    /// Lavapipe 22.3 at 16 lanes (512-bit vectors, which the CLI and the Python package ask
    /// for on an AMD Zen 5, [`crate::lavapipe_env`]): [`WinogradAuto::MESA_22`]'s
    /// layers up to 24 x 32 pixels. At 48 x 64 the 64-channel convs (layer 1, dec.iconv2)
    /// ran faster direct on an AMD EPYC Zen 5: a 64-channel GEMM is one workgroup of 16
    /// lanes there, too few for two channel groups a lane (`lane_sets`), which it gets at 8
    /// lanes (docs/perf/amd-epyc-zen5/winograd_512.txt, winograd_largest.txt).
    pub const MESA_22_16_LANES: WinogradAuto = WinogradAuto {
        largest: Some([24, 32]),
        ..Self::MESA_22
    };
    /// Lavapipe 25, whose JIT does not fuse multiply-adds (each costs about three
    /// instructions), so that fewer of them pay sooner: F4 faster down to 32 output channels
    /// and 12x16 pixels, slower at 6x8 and on the 16-channel convs. At 6x8, F2 (a 3 x 4 grid,
    /// its GEMM one row of tiles) took layer 4's three stride-1 convs from 115-148 to 56-70
    /// ms a batch of 4 and dec.upconv4 from 19-26 to 10-18 (docs/perf/amd-epyc-zen3/winograd_f2_6x8.txt).
    pub const MESA_25: WinogradAuto = WinogradAuto {
        channels: 32,
        height: 12,
        width: 16,
        largest: None,
        f2: Some([256, 6, 8]),
    };
}

impl Winograd {
    /// The names `BAYESDEPTH_WINOGRAD` takes (`auto`: the device's thresholds, those of
    /// [`DeviceProfile::winograd`], or [`WinogradAuto::MESA_22`]'s on a device whose default
    /// is off).
    pub const NAMES: [(&'static str, Winograd); 4] = [
        ("off", Winograd::Off),
        ("f2", Winograd::F2),
        ("f4", Winograd::F4),
        ("auto", Winograd::Auto(WinogradAuto::MESA_22)),
    ];

    /// The choice named `name` (one of [`Winograd::NAMES`]; an error lists them).
    pub fn from_name(name: &str) -> Result<Self> {
        named(&Self::NAMES, "winograd", name)
    }
}

/// Where the direct conv paths (per-lane and subgroup loads) read their weights and input
/// rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ConvReads {
    /// Storage buffers: the weights as groups of lane channels, `[ci][ky][kx][group]`, and
    /// the input tensors themselves.
    Storage,
    /// `rgba32float` textures read with `textureLoad`: the weights one texel per group of
    /// lane channels, the same order laid row after row ([`texture_width`] texels wide);
    /// where a conv loads its input rows as vec4s, its inputs copied into textures of
    /// [`ACTIVATION_TEXTURE_WIDTH`] texels a row (texel i: vec4 i of the tensor) before it
    /// runs.
    Texture,
}

impl ConvReads {
    /// The names `BAYESDEPTH_CONV_READS` takes.
    pub const NAMES: [(&'static str, ConvReads); 2] = [
        ("storage", ConvReads::Storage),
        ("texture", ConvReads::Texture),
    ];
}

/// The most texels a row of a weight texture holds (16 KiB).
pub const WEIGHT_TEXTURE_WIDTH: u32 = 1024;

/// Texels a row of an input texture (16 KiB, a multiple of the 256 bytes a buffer-to-texture
/// copy's rows need; 8192 rows of them hold 128 MiB, the storage binding limit).
pub const ACTIVATION_TEXTURE_WIDTH: u32 = 1024;

/// Texels of a weight texture of `texels` with its last row padded: whole rows of
/// [`texture_width`].
pub(crate) fn texel_rows(texels: usize) -> usize {
    let width = texture_width(texels) as usize;
    texels.max(1).div_ceil(width) * width
}

/// Texels a row of the weight texture of `texels`: a power of two (the kernel splits a flat
/// index with a shift and a mask), [`WEIGHT_TEXTURE_WIDTH`] at most, and at most a quarter
/// of them, so that a small layer is a few short rows rather than one long one (lavapipe
/// allocates a texture's rows in fours).
pub fn texture_width(texels: usize) -> u32 {
    let quarter = texels.div_ceil(4).max(1);
    quarter
        .next_power_of_two()
        .min(WEIGHT_TEXTURE_WIDTH as usize) as u32
}

impl ConvGeometry {
    /// The pixels a lane computes unless the device wants fewer ([`DeviceProfile::direct_pixels`]).
    pub const DEFAULT_PIXELS: u32 = 64;

    /// The values [`ConvGeometry::pixels`] takes (`BAYESDEPTH_CONV_PIXELS`).
    pub const PIXELS: [u32; 3] = [16, 32, 64];

    /// Per-lane loads on workgroups of 8 (lavapipe's 256-bit SIMD width): any device.
    pub const PER_LANE: ConvGeometry = ConvGeometry {
        path: ConvPath::PerLane,
        lanes: 8,
        reads: ConvReads::Storage,
        pixels: Self::DEFAULT_PIXELS,
        winograd: Winograd::Off,
        winograd_input: ConvReads::Texture,
        register_tile: RegisterTile::SMALL,
        lane_sets: 2,
        one_channel_pixels: 1,
    };

    /// Subgroup row loads on workgroups of one subgroup of `lanes` (8, 16, 32 or 64).
    pub const fn subgroup(lanes: u32) -> ConvGeometry {
        ConvGeometry {
            path: ConvPath::Subgroup,
            lanes,
            reads: ConvReads::Storage,
            pixels: Self::DEFAULT_PIXELS,
            winograd: Winograd::Off,
            winograd_input: ConvReads::Texture,
            register_tile: RegisterTile::SMALL,
            lane_sets: 2,
            one_channel_pixels: 1,
        }
    }

    /// The tiled implicit GEMM on workgroups of at most `lanes` invocations (64, 128 or 256).
    pub const fn tiled(lanes: u32) -> ConvGeometry {
        ConvGeometry {
            path: ConvPath::Tiled,
            lanes,
            reads: ConvReads::Storage,
            pixels: Self::DEFAULT_PIXELS,
            winograd: Winograd::Off,
            winograd_input: ConvReads::Texture,
            register_tile: RegisterTile::SMALL,
            lane_sets: 2,
            one_channel_pixels: 1,
        }
    }

    /// The same geometry reading through `reads` (the tiled path ignores it and keeps its
    /// storage buffers).
    pub const fn with_reads(self, reads: ConvReads) -> ConvGeometry {
        let reads = match self.path {
            ConvPath::Tiled => ConvReads::Storage,
            _ => reads,
        };
        ConvGeometry { reads, ..self }
    }

    /// The same geometry running its 3x3 stride-1 convs as `winograd` says.
    pub const fn with_winograd(self, winograd: Winograd) -> ConvGeometry {
        ConvGeometry { winograd, ..self }
    }

    /// The same geometry keeping a Winograd conv's transformed input in `reads` (where the
    /// direct paths read through textures; see [`ConvGeometry::winograd_input`]).
    pub const fn with_winograd_input(self, winograd_input: ConvReads) -> ConvGeometry {
        ConvGeometry {
            winograd_input,
            ..self
        }
    }

    /// The same geometry with the tiled path accumulating `tile` a lane (the direct paths
    /// ignore it).
    pub const fn with_register_tile(self, register_tile: RegisterTile) -> ConvGeometry {
        ConvGeometry {
            register_tile,
            ..self
        }
    }

    /// The same geometry giving a lane of the narrow 1x1 convs `sets` channel groups (1 or 2,
    /// [`ConvGeometry::lane_sets`]; the tiled path ignores it).
    pub const fn with_lane_sets(self, sets: u32) -> ConvGeometry {
        let lane_sets = if sets >= 2 { 2 } else { 1 };
        ConvGeometry { lane_sets, ..self }
    }

    /// The same geometry giving a 3x3 conv of one output channel a lane `times` its pixels (4,
    /// or 1 for any other value; [`ConvGeometry::one_channel_pixels`]; the tiled path ignores it).
    pub const fn with_one_channel_pixels(self, times: u32) -> ConvGeometry {
        let one_channel_pixels = if times == 4 { 4 } else { 1 };
        ConvGeometry {
            one_channel_pixels,
            ..self
        }
    }

    /// The same geometry computing `pixels` output pixels a lane (the tiled path ignores it).
    pub const fn with_pixels(self, pixels: u32) -> ConvGeometry {
        let pixels = match self.path {
            ConvPath::Tiled => Self::DEFAULT_PIXELS,
            _ => pixels,
        };
        ConvGeometry { pixels, ..self }
    }
}

/// A bare [`ConvPath`]: per-lane and subgroup loads on workgroups of 8 lanes, the tiled path
/// on workgroups of up to 256.
impl From<ConvPath> for ConvGeometry {
    fn from(path: ConvPath) -> Self {
        match path {
            ConvPath::Tiled => ConvGeometry::tiled(256),
            path => ConvGeometry {
                path,
                lanes: 8,
                reads: ConvReads::Storage,
                pixels: ConvGeometry::DEFAULT_PIXELS,
                winograd: Winograd::Off,
                winograd_input: ConvReads::Texture,
                register_tile: RegisterTile::SMALL,
                lane_sets: 2,
                one_channel_pixels: 1,
            },
        }
    }
}

/// A storage buffer with the number of f32 elements it was created for.
#[derive(Clone, Debug)]
pub struct StorageBuffer {
    pub(crate) buffer: wgpu::Buffer,
    pub(crate) len: usize,
}

/// An `rgba32float` texture of weights or of a copied input (see [`ConvReads::Texture`]).
#[derive(Clone, Debug)]
pub(crate) struct TexelTexture {
    pub(crate) texture: wgpu::Texture,
    pub(crate) view: wgpu::TextureView,
    /// Texels a row (a power of two).
    pub(crate) width: u32,
    /// Texels allocated, padding included.
    pub(crate) texels: u64,
    /// Bytes a texel: 16 (`rgba32float`) or 8 (`rgba16float`).
    pub(crate) texel_bytes: u64,
}

/// How the weights that kernels read through textures are stored on the device
/// ([`ModelConfig::weights`](crate::ModelConfig::weights)). A texel of `rgba16float` reads as
/// the f32 of its f16 value, exactly, so f16 textures give the bits of f32 ones holding the
/// same values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
pub enum WeightPrecision {
    /// `rgba16float` for a tensor whose every value is an f16 exactly (always so for a
    /// tensor the file stores as F16, as the shipped models do), else `rgba32float`: half
    /// the memory at the same bits.
    #[default]
    AsStored,
    /// Always `rgba32float`.
    F32,
    /// Every conv and head weight rounded to the nearest f16 (ties to even) when the model
    /// is loaded, on every path: f16 textures where the kernels read textures, the rounded
    /// values in f32 buffers elsewhere, so the bits are the same on both. A value past f16's
    /// range is refused. For f32 files, an opt-in halving of the weights' memory at a
    /// measured error (docs/performance.md).
    F16,
}

impl WeightPrecision {
    /// The names the CLI and the Python package take.
    pub const NAMES: [(&'static str, WeightPrecision); 3] = [
        ("as-stored", WeightPrecision::AsStored),
        ("f32", WeightPrecision::F32),
        ("f16", WeightPrecision::F16),
    ];

    /// The precision a name of [`WeightPrecision::NAMES`] stands for (an error lists them).
    pub fn from_name(name: &str) -> Result<Self> {
        named(&Self::NAMES, "weights", name)
    }
}

/// Whether `v` is an f16 value exactly (its round trip through f16 keeps its bits).
pub(crate) fn is_f16(v: f32) -> bool {
    half::f16::from_f32(v).to_f32().to_bits() == v.to_bits()
}

impl TexelTexture {
    /// Records a copy of the first `texels` texels (vec4s) of `buffer` into it, row by row.
    pub(crate) fn copy_from(&self, enc: &mut wgpu::CommandEncoder, buffer: &wgpu::Buffer, texels: u64) {
        let width = u64::from(self.width);
        let texels = texels.min(self.texels);
        let (full, rest) = ((texels / width) as u32, (texels % width) as u32);
        let copy = |enc: &mut wgpu::CommandEncoder, row: u32, width: u32, rows: u32| {
            enc.copy_buffer_to_texture(
                wgpu::TexelCopyBufferInfo {
                    buffer,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: u64::from(row) * u64::from(self.width) * 16,
                        bytes_per_row: Some(self.width * 16),
                        rows_per_image: None,
                    },
                },
                wgpu::TexelCopyTextureInfo {
                    texture: &self.texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d { x: 0, y: row, z: 0 },
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::Extent3d {
                    width,
                    height: rows,
                    depth_or_array_layers: 1,
                },
            );
        };
        if full > 0 {
            copy(enc, 0, self.width, full);
        }
        if rest > 0 {
            copy(enc, full, rest, 1);
        }
    }
}

// The tests and benchmarks read these (through `internals`); the library its fields.
#[cfg_attr(not(feature = "internals"), allow(dead_code))]
impl StorageBuffer {
    /// The wgpu buffer (storage, copy source and destination).
    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buffer
    }

    /// Number of 4-byte elements it was created for.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it was created for no element (it still holds one, as WGSL requires).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl GpuContext {
    /// Creates a device of bayesdepth's own, as `options` say (see [`ContextOptions`]; the
    /// environment is not read: [`ContextOptions::from_env`] reads it where a caller wants it).
    ///
    /// The adapter: the first whose name contains [`ContextOptions::adapter`]
    /// (case-insensitive) or whose PCI bus id it is, else an error listing the adapters there
    /// are; without a name, the
    /// best of those wgpu enumerates, a discrete GPU before an integrated one before a virtual
    /// one before a CPU adapter such as lavapipe ("llvmpipe").
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new(options: ContextOptions) -> Result<Self> {
        pollster::block_on(Self::new_async(options))
    }

    /// What wgpu enumerates on `backends`, in its order: the adapters
    /// [`ContextOptions::with_adapter`] chooses from (by name or by
    /// [`wgpu::AdapterInfo::device_pci_bus_id`], which tells identical GPUs apart).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn adapters(backends: wgpu::Backends) -> Vec<wgpu::AdapterInfo> {
        pollster::block_on(instance(backends).enumerate_adapters(backends))
            .iter()
            .map(wgpu::Adapter::get_info)
            .collect()
    }

    /// [`GpuContext::new`] without blocking: the only way on the web, where the browser's
    /// WebGPU offers one adapter (`navigator.gpu.requestAdapter()`).
    pub async fn new_async(options: ContextOptions) -> Result<Self> {
        let adapters = instance(options.backends)
            .enumerate_adapters(options.backends)
            .await;
        if adapters.is_empty() {
            let why = if cfg!(target_arch = "wasm32") {
                "this browser offers no WebGPU adapter (navigator.gpu is missing, or \
                 requestAdapter() answered null: WebGPU may be switched off or unsupported)"
            } else {
                "wgpu enumerated no adapter for the backends asked for (a machine without a gpu \
                 needs a CPU adapter such as Mesa's lavapipe)"
            };
            return Err(Error::NoAdapter(why.into()));
        }
        let adapter = pick_adapter(adapters, options.adapter.as_deref())?;
        let info = adapter.get_info();
        let mut features = wgpu::Features::empty();
        if adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            features |= wgpu::Features::TIMESTAMP_QUERY;
        }
        if adapter.features().contains(wgpu::Features::SUBGROUP) {
            features |= wgpu::Features::SUBGROUP;
        }
        // 64-bit multiplies for the Philox generator (the same bits, fewer instructions).
        if adapter.features().contains(wgpu::Features::SHADER_INT64) {
            features |= wgpu::Features::SHADER_INT64;
        }
        let limits = match &options.limits {
            Some(limits) => limits.clone(),
            None => requested_limits(&adapter.limits()),
        };
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("bayesdepth"),
                required_features: features,
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| Error::DeviceRequest {
                adapter: info.name.clone(),
                reason: e.to_string(),
            })?;
        // Our own device: anything that escapes an error scope is reported, never a panic, and
        // a lost device is remembered so that every later call says so.
        device.on_uncaptured_error(Arc::new(|e| {
            log::error!("bayesdepth: uncaptured wgpu error: {e}");
        }));
        let lost = Arc::new(Mutex::new(None));
        let flag = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut lost) = flag.lock() {
                *lost = Some(format!("{reason:?}: {message}"));
            }
        });
        let mut ctx = Self::wrap(device, queue, info, &options)?;
        ctx.lost = lost;
        Ok(ctx)
    }

    /// Borrows a host application's device and queue (wgpu handles are reference counted:
    /// cloning them shares the device). The host keeps its own uncaptured-error handler and
    /// device-lost callback: bayesdepth captures the errors of its own calls with error
    /// scopes, and sees a lost device in its waits. Of `options`, the conv path, reads,
    /// Philox generator and compile threads apply (the adapter and limits are the host's); a
    /// path the device cannot run is an error.
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        options: &ContextOptions,
    ) -> Result<Self> {
        Self::wrap(device, queue, info, options)
    }

    fn wrap(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        options: &ContextOptions,
    ) -> Result<Self> {
        let limits = device.limits();
        let profile = DeviceProfile::read(&device, &info);
        let (mut conv, why) = profile.conv_choice();
        let mut conv_why = why.to_string();
        if let Some(path) = options.conv_path {
            conv = profile.geometry_of(path).ok_or_else(|| {
                Error::invalid(
                    "conv path",
                    format!("{path:?} cannot run on {} (profile {profile:?})", info.name),
                )
            })?;
            conv_why = "asked for by the context's options".into();
        }
        if let Some(reads) = options.conv_reads {
            conv = conv.with_reads(reads);
        }
        if let Some(pixels) = options.conv_pixels {
            check_pixels(pixels)?;
            conv = conv.with_pixels(pixels);
        }
        if let Some(tile) = options.register_tile {
            if conv.path == ConvPath::Tiled {
                let tiled = conv.with_register_tile(tile);
                if !profile.holds_tiles(tiled) {
                    return Err(Error::invalid(
                        "register tile",
                        format!(
                            "{tile:?} needs {} bytes of workgroup storage; {} has {}",
                            tiled_workgroup_bytes(tiled),
                            info.name,
                            profile.workgroup_storage_bytes
                        ),
                    ));
                }
                conv = tiled;
            }
        }
        if let Some(winograd) = options.winograd {
            // `auto` takes the device's thresholds where it has some.
            conv = conv.with_winograd(match (winograd, profile.winograd()) {
                (Winograd::Auto(_), own @ Winograd::Auto(_)) => own,
                (asked, _) => asked,
            });
        }
        Ok(Self {
            device,
            queue,
            info,
            limits,
            int64: profile.shader_int64 && !options.portable_philox,
            profile,
            conv,
            conv_why,
            compile_threads: options.compile_threads.max(1),
            lost: Arc::new(Mutex::new(None)),
            pipelines: Mutex::new(HashMap::new()),
            dummy: OnceLock::new(),
            dummy_texture: OnceLock::new(),
            #[cfg(target_arch = "wasm32")]
            deferred: Default::default(),
        })
    }

    /// The device (a clone shares it: wgpu handles are reference counted).
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The queue bayesdepth submits to.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// The adapter this device runs on.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// The device's limits (for an own device: [`wgpu::Limits::default`]).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Which conv kernel this device runs.
    pub fn conv_path(&self) -> ConvPath {
        self.conv.path
    }

    /// The device's facts the kernels' geometry comes from.
    #[cfg_attr(feature = "diagnostics", visibility::make(pub))]
    pub(crate) fn profile(&self) -> &DeviceProfile {
        &self.profile
    }

    /// The conv kernels' geometry on this device (from [`DeviceProfile::conv_choice`]
    /// unless forced by [`ContextOptions::conv_path`] or [`GpuContext::with_conv_path`]).
    #[cfg_attr(feature = "diagnostics", visibility::make(pub))]
    pub(crate) fn conv_geometry(&self) -> ConvGeometry {
        self.conv
    }

    /// Why the conv path is the one it is (`bayesdepth info` prints it).
    #[cfg_attr(feature = "diagnostics", visibility::make(pub))]
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub(crate) fn conv_reason(&self) -> &str {
        &self.conv_why
    }

    /// Why the device was lost, where it was (a device of bayesdepth's own, whose device-lost
    /// callback it set).
    pub fn lost(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|l| l.clone())
    }

    /// The same device running the conv path `path` in every predictor built on it from now
    /// on, where the device can (its geometry from [`DeviceProfile::geometry_of`]): to compare
    /// the paths on one device, or to force the tiled GPU path on lavapipe to test it.
    /// [`ContextOptions::conv_path`] does the same when the context is made. Weights are
    /// packed for the path they were loaded on: build models after choosing it.
    pub fn with_conv_path(self, path: ConvPath) -> Result<Self> {
        match self.profile.geometry_of(path) {
            Some(conv) => Ok(Self {
                conv,
                conv_why: "asked for by the caller".into(),
                ..self
            }),
            None => Err(Error::invalid(
                "conv path",
                format!(
                    "{path:?} cannot run on {} (profile {:?})",
                    self.info.name, self.profile
                ),
            )),
        }
    }

    /// The same device with its direct conv paths reading their weights from `weights` in
    /// every model built on it from now on ([`ContextOptions::conv_reads`] does the same when
    /// the context is made): to compare the two on one device. The tiled path keeps its buffer.
    pub fn with_reads(self, weights: ConvReads) -> Self {
        Self {
            conv: self.conv.with_reads(weights),
            ..self
        }
    }

    /// The same device running its 3x3 stride-1 convs as `winograd` says in every model
    /// built on it from now on ([`ContextOptions::winograd`] does the same when the context is
    /// made).
    pub fn with_winograd(self, winograd: Winograd) -> Self {
        Self {
            conv: self.conv.with_winograd(winograd),
            ..self
        }
    }

    /// The same device with its direct conv paths computing `pixels` output pixels a lane
    /// (16, 32 or 64, [`ConvGeometry::pixels`]) in every model built on it from now on
    /// ([`ContextOptions::conv_pixels`] does the same when the context is made).
    pub fn with_pixels(self, pixels: u32) -> Result<Self> {
        check_pixels(pixels)?;
        Ok(Self {
            conv: self.conv.with_pixels(pixels),
            ..self
        })
    }

    /// The same device with [`ConvGeometry::PER_LANE`] (its weights read where the device
    /// reads them) for every pipeline created from now on (the portable path, for tests and
    /// for comparing the two).
    #[cfg(feature = "internals")]
    pub fn without_subgroup_loads(self) -> Self {
        Self {
            conv: ConvGeometry::PER_LANE
                .with_reads(self.conv.reads)
                .with_pixels(self.conv.pixels)
                .with_lane_sets(self.conv.lane_sets)
                .with_one_channel_pixels(self.conv.one_channel_pixels)
                .with_winograd(self.conv.winograd),
            ..self
        }
    }

    /// The same device with the portable Philox generator (32-bit words only, as on a device
    /// without [`wgpu::Features::SHADER_INT64`]) in every pipeline created from now on: to
    /// test both generators on one device and to compare their speed
    /// ([`ContextOptions::portable_philox`] does the same when the context is made). It
    /// starts an empty pipeline cache.
    pub fn with_portable_philox(self) -> Self {
        Self {
            int64: false,
            pipelines: Mutex::new(HashMap::new()),
            ..self
        }
    }

    /// Whether this context's pipelines multiply the Philox generator's words in 64 bits.
    pub fn philox_int64(&self) -> bool {
        self.int64
    }

    /// The same device with the conv geometry `conv` for every pipeline created from now on,
    /// where the device can run it (subgroup loads need a fixed subgroup size of `lanes`; the
    /// tiled path 64, 128 or 256 lanes and its workgroup storage).
    #[cfg(feature = "internals")]
    pub fn with_conv_geometry(self, conv: ConvGeometry) -> Result<Self> {
        check_pixels(conv.pixels)?;
        let (min, max) = self.profile.subgroup_sizes;
        let fits = match conv.path {
            ConvPath::PerLane => conv.lanes >= 1 && conv.lanes <= self.profile.max_invocations,
            ConvPath::Subgroup => self.profile.subgroups && min == max && min == conv.lanes,
            ConvPath::Tiled => {
                [64, 128, 256].contains(&conv.lanes)
                    && conv.lanes <= self.profile.max_invocations
                    && RegisterTile::NAMES.iter().any(|&(_, t)| t == conv.register_tile)
                    && self.profile.holds_tiles(conv)
            }
        };
        if !fits {
            return Err(Error::invalid(
                "conv geometry",
                format!("{conv:?} does not fit the device's profile {:?}", self.profile),
            ));
        }
        Ok(Self { conv, ..self })
    }

    /// Waits until everything submitted so far has run (`during` names it in the error).
    #[cfg(not(target_arch = "wasm32"))]
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub(crate) fn wait(&self, during: &str) -> Result<()> {
        self.wait_for(None, None, during)
    }

    /// Waits until submission `index` (None: the latest) has run, at most `timeout` (None:
    /// as long as it takes): [`Error::Timeout`] past it, [`Error::DeviceLost`] where the
    /// device went away. Native only: the browser cannot block.
    #[cfg(not(target_arch = "wasm32"))]
    pub(crate) fn wait_for(
        &self,
        index: Option<wgpu::SubmissionIndex>,
        timeout: Option<std::time::Duration>,
        during: &str,
    ) -> Result<()> {
        self.check_lost(during)?;
        let polled = self.device.poll(wgpu::PollType::Wait {
            submission_index: index,
            timeout,
        });
        self.check_lost(during)?;
        match polled {
            Ok(_) => Ok(()),
            Err(wgpu::PollError::Timeout) => Err(Error::Timeout {
                during: during.to_string(),
                waited: timeout.unwrap_or_default(),
            }),
            Err(e) => {
                // A submission that never ran (a destroyed or lost device refuses them): one
                // more poll runs the device's maintenance, which calls the device-lost
                // callback once nothing is queued.
                let _ = self.device.poll(wgpu::PollType::Poll);
                self.check_lost(during)?;
                Err(Error::Gpu {
                    during: during.to_string(),
                    kind: crate::error::GpuErrorKind::Internal,
                    cause: crate::error::WgpuCause::of(&e),
                })
            }
        }
    }

    /// [`Error::DeviceLost`] where the device-lost callback has fired.
    pub(crate) fn check_lost(&self, during: &str) -> Result<()> {
        match self.lost() {
            Some(reason) => Err(Error::DeviceLost {
                during: during.to_string(),
                reason,
            }),
            None => Ok(()),
        }
    }

    /// Whether GPU timestamps can be taken (`bench --profile`).
    pub fn has_timestamps(&self) -> bool {
        self.device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Runs `f` inside validation and out-of-memory error scopes and turns whatever they caught
    /// into [`Error::OutOfMemory`] or [`Error::Gpu`] naming `during`.
    ///
    /// On the web the scopes' pops are promises that the browser answers later: they are kept
    /// and [`GpuContext::settle`] awaits them, at the end of each async step
    /// (`Predictor::new_async`, `predict_async`).
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn scoped<T>(&self, during: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        // Popped innermost first, here and now; only the answers may come later.
        let validation = validation.pop();
        let oom = oom.pop();
        #[cfg(not(target_arch = "wasm32"))]
        if let Some(e) = pollster::block_on(validation).or(pollster::block_on(oom)) {
            return Err(Error::from_wgpu(during, &e));
        }
        #[cfg(target_arch = "wasm32")]
        self.deferred.borrow_mut().push((
            during.to_string(),
            Box::pin(async move { validation.await.or(oom.await) }),
        ));
        out
    }

    /// Awaits the error scopes left pending since the last call and returns the first error
    /// they caught. Native scopes are checked as each call returns, so there it has nothing
    /// to wait for; on the web, a step's calls report their errors here.
    pub async fn settle(&self) -> Result<()> {
        #[cfg(target_arch = "wasm32")]
        {
            let pending = std::mem::take(&mut *self.deferred.borrow_mut());
            let mut first = None;
            for (during, pops) in pending {
                if let Some(e) = pops.await {
                    first.get_or_insert_with(|| Error::from_wgpu(&during, &e));
                }
            }
            if let Some(e) = first {
                return Err(e);
            }
        }
        Ok(())
    }

    /// Checks that a storage binding of `len_bytes` fits the device's limits.
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn check_binding_size(&self, what: &str, len_bytes: u64) -> Result<()> {
        let checks = [
            (
                "max_storage_buffer_binding_size",
                self.limits.max_storage_buffer_binding_size,
            ),
            ("max_buffer_size", self.limits.max_buffer_size),
        ];
        for (limit_name, limit_bytes) in checks {
            if len_bytes > limit_bytes {
                return Err(Error::DeviceLimit {
                    what: what.to_string(),
                    requested: len_bytes,
                    limit: limit_bytes,
                    unit: "bytes",
                    limit_name,
                });
            }
        }
        Ok(())
    }

    /// An `rgba32float` texture of `texels`, laid row after row [`texture_width`] texels wide
    /// (the last row zero-padded), for `textureLoad` (see [`ConvReads`]).
    pub(crate) fn texture_from(&self, label: &str, texels: &[[f32; 4]]) -> Result<TexelTexture> {
        self.filled_texture(label, texels.to_vec(), wgpu::TextureFormat::Rgba32Float)
    }

    /// A texture of `format` holding `texels` ([`texture_width`] a row, zero past them).
    fn filled_texture<T: bytemuck::Pod + Default>(
        &self,
        label: &str,
        mut texels: Vec<T>,
        format: wgpu::TextureFormat,
    ) -> Result<TexelTexture> {
        let width = texture_width(texels.len());
        let rows = self.texture_rows(label, texels.len() as u64, width)?;
        texels.resize(rows as usize * width as usize, T::default());
        self.texture(label, width, rows, Some(bytemuck::cast_slice(&texels)), format, wgpu::TextureUsages::empty())
    }

    /// A weight texture of `texels` stored as `precision` says: `rgba16float` where the
    /// values are all f16 (they were rounded to f16 before for [`WeightPrecision::F16`]),
    /// else as [`GpuContext::texture_from`].
    pub(crate) fn weight_texture(
        &self,
        label: &str,
        texels: &[[f32; 4]],
        precision: WeightPrecision,
    ) -> Result<TexelTexture> {
        let half = precision != WeightPrecision::F32 && texels.iter().flatten().all(|&v| is_f16(v));
        if !half {
            return self.texture_from(label, texels);
        }
        let bits: Vec<[u16; 4]> = texels
            .iter()
            .map(|t| t.map(|v| half::f16::from_f32(v).to_bits()))
            .collect();
        self.filled_texture(label, bits, wgpu::TextureFormat::Rgba16Float)
    }

    /// A weight texture of `texels` texels whose `bytes` are already in `format`'s layout,
    /// [`texture_width`] texels a row, padded to whole rows (see [`texel_rows`]): what a
    /// streamed ensemble's slot is made from.
    pub(crate) fn texture_of_bytes(
        &self,
        label: &str,
        texels: usize,
        bytes: &[u8],
        format: wgpu::TextureFormat,
    ) -> Result<TexelTexture> {
        let width = texture_width(texels);
        let rows = self.texture_rows(label, texels as u64, width)?;
        self.texture(label, width, rows, Some(bytes), format, wgpu::TextureUsages::empty())
    }

    /// Rewrites a weight texture with `bytes` of its whole layout (another ensemble member's
    /// weights, streamed into a slot, in the slot's format). The write lands before the next
    /// submission's work and after everything submitted before.
    pub(crate) fn write_texture_bytes(&self, t: &TexelTexture, bytes: &[u8]) -> Result<()> {
        if bytes.len() as u64 != t.texels * t.texel_bytes {
            return Err(Error::internal(
                "weight slot",
                format!(
                    "{} bytes for a slot of {} texels of {} bytes",
                    bytes.len(),
                    t.texels,
                    t.texel_bytes
                ),
            ));
        }
        let rows = (t.texels / u64::from(t.width)) as u32;
        self.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &t.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            bytes,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(t.width * t.texel_bytes as u32),
                rows_per_image: Some(rows),
            },
            wgpu::Extent3d {
                width: t.width,
                height: rows,
                depth_or_array_layers: 1,
            },
        );
        Ok(())
    }

    /// Rewrites a buffer of [`GpuContext::storage_from`] with as many 4-byte values (another
    /// member's weights, streamed into a slot), ordered as
    /// [`GpuContext::write_weight_texture`] is.
    pub(crate) fn write_storage<T: bytemuck::Pod>(&self, b: &StorageBuffer, data: &[T]) -> Result<()> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.len() != b.len * 4 {
            return Err(Error::internal(
                "weight slot",
                format!("{} bytes for a slot of {} words", bytes.len(), b.len),
            ));
        }
        if !bytes.is_empty() {
            self.queue.write_buffer(&b.buffer, 0, bytes);
        }
        Ok(())
    }

    /// A zeroed `rgba32float` texture that holds `texels`, [`ACTIVATION_TEXTURE_WIDTH`]
    /// texels a row, to copy a tensor's buffer into (see [`ConvReads::Texture`]).
    pub(crate) fn input_texture(&self, label: &str, texels: u64) -> Result<TexelTexture> {
        let width = ACTIVATION_TEXTURE_WIDTH;
        let rows = self.texture_rows(label, texels, width)?;
        self.texture(label, width, rows, None, wgpu::TextureFormat::Rgba32Float, wgpu::TextureUsages::empty())
    }

    /// Rows of `width` texels that hold `texels` (at least one), within the device's limit.
    fn texture_rows(&self, label: &str, texels: u64, width: u32) -> Result<u32> {
        let rows = texels.max(1).div_ceil(u64::from(width));
        let max = self.limits.max_texture_dimension_2d;
        if rows > u64::from(max) || width > max {
            return Err(Error::DeviceLimit {
                what: format!("`{label}` ({texels} texels, {width} a row)"),
                requested: rows.max(u64::from(width)),
                limit: u64::from(max),
                unit: "texels",
                limit_name: "max_texture_dimension_2d",
            });
        }
        Ok(rows as u32)
    }

    /// An `rgba32float` texture of at least `texels` texels in rows of
    /// [`ACTIVATION_TEXTURE_WIDTH`] that a kernel writes with `textureStore` and the next
    /// reads with `textureLoad` (a Winograd conv's transformed input).
    pub(crate) fn storage_texture(&self, label: &str, texels: u64) -> Result<TexelTexture> {
        let width = ACTIVATION_TEXTURE_WIDTH;
        let rows = self.texture_rows(label, texels, width)?;
        self.texture(label, width, rows, None, wgpu::TextureFormat::Rgba32Float, wgpu::TextureUsages::STORAGE_BINDING)
    }

    /// A 2-D texture of `rows` rows of `width` texels in `format`, filled with `data` where
    /// given, bound and copied into, and `usage` besides.
    fn texture(
        &self,
        label: &str,
        width: u32,
        rows: u32,
        data: Option<&[u8]>,
        format: wgpu::TextureFormat,
        usage: wgpu::TextureUsages,
    ) -> Result<TexelTexture> {
        let desc = wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width,
                height: rows,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST | usage,
            view_formats: &[],
        };
        let texture = self.scoped(&format!("creating `{label}`"), || {
            Ok(match data {
                Some(data) => self.device.create_texture_with_data(
                    &self.queue,
                    &desc,
                    wgpu::util::TextureDataOrder::LayerMajor,
                    data,
                ),
                None => self.device.create_texture(&desc),
            })
        })?;
        let view = texture.create_view(&Default::default());
        Ok(TexelTexture {
            texture,
            view,
            width,
            texels: u64::from(width) * u64::from(rows),
            texel_bytes: u64::from(format.block_copy_size(None).unwrap_or(16)),
        })
    }

    /// A 1x1 texture bound where a kernel's texture input is unused.
    pub(crate) fn dummy_texture(&self) -> Result<&TexelTexture> {
        if let Some(d) = self.dummy_texture.get() {
            return Ok(d);
        }
        let d = self.texture(
            "unused texture input",
            1,
            1,
            None,
            wgpu::TextureFormat::Rgba32Float,
            wgpu::TextureUsages::empty(),
        )?;
        Ok(self.dummy_texture.get_or_init(|| d))
    }

    /// A zero-filled f32 storage buffer of `len` elements (at least one, as WGSL requires).
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn storage_zeroed(&self, label: &str, len: usize) -> Result<StorageBuffer> {
        let len_bytes = (len.max(1) as u64) * 4;
        self.check_binding_size(label, len_bytes)?;
        let buffer = self.scoped(&format!("creating `{label}`"), || {
            Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: len_bytes,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }))
        })?;
        Ok(StorageBuffer { buffer, len })
    }

    /// A storage buffer holding `data` (f32 or any plain 4-byte type).
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn storage_from<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> Result<StorageBuffer> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        self.check_binding_size(label, bytes.len() as u64)?;
        let len = bytes.len() / 4;
        let padded;
        let contents = if bytes.is_empty() {
            padded = vec![0u8; 4];
            &padded[..]
        } else if !bytes.len().is_multiple_of(4) {
            let mut v = bytes.to_vec();
            v.resize(bytes.len().div_ceil(4) * 4, 0);
            padded = v;
            &padded[..]
        } else {
            bytes
        };
        let buffer = self.scoped(&format!("creating `{label}`"), || {
            Ok(self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage: wgpu::BufferUsages::STORAGE
                        | wgpu::BufferUsages::COPY_SRC
                        | wgpu::BufferUsages::COPY_DST,
                }))
        })?;
        Ok(StorageBuffer { buffer, len })
    }

    /// A small buffer bound where a kernel's optional input is absent (never read).
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn dummy(&self) -> Result<&StorageBuffer> {
        if let Some(d) = self.dummy.get() {
            return Ok(d);
        }
        let d = self.storage_zeroed("unused input", 4)?;
        Ok(self.dummy.get_or_init(|| d))
    }

    /// A uniform buffer holding `value`, writable later with `queue.write_buffer`.
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> Result<wgpu::Buffer> {
        self.scoped(&format!("creating `{label}`"), || {
            Ok(self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: bytemuck::bytes_of(value),
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                }))
        })
    }

    /// Copies `len_bytes` of `buffer` from `offset` to the CPU, waiting for all work before it.
    #[cfg(not(target_arch = "wasm32"))]
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub(crate) fn read_bytes(
        &self,
        buffer: &wgpu::Buffer,
        offset: u64,
        len_bytes: u64,
    ) -> Result<Vec<u8>> {
        pollster::block_on(self.read_bytes_async(buffer, offset, len_bytes, Wait::blocking()))
    }

    /// [`GpuContext::read_bytes`] as a future, waiting as `wait` says.
    pub(crate) async fn read_bytes_async(
        &self,
        buffer: &wgpu::Buffer,
        offset: u64,
        len_bytes: u64,
        wait: Wait,
    ) -> Result<Vec<u8>> {
        let label = "readback staging";
        if len_bytes == 0 {
            return Ok(Vec::new());
        }
        let (staging, copied) = self.scoped("readback", || {
            let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: len_bytes,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut encoder = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
            encoder.copy_buffer_to_buffer(buffer, offset, &staging, 0, len_bytes);
            Ok((staging, self.queue.submit([encoder.finish()])))
        })?;
        // What is read is ready when this copy is.
        let wait = Wait {
            index: Some(copied),
            ..wait
        };
        self.mapped(&staging, label, wait, |bytes| bytes.to_vec()).await
    }

    /// Maps a whole MAP_READ buffer once all submitted work is done, copies it out and unmaps
    /// it; `what` names it in errors.
    #[cfg(not(target_arch = "wasm32"))]
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    // The tests read buffers back through it (the library itself reads asynchronously).
    #[cfg(any(test, feature = "internals"))]
    pub(crate) fn map_read(&self, buffer: &wgpu::Buffer, what: &str) -> Result<Vec<u8>> {
        pollster::block_on(self.map_read_async(buffer, what))
    }

    /// [`GpuContext::map_read`] as a future (see [`GpuContext::mapped`]), blocking natively.
    #[cfg(any(test, feature = "internals"))]
    pub(crate) async fn map_read_async(&self, buffer: &wgpu::Buffer, what: &str) -> Result<Vec<u8>> {
        self.mapped(buffer, what, Wait::blocking(), |bytes| bytes.to_vec())
            .await
    }

    /// Maps a whole MAP_READ buffer once the work before it has run, hands its bytes to `f`
    /// and unmaps it, on every path: an error, a timeout, the future dropped before it ends.
    ///
    /// How it waits ([`Wait`]): blocking, natively the poll waits for the submission (up to
    /// the timeout); not blocking, natively each poll of the future polls the device once and
    /// asks to be polled again, so the calling thread is never held (an executor runs other
    /// tasks in between); on the web the browser maps the buffer and wakes the future.
    pub(crate) async fn mapped<R>(
        &self,
        buffer: &wgpu::Buffer,
        what: &str,
        wait: Wait,
        f: impl FnOnce(&[u8]) -> R,
    ) -> Result<R> {
        let fail = |reason: String| Error::Readback {
            buffer: what.to_string(),
            reason,
        };
        // Errors of the calls before this one (the web's pending scopes) come first.
        self.settle().await?;
        self.check_lost(what)?;
        let (tx, rx) = super::handoff::handoff();
        // From here on the buffer is being mapped: the guard unmaps it whatever happens (a
        // pending map is cancelled), or every later readback through it fails.
        let guard = Unmap(buffer);
        buffer.map_async(wgpu::MapMode::Read, .., move |r| tx.send(r));
        #[cfg(not(target_arch = "wasm32"))]
        let answer = if wait.blocking {
            self.wait_for(wait.index, wait.timeout, what)?;
            // The callback comes with the poll that sees the buffer's last use done: where
            // that came after the submission waited for, wait for the rest too.
            if !rx.is_answered() {
                self.wait_for(None, wait.timeout, what)?;
            }
            rx.await
        } else {
            let deadline = wait.timeout.map(|t| (std::time::Instant::now() + t, t));
            PollUntil {
                ctx: self,
                rx,
                deadline,
                what,
            }
            .await?
        };
        #[cfg(target_arch = "wasm32")]
        let answer = {
            // The browser maps the buffer when the work before it is done: nothing to wait on.
            let _ = wait;
            rx.await
        };
        answer
            .ok_or_else(|| fail("the mapping callback was dropped unanswered".into()))?
            .map_err(|e| fail(e.to_string()))?;
        let out = buffer
            .get_mapped_range(..)
            .map(|view| f(&view))
            .map_err(|e| fail(e.to_string()));
        drop(guard);
        out
    }

    /// Waits, as `wait` says, until the work submitted so far has run: blocking natively
    /// through [`GpuContext::wait_for`]; not blocking, until the queue's work-done callback
    /// answers (natively each poll of the future polls the device once, as
    /// [`GpuContext::mapped`] does; on the web the browser answers it). `what` names the
    /// work in errors.
    pub(crate) async fn finished(&self, wait: Wait, what: &str) -> Result<()> {
        #[cfg(not(target_arch = "wasm32"))]
        if wait.blocking {
            return self.wait_for(wait.index, wait.timeout, what);
        }
        self.settle().await?;
        self.check_lost(what)?;
        let (tx, rx) = super::handoff::handoff();
        self.queue.on_submitted_work_done(move || tx.send(()));
        #[cfg(not(target_arch = "wasm32"))]
        let answer = PollUntil {
            ctx: self,
            rx,
            deadline: wait.timeout.map(|t| (std::time::Instant::now() + t, t)),
            what,
        }
        .await?;
        #[cfg(target_arch = "wasm32")]
        let answer = {
            let _ = wait;
            rx.await
        };
        answer.ok_or_else(|| Error::internal(what, "the work-done callback was dropped unanswered"))
    }

    /// Reads a whole f32 storage buffer back.
    #[cfg(not(target_arch = "wasm32"))]
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    // The tests read buffers back through it (the library itself reads asynchronously).
    #[cfg(any(test, feature = "internals"))]
    pub(crate) fn read_f32(&self, buffer: &StorageBuffer) -> Result<Vec<f32>> {
        pollster::block_on(self.read_f32_async(buffer, Wait::blocking()))
    }

    /// [`GpuContext::read_f32`] as a future, waiting as `wait` says.
    pub(crate) async fn read_f32_async(&self, buffer: &StorageBuffer, wait: Wait) -> Result<Vec<f32>> {
        let bytes = self
            .read_bytes_async(&buffer.buffer, 0, buffer.len as u64 * 4, wait)
            .await?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Reads a whole u32 storage buffer back.
    #[cfg(not(target_arch = "wasm32"))]
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    #[cfg(any(test, feature = "internals"))]
    pub(crate) fn read_u32(&self, buffer: &StorageBuffer) -> Result<Vec<u32>> {
        let bytes = self.read_bytes(&buffer.buffer, 0, buffer.len as u64 * 4)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Number of distinct pipelines created so far.
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.lock().map_or(0, |c| c.len())
    }

    /// Creates (or fetches from the cache) the compute pipeline for a composed shader source.
    /// Pipelines are keyed by their source, so layers with the same specialization share one.
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn pipeline(&self, label: &str, source: &str) -> Result<Arc<wgpu::ComputePipeline>> {
        if let Some(p) = self.cached_pipeline(source)? {
            return Ok(p);
        }
        // Created outside the lock, so that `prepare_pipelines` can build several at once; if
        // two threads race for one source, the first to finish is kept. Cached under the
        // source as composed: a context fits every source the same way.
        let fitted = self.fit(source)?;
        let text = fitted.as_deref().unwrap_or(source);
        let pipeline = Arc::new(self.scoped(&format!("creating pipeline `{label}`"), || {
            let module = self
                .device
                .create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(label),
                    source: wgpu::ShaderSource::Wgsl(text.into()),
                });
            Ok(self
                .device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(label),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                }))
        })?);
        Ok(self
            .pipeline_cache()?
            .entry(source.to_string())
            .or_insert(pipeline)
            .clone())
    }

    /// Creates the pipelines of `sources` (label, source) that the cache lacks, on up to
    /// [`ContextOptions::compile_threads`] threads (the calling thread alone by default). Most of a start with Mesa's shader cache warm is naga and the driver
    /// turning the large unrolled conv shaders into pipelines, one independent job each.
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn prepare_pipelines(&self, sources: &[(&str, String)]) -> Result<()> {
        let mut todo: Vec<&(&str, String)> = Vec::new();
        for entry in sources {
            if self.cached_pipeline(&entry.1)?.is_none() && !todo.iter().any(|t| t.1 == entry.1) {
                todo.push(entry);
            }
        }
        let one_by_one = |todo: &[&(&str, String)]| {
            todo.iter()
                .try_for_each(|(label, source)| self.pipeline(label, source).map(drop))
        };
        // The web has no threads: one pipeline after another there.
        #[cfg(target_arch = "wasm32")]
        return one_by_one(&todo);
        #[cfg(not(target_arch = "wasm32"))]
        {
            let threads = self.compile_threads.min(todo.len());
            if threads <= 1 {
                return one_by_one(&todo);
            }
            let next = std::sync::atomic::AtomicUsize::new(0);
            std::thread::scope(|scope| {
                let workers: Vec<_> = (0..threads)
                    .map(|_| {
                        scope.spawn(|| -> Result<()> {
                            loop {
                                let Some((label, source)) =
                                    todo.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
                                else {
                                    return Ok(());
                                };
                                self.pipeline(label, source)?;
                            }
                        })
                    })
                    .collect();
                workers.into_iter().try_for_each(|w| {
                    w.join().map_err(|_| {
                        Error::internal("pipeline creation", "a worker thread panicked")
                    })?
                })
            })
        }
    }

    /// A composed kernel source fitted to this device, where it needs it (None: unchanged).
    /// Kernels are composed without knowing the device; this is the one place where its
    /// features change their text. The browser's WGSL compiler wants subgroup builtins
    /// declared (naga 30 refuses the directive, unimplemented there, and needs none; only
    /// conv2d.wgsl's subgroup variant takes a subgroup builtin). With 64-bit integers, the
    /// Philox generator multiplies in one instruction ([`philox::with_int64_mul`]).
    fn fit(&self, source: &str) -> Result<Option<String>> {
        let mut fitted = None;
        if self.int64 {
            fitted = philox::with_int64_mul(source)?;
        }
        if self.info.backend == wgpu::Backend::BrowserWebGpu
            && source.contains("@builtin(subgroup_")
        {
            let text = fitted.as_deref().unwrap_or(source);
            fitted = Some(format!("enable subgroups;\n{text}"));
        }
        Ok(fitted)
    }

    fn pipeline_cache(
        &self,
    ) -> Result<std::sync::MutexGuard<'_, HashMap<String, Arc<wgpu::ComputePipeline>>>> {
        self.pipelines
            .lock()
            .map_err(|_| Error::internal("pipeline cache", "a thread panicked while holding it"))
    }

    fn cached_pipeline(&self, source: &str) -> Result<Option<Arc<wgpu::ComputePipeline>>> {
        Ok(self.pipeline_cache()?.get(source).cloned())
    }

    /// Creates a bind group for binding group 0 of `pipeline` with `entries` (binding i gets
    /// `entries[i]`), inside an error scope.
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    pub(crate) fn bind_group(
        &self,
        label: &str,
        pipeline: &wgpu::ComputePipeline,
        entries: &[wgpu::BindingResource<'_>],
    ) -> Result<wgpu::BindGroup> {
        self.scoped(&format!("binding `{label}`"), || {
            let layout = pipeline.get_bind_group_layout(0);
            let entries: Vec<wgpu::BindGroupEntry<'_>> = entries
                .iter()
                .enumerate()
                .map(|(i, r)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: r.clone(),
                })
                .collect();
            Ok(self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(label),
                layout: &layout,
                entries: &entries,
            }))
        })
    }

    /// Records `f` into a fresh encoder, submits it and waits for the device, inside error
    /// scopes.
    #[cfg(not(target_arch = "wasm32"))]
    #[cfg_attr(feature = "internals", visibility::make(pub))]
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub(crate) fn run(&self, label: &str, f: impl FnOnce(&mut wgpu::CommandEncoder)) -> Result<()> {
        self.scoped(label, || {
            let mut encoder = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
            f(&mut encoder);
            self.queue.submit([encoder.finish()]);
            Ok(())
        })?;
        self.wait(label)
    }
}

/// How [`GpuContext::mapped`] waits for the work before a readback (the web always awaits
/// the browser).
#[derive(Clone, Debug, Default)]
#[cfg_attr(target_arch = "wasm32", allow(dead_code))]
pub(crate) struct Wait {
    /// The submission to wait for (None: the latest).
    pub index: Option<wgpu::SubmissionIndex>,
    /// The longest wait (None: as long as it takes).
    pub timeout: Option<std::time::Duration>,
    /// Block the calling thread (native only; the web never blocks).
    pub blocking: bool,
}

#[cfg_attr(target_arch = "wasm32", allow(dead_code))]
impl Wait {
    /// Blocking, for the latest submission, as long as it takes.
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub(crate) fn blocking() -> Self {
        Self {
            blocking: true,
            ..Self::default()
        }
    }
}

/// Unmaps a buffer when dropped (a pending map is cancelled, its callback answered with an
/// error).
struct Unmap<'a>(&'a wgpu::Buffer);

impl Drop for Unmap<'_> {
    fn drop(&mut self) {
        self.0.unmap();
    }
}

/// A future that polls the device once per poll of its own, until the map callback has
/// answered (the answer, or None where it was dropped), the deadline has passed
/// ([`Error::Timeout`]) or the device is lost.
#[cfg(not(target_arch = "wasm32"))]
struct PollUntil<'a, T> {
    ctx: &'a GpuContext,
    rx: super::handoff::Receiver<T>,
    /// When to stop, and the timeout it came from.
    deadline: Option<(std::time::Instant, std::time::Duration)>,
    what: &'a str,
}

#[cfg(not(target_arch = "wasm32"))]
impl<T> std::future::Future for PollUntil<'_, T> {
    type Output = Result<Option<T>>;

    fn poll(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Self::Output> {
        use std::task::Poll;
        if let Err(e) = self.ctx.check_lost(self.what) {
            return Poll::Ready(Err(e));
        }
        // Runs the callbacks of whatever has finished; never waits.
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        if let Poll::Ready(answer) = std::pin::Pin::new(&mut self.rx).poll(cx) {
            return Poll::Ready(Ok(answer));
        }
        if let Some((at, timeout)) = self.deadline {
            if std::time::Instant::now() >= at {
                return Poll::Ready(Err(Error::Timeout {
                    during: self.what.to_string(),
                    waited: timeout,
                }));
            }
        }
        // Nothing will wake this future natively but another poll of the device: ask for one.
        cx.waker().wake_by_ref();
        Poll::Pending
    }
}

/// A wgpu instance on `backends` without the validation layers (slow, and they print to
/// stderr): wgpu's own validation stays.
fn instance(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    desc.flags.remove(wgpu::InstanceFlags::VALIDATION);
    desc.flags.remove(wgpu::InstanceFlags::DEBUG);
    wgpu::Instance::new(desc)
}

/// Whether `wanted` names the adapter: its name contains it (case-insensitive), or it is the
/// adapter's PCI bus id (`0000:01:00.0`), which tells identical GPUs apart.
fn names_adapter(info: &wgpu::AdapterInfo, wanted: &str) -> bool {
    names(&info.name, &info.device_pci_bus_id, wanted)
}

/// [`names_adapter`] of an adapter's name and PCI bus id ("" where the driver does not say).
fn names(name: &str, pci_bus_id: &str, wanted: &str) -> bool {
    let wanted = wanted.to_lowercase();
    name.to_lowercase().contains(&wanted)
        || (!pci_bus_id.is_empty() && pci_bus_id.to_lowercase() == wanted)
}

/// The adapter that `wanted` names ([`names_adapter`]), else the best by device type.
fn pick_adapter(adapters: Vec<wgpu::Adapter>, wanted: Option<&str>) -> Result<wgpu::Adapter> {
    let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
    if let Some(wanted) = wanted {
        return adapters
            .into_iter()
            .find(|a| names_adapter(&a.get_info(), wanted))
            .ok_or_else(|| {
                Error::NoAdapter(format!(
                    "the adapter asked for is `{wanted}` but the adapters are {names:?}"
                ))
            });
    }
    let rank = |t: wgpu::DeviceType| match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    adapters
        .into_iter()
        .min_by_key(|a| rank(a.get_info().device_type))
        .ok_or_else(|| Error::NoAdapter("no adapter".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(subgroups: bool, min: u32, max: u32) -> DeviceProfile {
        DeviceProfile {
            device_type: wgpu::DeviceType::Cpu,
            subgroup_sizes: (min, max),
            subgroups,
            max_invocations: 256,
            workgroup_storage_bytes: 16384,
            max_storage_binding_bytes: 128 << 20,
            max_storage_buffers: 8,
            shader_f16: false,
            shader_int64: false,
            // Not Mesa: buffer reads (the Mesa test below sets its own).
            driver_info: String::new(),
            max_texture_dim: 8192,
            f16_pairs: true,
            host_isa: HostIsa::Avx2,
            host_vendor: HostVendor::Amd,
        }
    }

    #[test]
    fn an_adapter_is_named_by_part_of_its_name_or_by_its_whole_pci_bus_id() {
        let h100 = "NVIDIA H100 80GB HBM3";
        let (a, b) = ("0000:1B:00.0", "0000:9a:00.0");
        assert!(names(h100, a, "h100") && names(h100, b, "H100"));
        assert!(names(h100, a, "0000:1b:00.0") && !names(h100, b, "0000:1b:00.0"));
        // A bus id is matched whole, never as a part.
        assert!(!names(h100, a, "1b:00"));
        assert!(!names(h100, "", "0000:1b:00.0"), "an unknown bus id is no match");
    }

    #[test]
    fn convs_read_through_textures_on_lavapipe() {
        let mesa = |driver: &str| DeviceProfile {
            driver_info: driver.into(),
            ..profile(true, 8, 8)
        };
        let old = mesa("Mesa 22.3.6 (LLVM 15.0.6)");
        assert_eq!(old.mesa_version(), Some((22, 3)));
        assert_eq!(old.conv_reads(), ConvReads::Texture);
        assert_eq!(
            old.conv_geometry(),
            ConvGeometry::subgroup(8)
                .with_reads(ConvReads::Texture)
                .with_one_channel_pixels(4)
                .with_winograd(old.winograd())
        );
        assert_eq!(
            old.geometry_of(ConvPath::PerLane).map(|g| g.reads),
            Some(ConvReads::Texture)
        );
        // The tiled path keeps its buffer.
        assert_eq!(
            old.geometry_of(ConvPath::Tiled).map(|g| g.reads),
            Some(ConvReads::Storage)
        );
        let new = mesa("Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)");
        assert_eq!(new.mesa_version(), Some((25, 0)));
        assert_eq!(new.conv_reads(), ConvReads::Texture);
        // Not Mesa, not a CPU, or textures too small: the buffer.
        assert_eq!(mesa("NVIDIA 550.54").mesa_version(), None);
        assert_eq!(mesa("").conv_reads(), ConvReads::Storage);
        let gpu = DeviceProfile {
            device_type: wgpu::DeviceType::IntegratedGpu,
            ..old.clone()
        };
        assert_eq!(gpu.conv_reads(), ConvReads::Storage);
        let small = DeviceProfile {
            max_texture_dim: WEIGHT_TEXTURE_WIDTH - 1,
            f16_pairs: true,
            ..old
        };
        assert_eq!(small.conv_reads(), ConvReads::Storage);
    }

    #[test]
    fn lavapipe_after_mesa_22_computes_fewer_pixels_and_channel_sets_a_lane() {
        let mesa = |driver: &str| DeviceProfile {
            driver_info: driver.into(),
            ..profile(true, 8, 8)
        };
        let old = mesa("Mesa 22.3.6 (LLVM 15.0.6)");
        assert_eq!(old.direct_pixels(), 64);
        assert_eq!(old.conv_geometry().pixels, 64);
        // And two channel groups a lane of the narrow 1x1 convs (one after Mesa 22), a knob
        // of its own: forcing the pixels leaves it.
        assert_eq!(old.lane_sets(), 2);
        assert_eq!(old.conv_geometry().lane_sets, 2);
        assert_eq!(old.conv_geometry().with_pixels(16).lane_sets, 2);
        for driver in ["Mesa 23.0.4", "Mesa 24.2.8-1ubuntu1", "Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)"] {
            let new = mesa(driver);
            assert_eq!(new.direct_pixels(), 16, "{driver}");
            assert_eq!(new.conv_geometry().pixels, 16, "{driver}");
            assert_eq!(new.lane_sets(), 1, "{driver}");
            assert_eq!(new.conv_geometry().lane_sets, 1, "{driver}");
            assert_eq!(new.conv_geometry().with_pixels(64).lane_sets, 1, "{driver}");
            assert_eq!(new.geometry_of(ConvPath::PerLane).map(|g| g.pixels), Some(16));
            // The tiled path has its own tile.
            assert_eq!(new.geometry_of(ConvPath::Tiled).map(|g| g.pixels), Some(64));
        }
        // Not Mesa (SwiftShader), or Mesa on a GPU: 64.
        assert_eq!(mesa("SwiftShader driver").direct_pixels(), 64);
        assert_eq!(mesa("SwiftShader driver").lane_sets(), 2);
        // Four times the pixels for a 3x3 conv of one channel a lane on Mesa 22 only.
        assert_eq!(old.one_channel_pixels(), 4);
        assert_eq!(old.conv_geometry().one_channel_pixels, 4);
        assert_eq!(old.conv_geometry().with_pixels(16).one_channel_pixels, 4);
        assert_eq!(mesa("Mesa 25.0.7").one_channel_pixels(), 1);
        assert_eq!(mesa("Mesa 25.0.7").conv_geometry().one_channel_pixels, 1);
        assert_eq!(mesa("SwiftShader driver").one_channel_pixels(), 1);
        let gpu = DeviceProfile {
            device_type: wgpu::DeviceType::IntegratedGpu,
            ..mesa("Mesa 25.0.7")
        };
        assert_eq!(gpu.direct_pixels(), 64);
        assert_eq!(gpu.lane_sets(), 2);
        assert_eq!(ConvGeometry::PER_LANE.with_lane_sets(5).lane_sets, 2);
        assert_eq!(ConvGeometry::PER_LANE.with_lane_sets(0).lane_sets, 1);
        assert_eq!(ConvGeometry::tiled(256).with_pixels(16).pixels, 64);
        assert!(check_pixels(24).is_err() && check_pixels(16).is_ok());
    }

    /// Mesa 22.3's lavapipe at its own 256 bits, as wgpu enumerates it.
    fn lavapipe_22() -> wgpu::AdapterInfo {
        wgpu::AdapterInfo {
            name: "llvmpipe (LLVM 15.0.6, 256 bits)".into(),
            driver_info: "Mesa 22.3.6 (LLVM 15.0.6)".into(),
            ..wgpu::AdapterInfo::new(wgpu::DeviceType::Cpu, wgpu::Backend::Vulkan)
        }
    }

    /// More lavapipe threads only where they measured faster: Mesa 22's lavapipe on at most 2
    /// CPUs; each condition broken alone turns it off.
    #[test]
    fn lavapipe_gets_more_threads_only_where_it_measured_faster() {
        let lavapipe = lavapipe_22();
        assert!(lavapipe_prefers_more_threads(&lavapipe, 2));
        assert!(lavapipe_prefers_more_threads(&lavapipe, 1));
        assert!(!lavapipe_prefers_more_threads(&lavapipe, 3));
        let mesa25 = wgpu::AdapterInfo {
            driver_info: "Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)".into(),
            ..lavapipe.clone()
        };
        assert!(!lavapipe_prefers_more_threads(&mesa25, 2));
        let gpu = wgpu::AdapterInfo {
            device_type: wgpu::DeviceType::IntegratedGpu,
            ..lavapipe.clone()
        };
        assert!(!lavapipe_prefers_more_threads(&gpu, 2));
        let swiftshader = wgpu::AdapterInfo {
            driver_info: "SwiftShader driver".into(),
            ..lavapipe
        };
        assert!(!lavapipe_prefers_more_threads(&swiftshader, 2));
    }

    /// 512-bit lavapipe only where it measured faster: Mesa 22's lavapipe at its own 256 bits
    /// on an AMD CPU of family 26 or later with AVX-512; each condition broken alone turns it
    /// off.
    #[test]
    fn lavapipe_is_widened_only_where_it_measured_faster() {
        let lavapipe = lavapipe_22();
        let zen5 = (HostIsa::Avx512, HostVendor::Amd, 26);
        let widened = |info: &wgpu::AdapterInfo, (isa, vendor, family): (HostIsa, HostVendor, u32)| {
            lavapipe_prefers_512_bits(info, isa, vendor, family)
        };
        assert!(widened(&lavapipe, zen5));
        assert!(widened(&lavapipe, (HostIsa::Avx512, HostVendor::Amd, 27)));
        for host in [
            (HostIsa::Avx512, HostVendor::Amd, 25),
            (HostIsa::Avx2, HostVendor::Amd, 26),
            (HostIsa::Avx512, HostVendor::Intel, 26),
            (HostIsa::Avx512, HostVendor::Other, 26),
        ] {
            assert!(!widened(&lavapipe, host), "{host:?}");
        }
        let with = |f: fn(&mut wgpu::AdapterInfo)| {
            let mut info = lavapipe.clone();
            f(&mut info);
            info
        };
        for info in [
            with(|i| i.driver_info = "Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)".into()),
            with(|i| i.driver_info = "Mesa 23.0.0".into()),
            with(|i| i.name = "llvmpipe (LLVM 15.0.6, 512 bits)".into()),
            with(|i| i.device_type = wgpu::DeviceType::DiscreteGpu),
            with(|i| i.driver_info = "SwiftShader driver".into()),
        ] {
            assert!(!widened(&info, zen5), "{info:?}");
        }
    }

    /// Winograd convs by default only where they measured faster end to end: lavapipe of
    /// Mesa 23 and later, and of Mesa 22 on AVX2 without AVX-512, per layer; not on Mesa 22
    /// with AVX-512 (not measured), GPUs or other CPU adapters.
    #[test]
    fn winograd_by_default_on_lavapipe_where_it_measured_faster() {
        let mesa = |driver: &str| DeviceProfile {
            driver_info: driver.into(),
            max_texture_dim: 8192,
            ..profile(true, 8, 8)
        };
        assert_eq!(
            mesa("Mesa 25.0.7").winograd(),
            Winograd::Auto(WinogradAuto::MESA_25)
        );
        assert_eq!(mesa("Mesa 25.0.7").conv_geometry().winograd, Winograd::Auto(WinogradAuto::MESA_25));
        // Mesa 22 by the host's ISA and maker (the profile's default is AMD's AVX2): AVX2
        // hosts and AMD's AVX-512 ones, not Intel's AVX-512 or other ISAs.
        let host = |host_isa, host_vendor| DeviceProfile {
            host_isa,
            host_vendor,
            ..mesa("Mesa 22.3.6")
        };
        for (isa, vendor, on) in [
            (HostIsa::Avx2, HostVendor::Amd, true),
            (HostIsa::Avx2, HostVendor::Intel, true),
            (HostIsa::Avx512, HostVendor::Amd, true),
            (HostIsa::Avx512, HostVendor::Intel, false),
            (HostIsa::Avx512, HostVendor::Other, false),
            (HostIsa::Other, HostVendor::Amd, false),
            (HostIsa::Other, HostVendor::Other, false),
        ] {
            let expected = if on {
                Winograd::Auto(WinogradAuto::MESA_22)
            } else {
                Winograd::Off
            };
            assert_eq!(host(isa, vendor).winograd(), expected, "{isa:?} {vendor:?}");
            assert_eq!(host(isa, vendor).conv_geometry().winograd, expected, "{isa:?} {vendor:?}");
        }
        // At 16 lanes (512-bit vectors), Mesa 22's thresholds with a largest grid.
        let wide = DeviceProfile {
            subgroup_sizes: (16, 16),
            ..host(HostIsa::Avx512, HostVendor::Amd)
        };
        assert_eq!(wide.winograd(), Winograd::Auto(WinogradAuto::MESA_22_16_LANES));
        assert_eq!(wide.conv_geometry().winograd, Winograd::Auto(WinogradAuto::MESA_22_16_LANES));
        assert_eq!(
            WinogradAuto::MESA_22_16_LANES,
            WinogradAuto {
                largest: Some([24, 32]),
                ..WinogradAuto::MESA_22
            }
        );
        // Mesa 25 whatever the ISA.
        let avx512 = DeviceProfile {
            host_isa: HostIsa::Avx512,
            ..mesa("Mesa 25.0.7")
        };
        assert_eq!(avx512.winograd(), Winograd::Auto(WinogradAuto::MESA_25));
        // Older Mesa: not measured.
        assert_eq!(mesa("Mesa 21.2.6").winograd(), Winograd::Off);
        // The transformed input in a storage buffer after Mesa 22, in a texture elsewhere.
        assert_eq!(mesa("Mesa 25.0.7").winograd_input(), ConvReads::Storage);
        assert_eq!(mesa("Mesa 25.0.7").conv_geometry().winograd_input, ConvReads::Storage);
        assert_eq!(mesa("Mesa 22.3.6").winograd_input(), ConvReads::Texture);
        let gpu = DeviceProfile {
            device_type: wgpu::DeviceType::DiscreteGpu,
            ..mesa("Mesa 25.0.7")
        };
        assert_eq!(gpu.winograd_input(), ConvReads::Texture);
        assert_eq!(gpu.winograd(), Winograd::Off);
        assert_eq!(gpu.conv_geometry().winograd, Winograd::Off);
        let swiftshader = DeviceProfile {
            driver_info: String::new(),
            ..profile(false, 4, 4)
        };
        assert_eq!(swiftshader.winograd(), Winograd::Off);
        assert_eq!(Winograd::from_name("AUTO").unwrap(), Winograd::Auto(WinogradAuto::MESA_22));
        assert!(Winograd::from_name("f3").unwrap_err().to_string().contains("f4"));
    }

    #[test]
    fn weight_textures_are_a_few_rows_for_small_layers_and_16_kib_rows_for_large_ones() {
        assert_eq!(texture_width(0), 1);
        assert_eq!(texture_width(1), 1);
        assert_eq!(texture_width(100), 32);
        assert_eq!(texture_width(4096), 1024);
        assert_eq!(texture_width(512 * 9 * 128), WEIGHT_TEXTURE_WIDTH);
    }

    #[test]
    fn subgroup_loads_where_the_subgroup_size_is_fixed() {
        for lanes in [8, 16, 32, 64] {
            assert_eq!(
                profile(true, lanes, lanes).conv_geometry(),
                ConvGeometry::subgroup(lanes)
            );
        }
        // A range (AMD's 32-64, Intel's 8-32): the size a pipeline gets is not known.
        assert_eq!(profile(true, 32, 64).conv_geometry(), ConvGeometry::PER_LANE);
        assert_eq!(profile(true, 4, 4).conv_geometry(), ConvGeometry::PER_LANE);
        assert_eq!(profile(true, 128, 128).conv_geometry(), ConvGeometry::PER_LANE);
        assert_eq!(profile(false, 32, 32).conv_geometry(), ConvGeometry::PER_LANE);
    }

    /// 8 x 8 register tiles on discrete GPUs whose workgroup storage holds their 16 KiB of
    /// tiles (8 KiB of patches, 8 KiB of 128-channel weights), 4 x 4 on every other GPU; the
    /// workgroup's storage and lanes follow the tile.
    #[test]
    fn register_tiles_follow_the_device() {
        use wgpu::DeviceType::*;
        let gpu = |device_type, workgroup_storage_bytes| DeviceProfile {
            device_type,
            workgroup_storage_bytes,
            ..profile(true, 32, 32)
        };
        let tiled = ConvGeometry::tiled(256);
        assert_eq!(gpu(DiscreteGpu, 49152).register_tile(tiled), RegisterTile::LARGE);
        assert_eq!(gpu(DiscreteGpu, 16384).register_tile(tiled), RegisterTile::LARGE);
        assert_eq!(gpu(DiscreteGpu, 16380).register_tile(tiled), RegisterTile::SMALL);
        // On 64 lanes the widest block is 32 channels: 10 KiB.
        assert_eq!(gpu(DiscreteGpu, 10240).register_tile(ConvGeometry::tiled(64)), RegisterTile::LARGE);
        for t in [IntegratedGpu, VirtualGpu, Other, Cpu] {
            assert_eq!(gpu(t, 65536).register_tile(tiled), RegisterTile::SMALL, "{t:?}");
        }
        let large = tiled.with_register_tile(RegisterTile::LARGE);
        // 16 x 64 patch entries and 16 x 64 weights, f32.
        assert_eq!(tiled_workgroup_bytes(tiled), 8192);
        assert_eq!(tiled_workgroup_bytes(large), 16384);
        assert_eq!(RegisterTile::from_name(" 8X8 ").unwrap(), RegisterTile::LARGE);
        assert!(RegisterTile::from_name("16x16").unwrap_err().to_string().contains("4x8"));
    }

    #[test]
    fn gpus_get_the_tiled_path_where_it_fits() {
        use wgpu::DeviceType::*;
        let gpu = |device_type| DeviceProfile {
            device_type,
            ..profile(true, 32, 32)
        };
        // Every adapter that is not a CPU adapter, whatever type it reports (discrete GPUs
        // with the larger register tile, see below).
        for t in [DiscreteGpu, IntegratedGpu, VirtualGpu, Other] {
            let (geometry, why) = gpu(t).conv_choice();
            let tile = match t {
                DiscreteGpu => RegisterTile::LARGE,
                _ => RegisterTile::SMALL,
            };
            assert_eq!(geometry, ConvGeometry::tiled(256).with_register_tile(tile), "{t:?}");
            assert!(why.contains("GPU"), "{why}");
        }
        // A CPU adapter: the direct paths, the tiled one only where forced.
        let (geometry, why) = gpu(Cpu).conv_choice();
        assert_eq!(geometry, ConvGeometry::subgroup(32));
        assert!(why.contains("CPU adapter"), "{why}");
        // Fewer invocations: narrower tiles; too little workgroup storage: no tiles.
        let small = DeviceProfile {
            max_invocations: 128,
            ..gpu(DiscreteGpu)
        };
        assert_eq!(
            small.conv_geometry(),
            ConvGeometry::tiled(128).with_register_tile(RegisterTile::LARGE)
        );
        let no_room = DeviceProfile {
            workgroup_storage_bytes: 8188,
            ..gpu(DiscreteGpu)
        };
        let (geometry, why) = no_room.conv_choice();
        assert_eq!(geometry, ConvGeometry::subgroup(32));
        assert!(why.contains("too little workgroup storage"), "{why}");
        assert_eq!(no_room.geometry_of(ConvPath::Tiled), None);
        // 64 lanes stage 64 pixels and 16 channels: 5 KiB.
        assert!(!no_room.holds_tiles(ConvGeometry::tiled(256)));
        assert!(no_room.holds_tiles(ConvGeometry::tiled(64)));
        let tiny = DeviceProfile {
            max_invocations: 32,
            ..gpu(IntegratedGpu)
        };
        assert_eq!(tiny.geometry_of(ConvPath::Tiled), None);
    }

    /// What browsers report: a real GPU as `Other` with subgroup sizes unknown (0) or a
    /// range, SwiftShader (the fallback adapter) as `Cpu`, WebGPU's default limits.
    #[test]
    fn browser_profiles_get_the_tiled_path_on_gpus_and_per_lane_on_swiftshader() {
        let limits = wgpu::Limits::default();
        let browser = |device_type, sizes: (u32, u32)| DeviceProfile {
            device_type,
            subgroup_sizes: sizes,
            subgroups: false,
            max_invocations: limits.max_compute_invocations_per_workgroup,
            workgroup_storage_bytes: limits.max_compute_workgroup_storage_size,
            max_storage_binding_bytes: limits.max_storage_buffer_binding_size,
            max_storage_buffers: limits.max_storage_buffers_per_shader_stage,
            shader_f16: false,
            shader_int64: false,
            driver_info: String::new(),
            max_texture_dim: limits.max_texture_dimension_2d,
            f16_pairs: true,
            host_isa: HostIsa::Other,
            host_vendor: HostVendor::Other,
        };
        for sizes in [(0, 0), (4, 128), (32, 32)] {
            let gpu = browser(wgpu::DeviceType::Other, sizes);
            assert_eq!(gpu.conv_geometry(), ConvGeometry::tiled(256), "{sizes:?}");
            assert_eq!(gpu.conv_reads(), ConvReads::Storage);
            let swiftshader = browser(wgpu::DeviceType::Cpu, sizes);
            assert_eq!(swiftshader.conv_geometry(), ConvGeometry::PER_LANE, "{sizes:?}");
            // Not Mesa: buffers.
            assert_eq!(swiftshader.conv_reads(), ConvReads::Storage);
        }
    }

    #[test]
    fn conv_paths_are_named() {
        for (name, path) in ConvPath::NAMES {
            assert_eq!(ConvPath::from_name(name).unwrap(), path);
        }
        assert_eq!(ConvPath::from_name(" Tiled ").unwrap(), ConvPath::Tiled);
        let err = ConvPath::from_name("fast").unwrap_err().to_string();
        assert!(err.contains("`fast` is none of per-lane, subgroup, tiled"), "{err}");
    }
}
