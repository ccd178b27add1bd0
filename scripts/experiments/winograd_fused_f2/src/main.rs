//! An experiment, not part of bayesdepth: a Winograd F(2x2, 3x3) conv in one kernel, its input
//! and output transforms inside the workgroup that multiplies, against bayesdepth's direct 3x3
//! conv at layer 1's shape (64 -> 64 channels, 48 x 64, zero padding) and at 96 x 128.
//!
//! bayesdepth runs Winograd as three kernels (src/kernels/winograd.rs: input transform, a GEMM
//! as a 1x1 conv, output transform) and keeps direct convs at 48 x 64 and larger on lavapipe
//! at 16 lanes, where the three lost (docs/performance.md). Here the lanes are laid as in
//! bayesdepth's direct kernel: a workgroup is one subgroup of 16 lanes, lane l owns output
//! channels 4l .. 4l + 3, and all lanes share the activations (each lane loads one vec4 of
//! every input row it needs, two at T = 32; `subgroupBroadcast` hands them round). A
//! workgroup computes a strip of T tiles (2 output rows, 2T columns):
//!
//! - per input channel it loads the strip's 4 input rows of 2T + 2 columns, computes
//!   V = B^T d B of every tile (the same values in every lane: it costs as much as the lanes'
//!   own work on a CPU's SIMD, once for the 4 channels a lane owns), and loads the 16
//!   transformed weights U[p][ci] of its channels (a vec4 each, a texture);
//! - it adds V[t][p] * U[p] to 16 accumulators per tile, CS input channels a trip (so that each
//!   spilled accumulator is loaded and stored once per CS multiply-adds);
//! - at the end it computes Y = A^T M A of each tile, adds the bias and stores the 2 x 2 pixels.
//!
//! 16 multiply-adds per tile and input channel where the direct conv takes 36 (2.25x fewer),
//! plus the input transform's 32 additions (scalar, shared by the 4 channels of a lane).
//! Prints the least and median of 15 timed runs (submit and wait, as `cargo bench --bench
//! conv2d` times bayesdepth's "3x3 64->64 48x64" and "3x3 64->64 96x128") and the worst error
//! of every output against an f64 direct conv on the CPU.
//!
//!   LP_NATIVE_VECTOR_WIDTH=512 LP_NUM_THREADS=4 cargo run --release \
//!       --manifest-path scripts/experiments/winograd_fused_f2/Cargo.toml --target-dir target/experiments [-- best]
//!
//! (the variables as the CLI sets them on an AMD Zen 5 with 2 CPUs; the kernel needs subgroups
//! of 16, which lavapipe gives at 512 bits).
use std::fmt::Write;

use wgpu::util::DeviceExt;

const C: u32 = 64;
const LANES: u32 = 16;

#[derive(Clone, Copy)]
struct Case {
    h: u32,
    w: u32,
    /// Tiles a workgroup computes along a row (2T output columns).
    tiles: u32,
    /// Input channels a trip of the channel loop.
    cstep: u32,
    /// Each tile's transform right before its multiply-adds, instead of every tile's first.
    by_tile: bool,
}

impl Case {
    /// The direct conv's FLOPs (what bayesdepth's bench divides by).
    fn flops(&self) -> f64 {
        2.0 * 9.0 * f64::from(C * C * self.h * self.w)
    }

    /// Vec4s of one input row a strip loads: columns x0 - 4 .. x0 + 2T + 3.
    fn quads(&self) -> u32 {
        self.tiles / 2 + 2
    }

