//! An experiment, not part of bayesdepth: a Winograd GEMM laid the other way round from
//! bayesdepth's (src/kernels/winograd.rs runs it as a 1x1 conv whose lanes own output channels
//! and share each tile's activations through subgroup broadcasts). Here the lanes own tiles:
//! each lane reads its own 4 tiles of a transformed input channel (one rgba32float texel) and
//! all lanes of a workgroup read the same weights, at one address for all lanes, either
//!
//! - from a uniform buffer, where lavapipe loads a scalar once and broadcasts it, bound as a
//!   window of at most 64 KiB (the adapter's limit) per dispatch: one dispatch per transformed
//!   tap and window of output channels; or
//! - from a storage buffer, one dispatch for every tap.
//!
//! Shapes: the F(4x4) GEMMs of layer 1 (64 channels, 12 x 16 tiles) and layer 3 (256 channels,
//! 3 x 4 tiles) at batch 1, and three more with `all`. C is the output channels a lane computes.
//! Prints the least and median of 9 timed runs (submit and wait, as `cargo bench --bench conv2d`
//! times bayesdepth's GEMM shapes "1x1 64->64 216x32" and "1x1 256->256 36x12"); `verify`
//! also checks every output against an f64 sum on the CPU.
//!
//!   cargo run --release --manifest-path scripts/experiments/gemm_lanes_over_tiles/Cargo.toml \
//!       --target-dir target/experiments [-- all] [-- verify]
use std::num::NonZeroU64;

use wgpu::util::DeviceExt;

/// A GEMM of `taps` independent products: out[tap][co][tile] = sum_ci w[tap][ci][co] x[tap][ci][tile].
#[derive(Clone, Copy)]
struct Case {
    c_in: u32,
    c_out: u32,
    taps: u32,
    /// Tiles over 4: a texel holds 4 consecutive tiles of one channel.
    quads: u32,
    /// Output channels a lane computes (a multiple of 4).
    lane_channels: u32,
    workgroup: u32,
    uniform_weights: bool,
}

const UNIFORM_WINDOW_FLOATS: u32 = 16384;

impl Case {
    /// Output channels whose weights one dispatch binds.
    fn window_channels(&self) -> u32 {
        if self.uniform_weights {
            (UNIFORM_WINDOW_FLOATS / self.c_in).min(self.c_out)
        } else {
            self.c_out
        }
    }

    fn flops(&self) -> f64 {
        2.0 * f64::from(self.taps * self.c_in * self.c_out * self.quads * 4)
    }

