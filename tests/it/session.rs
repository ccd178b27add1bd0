//! The embedder's API: one model on the device for many sessions (streams, threads), the one
//! way in over every input, the host's own encoder, `Send` futures, waits with timeouts and
//! readbacks that fail or are cancelled, predictions into the caller's planes.

use std::alloc::{GlobalAlloc, Layout, System};
use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use bayesdepth::{
    Error, ErrorKind, GpuContext, GpuModel, ImageView, Input, Model, ModelConfig, PixelFormat,
    Prediction, RgbImage, RunOptions, Session,
};

use crate::common::{gpu, Rng};

/// Counts the bytes the test process allocates (for the steady-state test below).
struct Counting;

static ALLOCATED: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATED.fetch_add(layout.size() as u64, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATED.fetch_add(new_size as u64, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn tiny() -> Model {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    Model::load(dir.join("tiny.safetensors")).unwrap()
}

fn model() -> Option<Arc<GpuModel>> {
    let ctx = Arc::new(gpu()?);
    Some(Arc::new(
        GpuModel::new(ctx, &[tiny()], ModelConfig::default()).unwrap(),
    ))
}

/// A `w` x `h` image of seeded noise.
fn noise(w: u32, h: u32, seed: u64) -> RgbImage {
    let mut rng = Rng(seed);
    let data = (0..w * h * 3)
        .map(|_| (rng.next_u64() & 0xff) as u8)
        .collect();
    RgbImage::new(w, h, data).unwrap()
}

// The public types and futures cross threads: checked when the tests compile.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<GpuContext>();
    send_sync::<GpuModel>();
    send_sync::<Session>();
    send_sync::<Model>();
    send_sync::<Prediction>();
    send_sync::<Error>();
    send_sync::<ImageView<'static>>();
    send_sync::<Input<'static>>();
    send_sync::<RunOptions>();
};

fn assert_send<T: Send>(_: &T) {}

#[test]
fn the_async_prediction_is_a_send_future() {
    // Every public future, built and dropped unpolled.
    let options = bayesdepth::ContextOptions::default();
    assert_send(&GpuContext::new_async(options));
    let Some(model) = model() else { return };
    let ctx = model.context().clone();
    assert_send(&GpuModel::new_async(ctx, &[], ModelConfig::default()));
    assert_send(&model.session_async());
    let mut session = model.session().unwrap();
    let image = noise(32, 24, 1);
    let future = session.predict_async(&image, RunOptions::new(1));
    assert_send(&future);
    // Awaited on an executor (here pollster) it predicts the blocking call's bits.
    let got = pollster::block_on(future).unwrap();
    assert_eq!(got, session.predict(&image, RunOptions::new(1)).unwrap());
}

/// Two sessions on one model: the weights are on the device once (the allocator grows by
/// the weights and each session's own buffers, not by two copies of the weights).
#[test]
fn the_memory_report_counts_the_weights_once_for_two_sessions() {
    let Some(ctx) = gpu() else { return };
    let ctx = Arc::new(ctx);
    let image = noise(96, 64, 2);
    let before = ctx.device().generate_allocator_report();
    let model = Arc::new(GpuModel::new(ctx.clone(), &[tiny()], ModelConfig::default()).unwrap());
    let mut a = model.session().unwrap();
    let mut b = model.session().unwrap();
    a.predict(&image, RunOptions::new(2)).unwrap();
    b.predict(&image, RunOptions::new(2)).unwrap();
    let (ra, rb) = (a.memory(), b.memory());
    assert_eq!(ra.weights, model.weight_bytes());
    assert_eq!(rb.weights, model.weight_bytes());
    assert!(ra.weights > 0);
    // Each session's own buffers; the weights once.
    let held = ra.total() + rb.total() - model.weight_bytes();
    let Some((before, after)) = before.zip(ctx.device().generate_allocator_report()) else {
        eprintln!("this backend gives no allocator report");
        return;
    };
    let grown = after.total_allocated_bytes - before.total_allocated_bytes;
    assert!(
        grown >= held,
        "allocator grew by {grown} B, sessions hold {held} B"
    );
    // A second copy of the weights would not fit the allocator's slack.
    assert!(
        grown < held + model.weight_bytes() / 2,
        "allocator grew by {grown} B for {held} B held: the weights are there twice"
    );
    assert!(
        grown <= held + held / 4,
        "allocator grew by {grown} B, sessions hold {held} B"
    );
}

/// Two sessions on one model predicting at the same time from two threads give the bits each
/// gives alone.
#[test]
fn two_sessions_predicting_at_once_give_their_single_threaded_bits() {
    let Some(model) = model() else { return };
    let jobs = [
        (noise(96, 64, 3), RunOptions::new(4).with_seed(5)),
        (noise(40, 30, 4), RunOptions::new(6).with_seed(6)),
    ];
    let alone: Vec<Prediction> = jobs
        .iter()
        .map(|(image, opts)| model.session().unwrap().predict(image, *opts).unwrap())
        .collect();
    let together: Vec<Vec<Prediction>> = std::thread::scope(|scope| {
        let threads: Vec<_> = jobs
            .iter()
            .map(|(image, opts)| {
                let model = model.clone();
                scope.spawn(move || {
                    let mut session = model.session().unwrap();
                    (0..3)
                        .map(|_| session.predict(image, *opts).unwrap())
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    });
    for (i, (runs, want)) in together.iter().zip(&alone).enumerate() {
        for (k, got) in runs.iter().enumerate() {
            assert_eq!(got, want, "thread {i}, prediction {k}");
        }
    }
}

/// Host images in every byte order and with padded rows predict the bits of the packed RGB
/// image they show.
#[test]
fn host_views_of_any_layout_predict_the_bits_of_the_rgb_image() {
    let Some(model) = model() else { return };
    let mut session = model.session().unwrap();
    let image = noise(37, 23, 7);
    let opts = RunOptions::new(2).with_seed(3);
    let want = session.predict(&image, opts).unwrap();
    for format in PixelFormat::ALL {
        let bpp = format.bytes_per_pixel();
        let stride = 37 * bpp + 13;
        let mut data = vec![0x5Au8; stride * 23];
        for (i, px) in image.data.chunks(3).enumerate() {
            let (x, y) = (i % 37, i / 37);
            let at = &mut data[y * stride + x * bpp..][..bpp];
            let rgb = match format {
                PixelFormat::Bgr8 | PixelFormat::Bgra8 => [px[2], px[1], px[0]],
                _ => [px[0], px[1], px[2]],
            };
            at[..3].copy_from_slice(&rgb);
        }
        let view = ImageView::new(&data, 37, 23, stride, format).unwrap();
        assert_eq!(session.predict(view, opts).unwrap(), want, "{format:?}");
    }
}

/// A prediction recorded into the host's own encoder, submitted by the host, leaves the bits
/// of a blocking prediction in the buffer it hands back.
#[test]
fn a_prediction_recorded_into_the_hosts_encoder_gives_the_same_bits() {
    let Some(model) = model() else { return };
    let ctx = model.context().clone();
    let mut session = model.session().unwrap();
    let image = noise(50, 40, 8);
    let opts = RunOptions::new(5).with_seed(2);
    let want = session.predict(&image, opts).unwrap();
    let mut encoder = ctx.device().create_command_encoder(&Default::default());
    let planes = session.encode(&mut encoder, &image, opts).unwrap();
    let buffer = planes.clone();
    ctx.queue().submit([encoder.finish()]);
    let n = 50 * 40;
    let got: Vec<f32> =
        bytemuck::pod_collect_to_vec(&ctx.read_bytes(&buffer, 0, 16 * n as u64).unwrap());
    let flat: Vec<f32> = [&want.depth, &want.epistemic, &want.aleatoric, &want.total]
        .into_iter()
        .flatten()
        .copied()
        .collect();
    assert_eq!(got.len(), 4 * n);
    assert!(got
        .iter()
        .zip(&flat)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // More samples than one encoder holds are refused by name.
    let mut encoder = ctx.device().create_command_encoder(&Default::default());
    let err = session
        .encode(&mut encoder, &image, RunOptions::new(100_000))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::InvalidInput, "{err}");
}

/// A wait past the caller's timeout is its own error; the readback is unmapped and the
/// session predicts the right bits afterwards. So does a future dropped mid-wait.
#[test]
fn a_timed_out_or_cancelled_readback_leaves_the_session_working() {
    let Some(model) = model() else { return };
    let mut session = model.session().unwrap();
    let image = noise(96, 64, 9);
    let opts = RunOptions::new(64).with_seed(4);
    let want = session.predict(&image, opts).unwrap();
    // 64 passes take lavapipe well over a millisecond: a zero timeout expires.
    let err = session
        .predict(&image, opts.with_timeout(Duration::ZERO))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(matches!(err, Error::Timeout { .. }), "{err}");
    assert_eq!(
        session.predict(&image, opts).unwrap(),
        want,
        "after a timeout"
    );
    // The async prediction polled once (it submits and starts mapping), then dropped.
    {
        let mut future = Box::pin(session.predict_async(&image, opts));
        let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
        assert!(
            future.as_mut().poll(&mut cx).is_pending(),
            "64 passes cannot be done at the first poll"
        );
    }
    assert_eq!(
        session.predict(&image, opts).unwrap(),
        want,
        "after a cancelled future"
    );
}

/// Bytes the process allocates per call of `f`, over `calls` calls.
fn allocated_per_call(calls: u64, mut f: impl FnMut()) -> u64 {
    let start = ALLOCATED.load(Ordering::Relaxed);
    for _ in 0..calls {
        f();
    }
    (ALLOCATED.load(Ordering::Relaxed) - start) / calls
}

/// In steady state `predict_into` refills the caller's planes: what it allocates per call
/// does not grow with the image (wgpu allocates a fixed amount per submission, pass, write
/// and readback of its own: see the test after this one), where `predict` allocates four new
/// planes. Measured at two sizes, the second four times the pixels, from a host image and
/// from one already on the device.
#[test]
fn predicting_into_the_callers_planes_allocates_nothing_plane_sized() {
    let Some(model) = model() else { return };
    let ctx = model.context().clone();
    let mut session = model.session().unwrap();
    let opts = RunOptions::new(1);
    let mut per_size = Vec::new();
    for (w, h) in [(256u32, 192u32), (512, 384)] {
        let image = noise(w, h, 10);
        let words = bayesdepth::kernels::preprocess::pack_rgb(&image.data);
        let frame = ctx.storage_from("frame", &words).unwrap();
        let on_device = Input::Rgb8Buffer {
            buffer: frame.buffer(),
            width: w,
            height: h,
        };
        let mut out = Prediction::default();
        // The first calls build the buffers of this size and size the planes.
        for _ in 0..2 {
            session.predict_into(&image, opts, &mut out).unwrap();
            session.predict_into(on_device, opts, &mut out).unwrap();
        }
        let host = allocated_per_call(4, || session.predict_into(&image, opts, &mut out).unwrap());
        let device = allocated_per_call(4, || {
            session.predict_into(on_device, opts, &mut out).unwrap()
        });
        let mut fresh = Prediction::default();
        let predict = allocated_per_call(1, || fresh = session.predict(on_device, opts).unwrap());
        assert_eq!(fresh, out);
        let plane = u64::from(w * h) * 4;
        eprintln!(
            "{w}x{h}: bytes allocated per call: predict_into from the host {host}, from the \
             device {device}; predict {predict}; one plane {plane}"
        );
        assert!(predict >= 4 * plane, "{predict}");
        per_size.push((host, device, plane));
    }
    let [(host_a, device_a, plane_a), (host_b, device_b, plane_b)] = per_size[..] else {
        unreachable!()
    };
    // Four times the pixels: three more small planes' worth (3 x 4 planes) if the planes
    // were allocated; allow a tenth of one small plane of drift.
    let slack = plane_a / 10;
    assert!(plane_b == 4 * plane_a);
    assert!(
        device_b <= device_a + slack,
        "from the device: {device_a} B per call at the small size, {device_b} B at 4x"
    );
    assert!(
        host_b <= host_a + slack,
        "from the host: {host_a} B per call at the small size, {host_b} B at 4x"
    );
}

/// A device of bayesdepth's own that is lost (destroyed here) makes every later call fail
/// with its own error kind, not a hang or a validation error.
#[test]
fn a_lost_device_is_its_own_error() {
    let Some(model) = model() else { return };
    let mut session = model.session().unwrap();
    let image = noise(32, 24, 11);
    session.predict(&image, RunOptions::new(1)).unwrap();
    model.context().device().destroy();
    let err = session.predict(&image, RunOptions::new(1)).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::DeviceLost, "{err}");
    assert!(model.context().lost().is_some());
}

/// Members whose metadata differs in anything but dropout are refused by name.
#[test]
fn an_ensemble_of_members_with_other_metadata_is_refused() {
    let Some(ctx) = gpu() else { return };
    let ctx = Arc::new(ctx);
    let mut other = tiny();
    other.meta.max_depth_m *= 2.0;
    let err = GpuModel::new(ctx, &[tiny(), other], ModelConfig::default())
        .err()
        .expect("must be refused");
    assert_eq!(err.kind(), ErrorKind::InvalidInput, "{err}");
    assert!(err.to_string().contains("max_depth"), "{err}");
}

/// Why `predict_into` is not allocation-free: wgpu itself allocates on the host for every
/// command encoder and submission, compute pass, `write_buffer` and mapped readback, even for
/// a kernel that does nothing (the bytes per call are printed). A canary: should wgpu stop
/// allocating for one of them, this fails, and `predict_into` can be made to follow.
#[test]
fn wgpu_allocates_for_every_submission_pass_write_and_readback() {
    let Some(ctx) = gpu() else { return };
    let device = ctx.device();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("add one"),
        source: wgpu::ShaderSource::Wgsl(
            "@group(0) @binding(0) var<storage, read_write> b: array<f32>;
             @compute @workgroup_size(8) fn main(@builtin(global_invocation_id) i: vec3<u32>) {
                 b[i.x] = b[i.x] + 1.0;
             }"
            .into(),
        ),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("add one"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let buffer = |usage| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: 4096,
            usage,
            mapped_at_creation: false,
        })
    };
    use wgpu::BufferUsages as U;
    let data = buffer(U::STORAGE | U::COPY_DST | U::COPY_SRC);
    let read = buffer(U::MAP_READ | U::COPY_DST);
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: data.as_entire_binding(),
        }],
    });
    // (compute passes, dispatches in each, write_buffer calls, a mapped readback)
    let mut bytes = Vec::new();
    for (passes, dispatches, writes, readback) in [
        (0u32, 0u32, 0u32, false),
        (1, 1, 0, false),
        (2, 1, 0, false),
        (1, 1, 1, false),
        (1, 1, 0, true),
    ] {
        let mut call = || {
            for _ in 0..writes {
                ctx.queue().write_buffer(&data, 0, &[0u8; 256]);
            }
            let mut enc = device.create_command_encoder(&Default::default());
            for _ in 0..passes {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for _ in 0..dispatches {
                    pass.set_pipeline(&pipeline);
                    pass.set_bind_group(0, &bind, &[]);
                    pass.dispatch_workgroups(1, 1, 1);
                }
            }
            if readback {
                enc.copy_buffer_to_buffer(&data, 0, &read, 0, 4096);
            }
            let index = ctx.queue().submit([enc.finish()]);
            if readback {
                read.slice(..).map_async(wgpu::MapMode::Read, |_| {});
            }
            let wait = |index| wgpu::PollType::Wait {
                submission_index: index,
                timeout: None,
            };
            device.poll(wait(Some(index))).unwrap();
            if readback {
                device.poll(wait(None)).unwrap();
                assert_eq!(read.slice(..).get_mapped_range().unwrap().len(), 4096);
                read.unmap();
            }
        };
        for _ in 0..3 {
            call();
        }
        let per_call = allocated_per_call(8, &mut call);
        eprintln!(
            "wgpu: {passes} compute passes of {dispatches} dispatch, {writes} write_buffer, \
             readback {readback}: {per_call} B allocated per call"
        );
        bytes.push(per_call);
    }
    let [submit, one_pass, two_passes, write, readback] = bytes[..] else {
        unreachable!()
    };
    assert!(submit > 0, "an empty submission allocated nothing");
    assert!(two_passes > one_pass, "a compute pass allocated nothing");
    assert!(write > one_pass, "write_buffer allocated nothing");
    assert!(readback > one_pass, "a readback allocated nothing");
}