    fn shader(&self) -> String {
        let (t, cs, q) = (self.tiles, self.cstep, self.quads());
        let mut s = String::new();
        let _ = writeln!(
            s,
            "const CI: u32 = {C}u;\nconst G: u32 = {}u;\nconst H: u32 = {}u;\nconst WQ: u32 = {}u;\nconst Q: u32 = {q}u;",
            C / 4,
            self.h,
            self.w / 4
        );
        s += "@group(0) @binding(0) var src: texture_2d<f32>;\n";
        s += "@group(0) @binding(1) var wt: texture_2d<f32>;\n";
        s += "@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;\n";
        s += "@group(0) @binding(3) var<storage, read_write> dst: array<vec4<f32>>;\n";
        s += "fn texel(i: u32) -> vec2<u32> { return vec2<u32>(i & 1023u, i >> 10u); }\n";
        s += "@compute @workgroup_size(16)\n";
        s += "fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(subgroup_invocation_id) sid: u32) {\n";
        s += "  let group = wid.z * 16u + lid.x;\n";
        let _ = writeln!(s, "  let x0 = wid.x * {}u;\n  let y0 = wid.y * 2u;", 2 * t);
        // Lane `sid` loads vec4s sid, sid + 16, ... of each row (`chunks` of them).
        let chunks = q.div_ceil(LANES);
        for m in 0..chunks {
            let _ = writeln!(
                s,
                "  let q{m} = i32(x0 / 4u) - 1 + i32(min(sid + {}u, Q - 1u));\n  let qc{m} = u32(clamp(q{m}, 0, i32(WQ) - 1));\n  let qm{m} = select(0.0, 1.0, q{m} >= 0 && q{m} < i32(WQ));",
                m * LANES
            );
        }
        for r in 0..4 {
            let _ = writeln!(
                s,
                "  let iy{r} = i32(y0) + {r} - 1;\n  let ry{r} = u32(clamp(iy{r}, 0, i32(H) - 1));\n  let ym{r} = select(0.0, 1.0, iy{r} >= 0 && iy{r} < i32(H));"
            );
        }
        for tile in 0..t {
            for p in 0..16 {
                let _ = writeln!(s, "  var a{tile}_{p} = vec4<f32>(0.0);");
            }
        }
        let _ = writeln!(s, "  for (var ci = 0u; ci < CI; ci = ci + {cs}u) {{");
        for c in 0..cs {
            for r in 0..4 {
                for m in 0..chunks {
                    let _ = writeln!(
                        s,
                        "    let v{c}_{r}_{m} = textureLoad(src, texel(((ci + {c}u) * H + ry{r}) * WQ + qc{m}), 0) * (ym{r} * qm{m});"
                    );
                }
                // Entry j of the row is column x0 - 1 + j, `at` = j + 3 columns past the first
                // loaded (x0 - 4): component at % 4 of vec4 at / 4, which lane at / 4 % 16
                // loaded as its load at / 4 / 16.
                for j in 0..2 * t + 2 {
                    let at = j + 3;
                    let _ = writeln!(
                        s,
                        "    let d{c}_{r}_{j} = subgroupBroadcast(v{c}_{r}_{}[{}], {}u);",
                        at / 4 / LANES,
                        at % 4,
                        at / 4 % LANES
                    );
                }
            }
            for p in 0..16 {
                let _ = writeln!(
                    s,
                    "    let w{c}_{p} = textureLoad(wt, texel(({p}u * CI + ci + {c}u) * G + group), 0);"
                );
            }
        }
        // Tile by tile: its transform, then its multiply-adds (only one tile's V live at a time
        // where `by_tile`, else every tile's V first).
        let transform = |s: &mut String, tile: u32| {
            for c in 0..cs {
                let j = 2 * tile;
                // B^T along the row (nu), then down the rows (xi): V[xi][nu], p = 4 xi + nu.
                for r in 0..4 {
                    let d = |k: u32| format!("d{c}_{r}_{}", j + k);
                    let _ = writeln!(
                        s,
                        "    let h{c}_{tile}_{r}_0 = {} - {};\n    let h{c}_{tile}_{r}_1 = {} + {};\n    let h{c}_{tile}_{r}_2 = {} - {};\n    let h{c}_{tile}_{r}_3 = {} - {};",
                        d(0), d(2), d(1), d(2), d(2), d(1), d(1), d(3)
                    );
                }
                for nu in 0..4 {
                    let h = |r: u32| format!("h{c}_{tile}_{r}_{nu}");
                    let _ = writeln!(
                        s,
                        "    let x{c}_{tile}_{} = {} - {};\n    let x{c}_{tile}_{} = {} + {};\n    let x{c}_{tile}_{} = {} - {};\n    let x{c}_{tile}_{} = {} - {};",
                        nu, h(0), h(2), 4 + nu, h(1), h(2), 8 + nu, h(2), h(1), 12 + nu, h(1), h(3)
                    );
                }
            }
        };
        let fmas = |s: &mut String, tile: u32| {
            for p in 0..16 {
                for c in 0..cs {
                    let _ = writeln!(
                        s,
                        "    a{tile}_{p} = fma(vec4<f32>(x{c}_{tile}_{p}), w{c}_{p}, a{tile}_{p});"
                    );
                }
            }
        };
        if self.by_tile {
            for tile in 0..t {
                transform(&mut s, tile);
                fmas(&mut s, tile);
            }
        } else {
            (0..t).for_each(|tile| transform(&mut s, tile));
            (0..t).for_each(|tile| fmas(&mut s, tile));
        }
        s += "  }\n  let b = bias[group];\n";
        for tile in 0..t {
            // A^T along nu, then along xi.
            for xi in 0..4 {
                let a = |nu: u32| format!("a{tile}_{}", 4 * xi + nu);
                let _ =
                    writeln!(
                    s,
                    "  let s{tile}_{xi}_0 = {} + {} + {};\n  let s{tile}_{xi}_1 = {} - {} - {};",
                    a(0), a(1), a(2), a(1), a(2), a(3)
                );
            }
            for jc in 0..2 {
                let m = |xi: u32| format!("s{tile}_{xi}_{jc}");
                let _ = writeln!(
                    s,
                    "  let y{tile}_0_{jc} = {} + {} + {} + b;\n  let y{tile}_1_{jc} = {} - {} - {} + b;",
                    m(0), m(1), m(2), m(1), m(2), m(3)
                );
            }
        }
        for i in 0..2 {
            for u in 0..t / 2 {
                for k in 0..4 {
                    let (t0, t1) = (2 * u, 2 * u + 1);
                    let _ = writeln!(
                        s,
                        "  dst[((group * 4u + {k}u) * H + y0 + {i}u) * WQ + x0 / 4u + {u}u] = vec4<f32>(y{t0}_{i}_0[{k}], y{t0}_{i}_1[{k}], y{t1}_{i}_0[{k}], y{t1}_{i}_1[{k}]);"
                    );
                }
            }
        }
        s + "}\n"
    }
}

