//! A host application that owns its wgpu device, lends it to bayesdepth, hands it a camera
//! frame that is already a `Bgra8Unorm` texture on that device (a swapchain's format), has
//! bayesdepth record the prediction into the host's own command encoder, and consumes it on
//! the GPU in the same submission: its own compute shader colormaps the total variance into
//! a texture, which it then saves as a PNG. Nothing crosses to the host between the frame and
//! the colormap. Runs headless (lavapipe on a machine without a GPU).
//!
//!     cargo run --example host_app -- [MODEL] [OUT.png]
//!
//! MODEL defaults to the tiny test model, OUT to `host_app_uncertainty.png`.

use std::sync::Arc;

use anyhow::{Context, Result};
use bayesdepth::{ContextOptions, GpuContext, GpuModel, Model, ModelConfig, RunOptions};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let model_path = args
        .get(1)
        .map_or("tests/fixtures/tiny.safetensors", String::as_str);
    let out_path = args
        .get(2)
        .map_or("host_app_uncertainty.png", String::as_str);

    // The host's own device.
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .context("no adapter")?;
    let (device, queue) =
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default()))?;
    println!("host device on {}", adapter.get_info().name);

    // Lend it to bayesdepth.
    let ctx = Arc::new(GpuContext::from_device(
        device.clone(),
        queue.clone(),
        adapter.get_info(),
        &ContextOptions::default(),
    )?);
    let model = Model::load(model_path)?;
    let model = Arc::new(GpuModel::new(ctx, &[model], ModelConfig::default())?);
    let mut session = model.session()?;

    // The host's camera frame, already a texture on its device (here: a gradient with a
    // bright box, written once; in an application, a render target or a decoded camera image).
    let (w, h) = (160u32, 120u32);
    let mut rgba = Vec::with_capacity((w * h * 4) as usize);
    for y in 0..h {
        for x in 0..w {
            let inside = (40..100).contains(&x) && (30..80).contains(&y);
            let v = if inside { 230 } else { (x * 255 / w) as u8 };
            // Blue, green, red, alpha.
            rgba.extend_from_slice(&[128, (y * 255 / h) as u8, v, 255]);
        }
    }
    let extent = wgpu::Extent3d {
        width: w,
        height: h,
        depth_or_array_layers: 1,
    };
    let frame = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("camera frame"),
        size: extent,
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Bgra8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    queue.write_texture(
        frame.as_image_copy(),
        &rgba,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(4 * w),
            rows_per_image: Some(h),
        },
        extent,
    );
    // bayesdepth reads the texture directly and records into the host's encoder: no host
    // image, no readback, one submission with the host's own work after it.
    let mut encoder = device.create_command_encoder(&Default::default());
    let planes = session.encode(&mut encoder, &frame, RunOptions::new(16).with_seed(1))?;

    // The host's kernel reads bayesdepth's buffer directly: no readback in between.
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("uncertainty"),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("host colormap"),
        source: wgpu::ShaderSource::Wgsl(include_str!("host_colormap.wgsl").into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("host colormap"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let params: [u32; 4] = [w, h, (1e-2f32).ln().to_bits(), (3.0f32).ln().to_bits()];
    let params_buf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("colormap params"),
        size: 16,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&params_buf, 0, bytemuck::cast_slice(&params));
    let view = texture.create_view(&Default::default());
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("colormap"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: params_buf.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: planes.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::TextureView(&view),
            },
        ],
    });
    let row_bytes = (w * 4).div_ceil(256) * 256;
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("texture readback"),
        size: u64::from(row_bytes * h),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
    }
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &readback,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row_bytes),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    queue.submit([encoder.finish()]);
    readback.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
    device.poll(wgpu::PollType::wait_indefinitely())?;
    let bytes = readback.get_mapped_range(..)?.to_vec();
    let mut rgba = Vec::with_capacity((w * h * 4) as usize);
    for row in bytes.chunks_exact(row_bytes as usize) {
        rgba.extend_from_slice(&row[..(w * 4) as usize]);
    }
    image::save_buffer(out_path, &rgba, w, h, image::ExtendedColorType::Rgba8)?;
    println!("wrote {out_path} ({w}x{h}, total standard deviation, log scale 1 cm .. 3 m)");
    Ok(())
}
