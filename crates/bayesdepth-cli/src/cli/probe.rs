//! What a benchmark's numbers are relative to: the host CPU (model and ISA level, which decide
//! a CPU rasterizer's speed) and the adapter's FMA throughput, measured in the same run by a
//! kernel that does nothing else, so that a pass's GFLOP/s can be given as a share of what the
//! adapter allows. The kernel has the shape of the lavapipe probe that first measured this:
//! 8 independent vec4 accumulators per invocation, workgroups of 8.

use std::time::Instant;

use anyhow::{Context, Result};
use bayesdepth::GpuContext;

/// The CPU this process runs on.
#[derive(Clone, Debug, serde::Serialize)]
pub struct HostCpu {
    /// The model name (Linux's /proc/cpuinfo), or the architecture where it is unknown.
    pub model: String,
    /// The widest vector ISA the CPU has ([`bayesdepth::HostIsa::name`]).
    pub isa: &'static str,
    pub threads: usize,
}

pub fn host_cpu() -> HostCpu {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find_map(|l| l.strip_prefix("model name"))
                .and_then(|rest| rest.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    HostCpu {
        model,
        isa: bayesdepth::HostIsa::detect().name(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
    }
}

const INVOCATIONS: u32 = 1 << 16;
const ITERATIONS: u32 = 1024;
const ACCUMULATORS: u32 = 8;
const WORKGROUP: u32 = 8;

fn fma_source() -> String {
    let n = ACCUMULATORS;
    let init: String = (0..n)
        .map(|a| format!("    var a{a} = vec4<f32>(f32({a}) * 0.1);\n"))
        .collect();
    let fmas: String = (0..n)
        .map(|a| format!("        a{a} = fma(a{a}, y, x);\n"))
        .collect();
    let sum: Vec<String> = (0..n).map(|a| format!("a{a}")).collect();
    format!(
        "@group(0) @binding(0) var<storage, read_write> out: array<vec4<f32>>;\n\
         @compute @workgroup_size({WORKGROUP})\n\
         fn main(@builtin(global_invocation_id) id: vec3<u32>) {{\n\
         \x20   let x = vec4<f32>(f32(id.x) * 1e-7, 1.0001, 0.9999, 1.0);\n\
         \x20   let y = vec4<f32>(0.99999, 1.00001, 0.99998, 1.00002);\n\
         {init}\
         \x20   for (var i = 0u; i < {ITERATIONS}u; i++) {{\n\
         {fmas}\
         \x20   }}\n\
         \x20   out[id.x] = {};\n\
         }}\n",
        sum.join(" + ")
    )
}

/// The adapter's FMA throughput in GFLOP/s: the fastest of 5 timed dispatches after a
/// warm-up, each of 2^16 invocations x 1024 iterations x 8 vec4 FMAs (2 FLOP a lane).
pub fn fma_gflops(ctx: &GpuContext) -> Result<f64> {
    let device = ctx.device();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("fma probe"),
        source: wgpu::ShaderSource::Wgsl(fma_source().into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("fma probe"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("fma probe output"),
        size: u64::from(INVOCATIONS) * 16,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("fma probe"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: out.as_entire_binding(),
        }],
    });
    let run = || -> Result<f64> {
        let start = Instant::now();
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(INVOCATIONS / WORKGROUP, 1, 1);
        }
        ctx.queue().submit([encoder.finish()]);
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .context("waiting for the FMA probe")?;
        Ok(start.elapsed().as_secs_f64())
    };
    run()?;
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        best = best.min(run()?);
    }
    let flop = f64::from(INVOCATIONS) * f64::from(ITERATIONS) * f64::from(ACCUMULATORS) * 8.0;
    Ok(flop / best / 1e9)
}