/// U = G g G^T of every (co, ci), laid as texel (p * C + ci) * (C / 4) + co / 4, component co % 4.
fn transformed_weights(w: &[f32]) -> Vec<f32> {
    let g = [
        [1.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.5, -0.5, 0.5],
        [0.0, 0.0, 1.0f64],
    ];
    let mut u = vec![0f32; (16 * C * C) as usize];
    for co in 0..C {
        for ci in 0..C {
            let k = |ky: usize, kx: usize| f64::from(w[((co * C + ci) * 9) as usize + ky * 3 + kx]);
            for xi in 0..4 {
                for nu in 0..4 {
                    let mut v = 0.0;
                    for ky in 0..3 {
                        for kx in 0..3 {
                            v += g[xi][ky] * k(ky, kx) * g[nu][kx];
                        }
                    }
                    let p = (xi * 4 + nu) as u32;
                    u[((p * C + ci) * (C / 4) * 4 + co) as usize] = v as f32;
                }
            }
        }
    }
    u
}

/// `data` (4 f32s a texel) as a texture 1024 texels wide, texel i at (i % 1024, i / 1024), the
/// last row padded with zeros (the shader's `texel`).
fn texture(dev: &wgpu::Device, queue: &wgpu::Queue, data: &[f32]) -> wgpu::TextureView {
    let texels = data.len() as u32 / 4;
    let rows = texels.div_ceil(1024);
    let mut padded = data.to_vec();
    padded.resize((rows * 1024 * 4) as usize, 0.0);
    harness::texture_view(dev, queue, 1024, rows, &padded)
}

