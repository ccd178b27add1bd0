//! The edges of what the runtime accepts: sizes past u32 at the loader's largest widths,
//! dispatches against the device's workgroup limits, a failed readback, memory accounting with
//! predictors built at once.

use std::path::Path;
use std::sync::Arc;

use bayesdepth::graph::{OpKind, Plan};
use bayesdepth::kernels::conv2d::Conv2dWeights;
use bayesdepth::kernels::maxpool::MaxPool;
use bayesdepth::kernels::welford_update::{Accumulators, WelfordUpdate};
use bayesdepth::kernels::{Dispatch, PassInfo, WORKGROUP_1D};
use bayesdepth::meta::{DropoutMode, DropoutSettings, Widths};
use bayesdepth::{Error, ErrorKind, GpuContext, Model, ModelConfig, RgbImage, RunOptions};
use bayesdepth_eval::io::npy;

use crate::common::{check_within_range, gpu, options, session, Rng};

fn fixtures() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures"))
}

/// A device of the default adapter with `limits` instead of WebGPU's defaults, shared the way
/// a host application shares its own.
fn device_with(limits: wgpu::Limits) -> Arc<GpuContext> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .expect("an adapter (gpu() found one)");
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        required_limits: limits,
        ..Default::default()
    }))
    .unwrap();
    Arc::new(GpuContext::from_device(device, queue, adapter.get_info(), &options()).unwrap())
}

fn tiny_image() -> RgbImage {
    let rgb = npy::read_u8(fixtures().join("tiny_input_rgb.npy")).unwrap();
    RgbImage::new(rgb.shape[1] as u32, rgb.shape[0] as u32, rgb.data).unwrap()
}

/// The widest network and largest input the loader accepts (8192 channels, 8192 x 8192):
/// element and FLOP counts that overflow u32 are computed in 64 bits.
#[test]
fn counts_at_the_loaders_largest_widths_do_not_overflow() {
    let widths = Widths::new([8192; 5], [8192; 5]);
    let dropout = DropoutSettings::variant("none", 0.0, DropoutMode::Element).unwrap();
    let plan = Plan::new(&widths, 8192, 8192, &dropout, false).unwrap();
    let pool = plan
        .ops
        .iter()
        .find(|op| matches!(op.kind, OpKind::MaxPool { .. }))
        .expect("the plan has the stem's maxpool");
    // The stem halves 8192 to 4096, the pool to 2048: 9 comparisons per output.
    let want: u64 = 9 * 8192 * 2048 * 2048;
    assert!(want > u64::from(u32::MAX));
    assert_eq!(pool.flops(), want);
    assert!(plan.flops().0 > want);
}

/// Every conv of the widest network at the largest input lays its workgroups within WebGPU's
/// least `max_compute_workgroups_per_dimension` (65535) on every path, the tiled path's pixel
/// blocks on a 2-D grid that covers them all with less than one row to spare.
#[test]
fn conv_grids_fit_the_workgroup_limit_at_the_loaders_largest_shapes() {
    use bayesdepth::diagnostics::ConvGeometry;
    use bayesdepth::RegisterTile;
    let widths = Widths::new([8192; 5], [8192; 5]);
    let dropout = DropoutSettings::variant("none", 0.0, DropoutMode::Element).unwrap();
    let plan = Plan::new(&widths, 8192, 8192, &dropout, false).unwrap();
    let geometries = [
        ConvGeometry::PER_LANE,
        ConvGeometry::subgroup(8),
        ConvGeometry::subgroup(64),
        ConvGeometry::tiled(64),
        ConvGeometry::tiled(256),
        ConvGeometry::tiled(256).with_register_tile(RegisterTile::LARGE),
    ];
    let mut rows_used = 0;
    for op in &plan.ops {
        let OpKind::Conv { spec, weights, .. } = &op.kind else {
            continue;
        };
        for geometry in geometries {
            let layout = spec.layout(geometry);
            assert!(
                layout.workgroups.iter().all(|&g| (1..=65535).contains(&g)),
                "{weights} on {geometry:?}: {:?}",
                layout.workgroups
            );
            if geometry.path == bayesdepth::ConvPath::Tiled {
                let (h, w) = spec.out_size();
                // 16 invocations of the register tile's pixels a block.
                let blocks = (h * w).div_ceil(16 * geometry.register_tile.pixels);
                let [x, y, _] = layout.workgroups;
                assert!(
                    x * y >= blocks && x * (y - 1) < blocks,
                    "{weights}: {x} x {y} for {blocks}"
                );
                rows_used = rows_used.max(y);
            }
        }
    }
    // The stem's 4096 x 4096 outputs are 262144 blocks: more than one row.
    assert!(rows_used > 1, "{rows_used}");
}