    fn shader(&self) -> String {
        let (c, wg, win) = (self.lane_channels, self.workgroup, self.window_channels());
        let mut s = format!(
            "const CI: u32 = {}u;\nconst CO: u32 = {}u;\nconst QUADS: u32 = {}u;\nconst WIN: u32 = {win}u;\n",
            self.c_in, self.c_out, self.quads
        );
        s += &if self.uniform_weights {
            format!(
                "@group(0) @binding(0) var<uniform> w: array<vec4<f32>, {}>;\n",
                win * self.c_in / 4
            )
        } else {
            "@group(0) @binding(0) var<storage, read> w: array<vec4<f32>>;\n".to_string()
        };
        s += "@group(0) @binding(1) var x: texture_2d<f32>;\n";
        s += "@group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;\n";
        s += "struct Dispatch { tap: u32, co_base: u32, _p0: u32, _p1: u32 }\n";
        s += "@group(0) @binding(3) var<uniform> d: Dispatch;\n";
        s += &format!("@compute @workgroup_size({wg})\n");
        s += "fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {\n";
        s += &format!("  let q = wid.x * {wg}u + lid.x;\n  let quad = min(q, QUADS - 1u);\n");
        // Where the weights are a window, the dispatch names its tap and first channel; else the
        // taps are workgroup_id z. Either way the weights' index is the same in every lane.
        s += &if self.uniform_weights {
            format!("  let tap = d.tap;\n  let wbase = 0u;\n  let wco = wid.y * {c}u;\n  let co0 = d.co_base + wco;\n")
        } else {
            format!("  let tap = wid.z;\n  let wbase = tap * CI * CO / 4u;\n  let co0 = d.co_base + wid.y * {c}u;\n  let wco = co0;\n")
        };
        for j in 0..c {
            s += &format!("  var a{j} = vec4<f32>(0.0);\n");
        }
        s += "  for (var ci = 0u; ci < CI; ci++) {\n";
        s += "    let v = textureLoad(x, vec2<u32>(quad, tap * CI + ci), 0);\n";
        for j in 0..c / 4 {
            s += &format!("    let w{j} = w[wbase + (ci * WIN + wco) / 4u + {j}u];\n");
            for (e, comp) in ["x", "y", "z", "w"].iter().enumerate() {
                let a = 4 * j + e as u32;
                s += &format!("    a{a} = fma(vec4<f32>(w{j}.{comp}), v, a{a});\n");
            }
        }
        s += "  }\n  if (q < QUADS) {\n";
        for j in 0..c {
            s += &format!("    y[(tap * CO + co0 + {j}u) * QUADS + quad] = a{j};\n");
        }
        s + "  }\n}\n"
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let verify = args.iter().any(|a| a == "verify");
    let (dev, queue) = harness::device(wgpu::Features::empty());

    // (c_in = c_out, taps, tiles)
    let mut shapes = vec![(64u32, 36u32, 192u32), (256, 36, 12)];
    if args.iter().any(|a| a == "all") {
        shapes.extend([(64, 36, 768), (256, 36, 48), (128, 36, 192)]);
    }
    for (ch, taps, tiles) in shapes {
        for lane_channels in [4, 8, 16] {
            for uniform_weights in [true, false] {
                let quads = tiles / 4;
                let case = Case {
                    c_in: ch,
                    c_out: ch,
                    taps,
                    quads,
                    lane_channels,
                    workgroup: if quads >= 16 { 16 } else { 4 },
                    uniform_weights,
                };
                run(&dev, &queue, case, verify);
            }
        }
    }
}

fn run(dev: &wgpu::Device, queue: &wgpu::Queue, k: Case, verify: bool) {
    let win = k.window_channels();
    let windows = k.c_out / win;
    let pipeline = harness::pipeline(dev, k.shader());

    // Weights [tap][ci][co]; for windows [tap][window][ci][co in window].
    let w = harness::values(k.taps * k.c_in * k.c_out, 7919);
    let w_laid: Vec<f32> = if k.uniform_weights {
        let mut v = Vec::with_capacity(w.len());
        for t in 0..k.taps {
            for b in 0..windows {
                for ci in 0..k.c_in {
                    for c in 0..win {
                        v.push(w[((t * k.c_in + ci) * k.c_out + b * win + c) as usize]);
                    }
                }
            }
        }
        v
    } else {
        w.clone()
    };
    let usage = if k.uniform_weights {
        wgpu::BufferUsages::UNIFORM
    } else {
        wgpu::BufferUsages::STORAGE
    };
    let w_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&w_laid),
        usage,
    });
    // Transformed input [tap][ci][tile], a texel of 4 tiles, a texture row per (tap, ci).
    let x = harness::values(k.taps * k.c_in * k.quads * 4, 104729);
    let view = harness::texture_view(dev, queue, k.quads, k.taps * k.c_in, &x);
    let y_size = u64::from(k.taps * k.c_out * k.quads * 16);
    let y_buf = dev.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: y_size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    // One 256-byte uniform slot per dispatch: its tap and first output channel.
    let mut slots = Vec::new();
    for t in 0..k.taps {
        for b in 0..windows {
            let mut slot = [0u32; 64];
            slot[0] = t;
            slot[1] = b * win;
            slots.extend_from_slice(&slot);
        }
    }
    let d_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&slots),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let layout = pipeline.get_bind_group_layout(0);
    let bind = |slot: u64| {
        let w_binding = if k.uniform_weights {
            let size = u64::from(win * k.c_in * 4);
            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &w_buf,
                offset: slot * size,
                size: NonZeroU64::new(size),
            })
        } else {
            w_buf.as_entire_binding()
        };
        dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: w_binding,
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: y_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &d_buf,
                        offset: slot * 256,
                        size: NonZeroU64::new(16),
                    }),
                },
            ],
        })
    };
    let groups: Vec<wgpu::BindGroup> = if k.uniform_weights {
        (0..u64::from(k.taps * windows)).map(bind).collect()
    } else {
        vec![bind(0)]
    };
    let x_groups = k.quads.div_ceil(k.workgroup);
    let run_once = || {
        let mut enc = dev.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            if k.uniform_weights {
                for g in &groups {
                    pass.set_bind_group(0, g, &[]);
                    pass.dispatch_workgroups(x_groups, win / k.lane_channels, 1);
                }
            } else {
                pass.set_bind_group(0, &groups[0], &[]);
                pass.dispatch_workgroups(x_groups, k.c_out / k.lane_channels, k.taps);
            }
        }
        harness::submit_and_wait(dev, queue, enc);
    };
    let (_, times) = harness::timed(9, run_once);
    let check = if verify {
        format!(
            ", worst |error| {:.2e}",
            worst_error(&k, &harness::read_f32(dev, queue, &y_buf, y_size), &w, &x)
        )
    } else {
        String::new()
    };
    println!(
        "{:3} -> {:3} ch, {} taps x {:3} tiles, {:2} channels a lane, weights {}: least {:7.3} ms, median {:7.3} ms, {:6.2} GFLOP/s at the least ({} dispatches){check}",
        k.c_in,
        k.c_out,
        k.taps,
        k.quads * 4,
        k.lane_channels,
        if k.uniform_weights { "uniform" } else { "storage" },
        times[0] * 1e3,
        times[4] * 1e3,
        k.flops() / times[0] / 1e9,
        groups.len(),
    );
}

/// The largest |y - f64 CPU sum| over every output `y` of case `k` (NaN counts as infinitely
/// wrong).
fn worst_error(k: &Case, y: &[f32], w: &[f32], x: &[f32]) -> f64 {
    let tiles = k.quads * 4;
    let mut worst = 0f64;
    for t in 0..k.taps {
        for co in 0..k.c_out {
            for p in 0..tiles {
                let want: f64 = (0..k.c_in)
                    .map(|ci| {
                        f64::from(w[((t * k.c_in + ci) * k.c_out + co) as usize])
                            * f64::from(x[((t * k.c_in + ci) * tiles + p) as usize])
                    })
                    .sum();
                let err = (f64::from(y[((t * k.c_out + co) * tiles + p) as usize]) - want).abs();
                worst = harness::worse(worst, err);
            }
        }
    }
    worst
}
