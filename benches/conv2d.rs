//! conv2d throughput on the adapter `GpuContext::new` picks (lavapipe on a machine without a
//! GPU) with the environment's options (`BAYESDEPTH_WINOGRAD=f4` runs the 3x3 stride-1
//! shapes as Winograd convs), at layer shapes of the network, one with the epilogue of an
//! encoder block (residual, relu, dropout) and two Winograd GEMMs' shapes. Prints the median and
//! the least of 15 runs per shape after criterion's own report (on a noisy machine the least
//! is the steadier). Run: `cargo bench --bench conv2d`.

use std::time::{Duration, Instant};

use bayesdepth::kernels::conv2d::{
    Activation, Conv2d, Conv2dIo, Conv2dSpec, Conv2dWeights, ConvBatch, Dropout, DropoutMode,
};
use bayesdepth::kernels::PassInfo;
use bayesdepth::GpuContext;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

struct Shape {
    name: &'static str,
    spec: Conv2dSpec,
}

fn shapes() -> Vec<Shape> {
    vec![
        // Layer 1's convs at 192x256, and layer 4's (the narrowest).
        Shape {
            name: "3x3 64->64 48x64",
            spec: Conv2dSpec {
                act: Activation::Relu,
                ..Conv2dSpec::plain(3, 1, 1, 64, 64, 48, 64)
            },
        },
        Shape {
            name: "3x3 256->256 6x8",
            spec: Conv2dSpec {
                act: Activation::Relu,
                ..Conv2dSpec::plain(3, 1, 1, 256, 256, 6, 8)
            },
        },
        // The GEMM of a Winograd F(4x4) conv of layer 1 as one 1x1 conv: 36 taps of its 12 x
        // 16 tiles stacked, each laid as 6 rows of 32 (Conv2dSpec::winograd_gemm).
        Shape {
            name: "1x1 64->64 216x32",
            spec: Conv2dSpec::plain(1, 1, 0, 64, 64, 216, 32),
        },
        // Layer 3's F(4x4) GEMM: 36 taps of its 3 x 4 tiles, each one row of 12.
        Shape {
            name: "1x1 256->256 36x12",
            spec: Conv2dSpec::plain(1, 1, 0, 256, 256, 36, 12),
        },
        Shape {
            name: "3x3 64->64 96x128",
            spec: Conv2dSpec {
                act: Activation::Relu,
                ..Conv2dSpec::plain(3, 1, 1, 64, 64, 96, 128)
            },
        },
        // The same conv as an encoder block's conv2: residual, relu and element dropout
        // (Philox per output) in the epilogue.
        Shape {
            name: "3x3 64->64 +res+drop",
            spec: Conv2dSpec {
                act: Activation::Relu,
                residual: true,
                dropout: Some(Dropout {
                    site: 4,
                    p: 0.2,
                    mode: DropoutMode::Element,
                }),
                ..Conv2dSpec::plain(3, 1, 1, 64, 64, 96, 128)
            },
        },
        Shape {
            name: "3x3 256->256 12x16",
            spec: Conv2dSpec {
                act: Activation::Relu,
                ..Conv2dSpec::plain(3, 1, 1, 256, 256, 12, 16)
            },
        },
        Shape {
            name: "7x7 s2 3->64 192x256",
            spec: Conv2dSpec {
                act: Activation::Relu,
                ..Conv2dSpec::plain(7, 2, 3, 3, 64, 192, 256)
            },
        },
    ]
}

fn bench(c: &mut Criterion) {
    let options = bayesdepth::ContextOptions::from_env().expect("valid bayesdepth variables");
    let ctx = GpuContext::new(options).expect("a gpu adapter (lavapipe: mesa-vulkan-drivers)");
    println!("adapter: {}", ctx.adapter_info().name);
    let mut group = c.benchmark_group("conv2d");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    let mut summary = Vec::new();
    for shape in shapes() {
        let s = shape.spec;
        let n_in = (s.c_in() * s.h_in * s.w_in) as usize;
        let n_w = (s.c_out * s.c_in() * s.k * s.k) as usize;
        let a = ctx.storage_from("a", &vec![0.5f32; n_in]).unwrap();
        let dst = ctx.storage_zeroed("dst", s.out_len()).unwrap();
        let dst_residual = ctx.storage_zeroed("residual", s.out_len()).unwrap();
        let w = Conv2dWeights::for_conv(
            &ctx,
            "w",
            &vec![0.01f32; n_w],
            &vec![0.0; s.c_out as usize],
            &s,
            bayesdepth::WeightPrecision::AsStored,
        )
        .unwrap();
        let pass_info = ctx.uniform("pass", &PassInfo::default()).unwrap();
        let conv = Conv2d::new(
            &ctx,
            "conv",
            s,
            &w,
            Conv2dIo {
                a: &a,
                b: None,
                residual: s.residual.then_some(&dst_residual),
                dst: &dst,
                pass_info: &pass_info,
                batch: ConvBatch::ONE,
                textures: None,
                scratch: None,
            },
        )
        .unwrap();
        let run_once = || {
            ctx.run("bench", |enc| {
                // Where it reads textures, its input copy is part of the conv's time.
                conv.encode_inputs(enc, 1);
                let mut pass = enc.begin_compute_pass(&Default::default());
                conv.encode(&mut pass);
            })
            .unwrap()
        };
        run_once();
        group.throughput(Throughput::Elements(s.flops()));
        group.bench_function(shape.name, |b| b.iter(run_once));
        // A direct median (and least) for the printed GFLOP/s line.
        let mut times: Vec<f64> = (0..15)
            .map(|_| {
                let t = Instant::now();
                run_once();
                t.elapsed().as_secs_f64()
            })
            .collect();
        times.sort_by(f64::total_cmp);
        summary.push((shape.name, s.flops(), times[7], times[0]));
    }
    group.finish();
    println!("\nconv2d on {}:", ctx.adapter_info().name);
    for (name, flops, t, min) in summary {
        println!(
            "  {name:<24} {:8.2} ms  {:6.2} GFLOP/s  (min {:.2} ms)",
            t * 1e3,
            flops as f64 / t / 1e9,
            min * 1e3
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