/// A context of bayesdepth's own requests the adapter's binding and buffer limits (up to
/// what the largest device-side image needs) instead of WebGPU's defaults, so that the host
/// fallback is left to devices that cannot hold an image.
#[test]
fn own_devices_request_the_adapters_limits() {
    let Some(ctx) = gpu() else { return };
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .into_iter()
        .find(|a| a.get_info().name == ctx.adapter_info().name)
        .expect("the context's adapter is enumerated");
    let offered = adapter.limits();
    let cap = bayesdepth::diagnostics::DEVICE_BINDING_BYTES;
    let default = wgpu::Limits::default();
    let got = ctx.limits();
    assert_eq!(
        got.max_storage_buffer_binding_size,
        offered
            .max_storage_buffer_binding_size
            .min(cap)
            .max(default.max_storage_buffer_binding_size)
    );
    assert_eq!(
        got.max_buffer_size,
        offered
            .max_buffer_size
            .min(cap)
            .max(default.max_buffer_size)
    );
    assert_eq!(
        got.max_texture_dimension_2d,
        offered.max_texture_dimension_2d
    );
    eprintln!(
        "{}: bindings of {} B (WebGPU's default {} B)",
        ctx.adapter_info().name,
        got.max_storage_buffer_binding_size,
        default.max_storage_buffer_binding_size
    );
}

/// Kernels given shapes whose element counts pass u32 refuse them as shape errors (the
/// buffers do not hold them) instead of overflowing.
#[test]
fn kernels_refuse_shapes_past_u32_cleanly() {
    let Some(ctx) = gpu() else { return };
    let small = ctx.storage_zeroed("small", 16).unwrap();
    let err = MaxPool::new(&ctx, &small, &small, 8192, 8192, 8192)
        .err()
        .expect("must fail");
    assert!(matches!(err, Error::Shape { .. }), "{err}");
    let err = Conv2dWeights::new(
        &ctx,
        "huge",
        &[0.0; 4],
        &[0.0],
        8192,
        8192,
        7,
        bayesdepth::WeightPrecision::AsStored,
    )
    .err()
    .expect("must fail");
    assert!(matches!(err, Error::Shape { .. }), "{err}");
}

#[test]
fn dispatch_grids_stay_within_the_limit() {
    let wg = WORKGROUP_1D;
    let d = Dispatch::new("k", wg * 10, 4).unwrap();
    assert_eq!((d.groups_x, d.groups_y), (4, 3));
    let d = Dispatch::new("k", 1, 65535).unwrap();
    assert_eq!((d.groups_x, d.groups_y), (1, 1));
    let d = Dispatch::new("k", wg * 16, 4).unwrap();
    assert_eq!((d.groups_x, d.groups_y), (4, 4));
    let err = Dispatch::new("k", wg * 17, 4).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::DeviceLimit);
    assert!(err.to_string().contains("17 workgroups"), "{err}");
}

/// A host device that allows only 8 workgroups per dimension: 1-D kernels lay their work over
/// several rows of the grid and still compute every element once (the shader reads the row
/// stride from the dispatch), and a network whose conv dispatches do not fit is refused with
/// the limit named, not by a wgpu validation error.
#[test]
fn a_device_with_a_small_workgroup_limit_is_respected() {
    if gpu().is_none() {
        return;
    }
    let ctx = device_with(wgpu::Limits {
        max_compute_workgroups_per_dimension: 8,
        ..wgpu::Limits::default()
    });
    assert_eq!(ctx.limits().max_compute_workgroups_per_dimension, 8);

    // 3 rows of 8 workgroups and a partial fourth.
    let n = (WORKGROUP_1D * 8 * 3 + 5) as usize;
    let mut rng = Rng(11);
    let d = rng.vec(n, 0.5, 3.0);
    let v = rng.vec(n, 0.0, 1.0);
    let samples = ctx
        .storage_from("samples", &[d.as_slice(), v.as_slice()].concat())
        .unwrap();
    let acc = ctx.storage_zeroed("acc", 3 * n).unwrap();
    let pass = ctx.uniform("pass", &PassInfo::new(0, 0)).unwrap();
    let update = WelfordUpdate::new(&ctx, &samples, &acc, &pass, n as u32).unwrap();
    ctx.run("welford", |enc| {
        let mut p = enc.begin_compute_pass(&Default::default());
        update.encode(&mut p);
    })
    .unwrap();
    let got = ctx.read_f32(&acc).unwrap();
    let mut want = Accumulators::new(n);
    want.update(&d, &v);
    assert_eq!(
        got[..n],
        want.mean[..],
        "every element written once, by its own invocation"
    );

    let model = Model::load(fixtures().join("tiny.safetensors")).unwrap();
    let err = session(ctx, &[model], ModelConfig::default())
        .err()
        .expect("the tiny model's convs need more than 8 workgroups in y");
    assert_eq!(err.kind(), ErrorKind::DeviceLimit, "{err}");
    assert!(
        err.to_string()
            .contains("max_compute_workgroups_per_dimension"),
        "{err}"
    );
}

