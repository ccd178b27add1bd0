//! What the experiments under scripts/experiments/ share: the device, the pipeline, input
//! textures, the timing loop and the readback. Each experiment is a workspace of its own (so
//! that it reruns on the wgpu its own lock names) and takes this crate by path.
use std::time::Instant;

/// The default adapter's device with `features` and the adapter's own limits; prints the
/// adapter and its driver first.
pub fn device(features: wgpu::Features) -> (wgpu::Device, wgpu::Queue) {
    let instance = wgpu::Instance::default();
    let adapter =
        pollster::block_on(instance.request_adapter(&Default::default())).expect("no adapter");
    let info = adapter.get_info();
    println!("adapter: {} ({})", info.name, info.driver_info);
    pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        required_features: features,
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .expect("a device with the features asked for")
}

/// The compute pipeline of `wgsl`'s `main`, its layout from the shader, built without naga's
/// bounds checks (as bayesdepth builds its kernels on lavapipe).
pub fn pipeline(dev: &wgpu::Device, wgsl: String) -> wgpu::ComputePipeline {
    let desc = wgpu::ShaderModuleDescriptor {
        label: None,
        source: wgpu::ShaderSource::Wgsl(wgsl.into()),
    };
    // SAFETY: every index the experiments' kernels compute is clamped or in range by
    // construction (their outputs are then checked against the CPU), as with bayesdepth's own
    // kernels on lavapipe.
    let module =
        unsafe { dev.create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked()) };
    dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: None,
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    })
}

/// A view of an rgba32float texture of `width` x `height` texels holding `texels` (4 f32s each,
/// row by row), for `textureLoad`.
pub fn texture_view(
    dev: &wgpu::Device,
    queue: &wgpu::Queue,
    width: u32,
    height: u32,
    texels: &[f32],
) -> wgpu::TextureView {
    use wgpu::util::DeviceExt;
    dev.create_texture_with_data(
        queue,
        &wgpu::TextureDescriptor {
            label: None,
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        Default::default(),
        bytemuck::cast_slice(texels),
    )
    .create_view(&Default::default())
}

/// Submits `encoder` and waits for the device to finish it.
pub fn submit_and_wait(dev: &wgpu::Device, queue: &wgpu::Queue, encoder: wgpu::CommandEncoder) {
    queue.submit([encoder.finish()]);
    dev.poll(wgpu::PollType::wait_indefinitely())
        .expect("the device");
}

/// The wall time of one untimed run of `run_once` (a pipeline's first run includes its
/// compile), then of `runs` more, sorted (submit and wait, as `cargo bench --bench conv2d`
/// times bayesdepth's kernels), in seconds.
pub fn timed(runs: usize, run_once: impl Fn()) -> (f64, Vec<f64>) {
    let first = Instant::now();
    run_once();
    let first = first.elapsed().as_secs_f64();
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            run_once();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (first, times)
}

/// The first `size` bytes of `buffer` (which has COPY_SRC) as f32s.
pub fn read_f32(
    dev: &wgpu::Device,
    queue: &wgpu::Queue,
    buffer: &wgpu::Buffer,
    size: u64,
) -> Vec<f32> {
    let read = dev.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(buffer, 0, &read, 0, size);
    submit_and_wait(dev, queue, enc);
    read.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    dev.poll(wgpu::PollType::wait_indefinitely())
        .expect("the device");
    let mapped = read.slice(..).get_mapped_range().expect("mapped");
    bytemuck::pod_collect_to_vec(&mapped)
}

/// The larger of `worst` and the error `err`, a NaN counting as infinitely wrong (f64::max
/// alone would pass over it).
pub fn worse(worst: f64, err: f64) -> f64 {
    worst.max(if err.is_nan() { f64::INFINITY } else { err })
}

/// Deterministic test values in [-0.5, 0.5).
pub fn values(n: u32, prime: u32) -> Vec<f32> {
    (0..n)
        .map(|i| (i.wrapping_mul(prime) % 1000) as f32 * 1e-3 - 0.5)
        .collect()
}