fn main() {
    let (dev, queue) = harness::device(wgpu::Features::SUBGROUP);
    // `-- best`: only the fastest two of the sweep of T = 8 and 16 at each shape and the
    // fastest of T = 32, whose pipelines compiled for 6.5-31.7 s each
    // (docs/perf/amd-epyc-zen5/winograd_fused_f2.txt).
    let best = std::env::args().any(|a| a == "best");
    for (h, w) in [(48, 64), (96, 128)] {
        // The inputs and their f64 direct conv, once per shape for every case.
        let x = harness::values(C * h * w, 104729);
        let wts = harness::values(C * C * 9, 7919);
        let bias = harness::values(C, 31);
        let inputs = Inputs {
            want: direct_conv(h, w, &x, &wts, &bias),
            src: texture(&dev, &queue, &x),
            wt: texture(&dev, &queue, &transformed_weights(&wts)),
            bias,
        };
        for tiles in [8, 16, 32] {
            for cstep in [1, 2, 4] {
                for by_tile in [false, true] {
                    let chosen = matches!(
                        (tiles, cstep, by_tile),
                        (16, 2, false) | (16, 4, true) | (32, 2, true)
                    );
                    if chosen || !best {
                        let k = Case {
                            h,
                            w,
                            tiles,
                            cstep,
                            by_tile,
                        };
                        run(&dev, &queue, k, &inputs);
                    }
                }
            }
        }
    }
}

/// One shape's inputs on the device and the f64 direct conv they should give.
struct Inputs {
    src: wgpu::TextureView,
    wt: wgpu::TextureView,
    bias: Vec<f32>,
    want: Vec<f64>,
}

fn run(dev: &wgpu::Device, queue: &wgpu::Queue, k: Case, inputs: &Inputs) {
    let pipeline = harness::pipeline(dev, k.shader());
    let b_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&inputs.bias),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let y_size = u64::from(C * k.h * k.w * 4);
    let y_buf = dev.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: y_size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::TextureView(&inputs.src),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(&inputs.wt),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: b_buf.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: y_buf.as_entire_binding(),
            },
        ],
    });
    let run_once = || {
        let mut enc = dev.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups(k.w / (2 * k.tiles), k.h / 2, C / (4 * LANES));
        }
        harness::submit_and_wait(dev, queue, enc);
    };
    let (first, times) = harness::timed(15, run_once);
    let y = harness::read_f32(dev, queue, &y_buf, y_size);
    assert_eq!(y.len(), inputs.want.len(), "one output per reference value");
    // A NaN counts as infinitely wrong.
    let worst = y.iter().zip(&inputs.want).fold(0.0, |worst, (&got, want)| {
        harness::worse(worst, (f64::from(got) - want).abs())
    });
    println!(
        "64 -> 64 ch, {:3}x{:3}, {:2} tiles a workgroup, {} channels a trip, {}: least {:6.3} ms, median {:6.3} ms, {:6.2} GFLOP/s (direct FLOPs) at the least; first run {:.2} s; worst |error| {worst:.2e}",
        k.h,
        k.w,
        k.tiles,
        k.cstep,
        if k.by_tile { "tile by tile" } else { "transforms first" },
        times[0] * 1e3,
        times[7] * 1e3,
        k.flops() / times[0] / 1e9,
        first,
    );
}

/// The f64 direct conv (zero padding, plus the bias) of the `h` x `w` input `x` with the
/// OIHW 3x3 weights `w`, NCHW.
fn direct_conv(h: u32, w: u32, x: &[f32], wts: &[f32], bias: &[f32]) -> Vec<f64> {
    let (h, wd) = (i64::from(h), i64::from(w));
    let c = i64::from(C);
    let mut out = Vec::with_capacity((c * h * wd) as usize);
    for co in 0..c {
        for oy in 0..h {
            for ox in 0..wd {
                let mut sum = f64::from(bias[co as usize]);
                for ci in 0..c {
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let (iy, ix) = (oy + ky - 1, ox + kx - 1);
                            if iy < 0 || iy >= h || ix < 0 || ix >= wd {
                                continue;
                            }
                            sum += f64::from(wts[(((co * c + ci) * 3 + ky) * 3 + kx) as usize])
                                * f64::from(x[((ci * h + iy) * wd + ix) as usize]);
                        }
                    }
                }
                out.push(sum);
            }
        }
    }
    out
}