/// A readback that fails (here: a buffer that cannot be mapped) is an error, and the context
/// and the predictor on it go on working: the next prediction gives the same bits.
#[test]
fn a_failed_readback_leaves_the_predictor_usable() {
    let Some(ctx) = gpu().map(Arc::new) else {
        return;
    };
    let model = Model::load(fixtures().join("tiny.safetensors")).unwrap();
    let mut p = session(ctx.clone(), &[model], ModelConfig::default()).unwrap();
    let opts = RunOptions::new(2).with_seed(5);
    let before = p.predict(&tiny_image(), opts).unwrap();
    let not_mappable = ctx.storage_zeroed("not mappable", 4).unwrap();
    let err = ctx
        .map_read(not_mappable.buffer(), "not mappable")
        .expect_err("a storage buffer cannot be mapped");
    assert!(matches!(err, Error::Readback { .. }), "{err}");
    let after = p.predict(&tiny_image(), opts).unwrap();
    assert_eq!(before, after);
}

/// Predictors built at the same time on one shared context each report the memory they hold:
/// the same as one built alone.
#[test]
fn predictors_built_at_once_report_their_own_memory() {
    let Some(ctx) = gpu().map(Arc::new) else {
        return;
    };
    let model = Model::load(fixtures().join("tiny.safetensors")).unwrap();
    let image = tiny_image();
    let build = |ctx: Arc<GpuContext>| {
        let mut p = session(ctx, std::slice::from_ref(&model), ModelConfig::default()).unwrap();
        p.predict(&image, RunOptions::new(1)).unwrap();
        p.memory()
    };
    let alone = build(ctx.clone());
    assert!(alone.uniforms > 0 && alone.total() > alone.uniforms);
    let together: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..3)
            .map(|_| {
                let ctx = ctx.clone();
                s.spawn(|| build(ctx))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for m in together {
        assert_eq!(m, alone);
    }
}

/// An image whose upload or output planes do not fit the device's binding limit (12 MP and
/// more under WebGPU's defaults; here a device limited to 1 MiB per binding and a 320x240
/// image, 1.2 MB of planes) is predicted through the host path: resized on the host, its
/// passes on the GPU. It gives the prediction of the same image on a device that holds it,
/// within the fixtures' bound (the two resizes agree to 1e-5), at the image's size.
/// `Predictor::run`, which leaves the planes on the GPU, refuses it by the limit's name.
#[test]
fn images_past_the_binding_limit_are_predicted_through_the_host() {
    let Some(full) = gpu() else { return };
    let small = device_with(wgpu::Limits {
        max_storage_buffer_binding_size: 1 << 20,
        ..wgpu::Limits::default()
    });
    let (w, h) = (320u32, 240u32);
    let mut rng = Rng(48);
    let data: Vec<u8> = (0..w * h * 3)
        .map(|_| (rng.next_u64() & 0xff) as u8)
        .collect();
    let image = RgbImage::new(w, h, data).unwrap();
    let model = || Model::load(fixtures().join("tiny.safetensors")).unwrap();
    let opts = RunOptions::new(3).with_seed(4);
    let mut on_small = session(small, &[model()], ModelConfig::default()).unwrap();
    let got = on_small.predict(&image, opts).unwrap();
    let mut on_full = session(Arc::new(full), &[model()], ModelConfig::default()).unwrap();
    let want = on_full.predict(&image, opts).unwrap();
    assert_eq!((got.width, got.height, got.samples), (w, h, 3));
    for (name, g, e) in [
        ("depth", &got.depth, &want.depth),
        ("epistemic", &got.epistemic, &want.epistemic),
        ("aleatoric", &got.aleatoric, &want.aleatoric),
        ("total", &got.total, &want.total),
    ] {
        check_within_range(name, g, e, 1e-4, 1e-6).unwrap_or_else(|m| panic!("{m}"));
    }
    let err = on_small
        .run(&image, opts)
        .expect_err("run keeps planes on the GPU");
    assert_eq!(err.kind(), ErrorKind::DeviceLimit, "{err}");
    assert!(
        err.to_string().contains("max_storage_buffer_binding_size"),
        "{err}"
    );
}
