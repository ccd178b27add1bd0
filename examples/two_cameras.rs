//! Two cameras on one model: the weights go to the device once, each camera's thread gets a
//! session of its own, and both predict at the same time. Prints what each session holds and
//! the device memory of the two together, the shared weights counted once.
//!
//!     cargo run --example two_cameras -- [MODEL]
//!
//! MODEL defaults to the shipped demo model. Runs on lavapipe where there is no GPU.

use std::sync::Arc;

use anyhow::Result;
use bayesdepth::{
    ContextOptions, GpuContext, GpuModel, ImageView, Model, ModelConfig, PixelFormat, RunOptions,
};

fn main() -> Result<()> {
    let model = match std::env::args().nth(1) {
        Some(path) => Model::load(path)?,
        None => Model::load("models/demo_cenc.safetensors")?,
    };
    let ctx = Arc::new(GpuContext::new(ContextOptions::from_env()?)?);
    println!("device: {}", ctx.adapter_info().name);
    let model = Arc::new(GpuModel::new(ctx, &[model], ModelConfig::default())?);

    // Camera 0 delivers BGRA frames (a capture card), camera 1 BGR with padded rows (OpenCV).
    let cameras = [(PixelFormat::Bgra8, 0usize), (PixelFormat::Bgr8, 64)];
    let reports = std::thread::scope(|scope| {
        let threads: Vec<_> = cameras
            .iter()
            .enumerate()
            .map(|(id, &(format, padding))| {
                let model = model.clone();
                scope.spawn(move || -> Result<_> {
                    let mut session = model.session()?;
                    let (w, h) = (256u32, 192u32);
                    let stride = w as usize * format.bytes_per_pixel() + padding;
                    let mut prediction = bayesdepth::Prediction::default();
                    for frame in 0..3u64 {
                        let bytes: Vec<u8> = (0..stride * h as usize)
                            .map(|i| ((i as u64 * 7 + frame * 31 + id as u64 * 101) % 251) as u8)
                            .collect();
                        let view = ImageView::new(&bytes, w, h, stride, format)?;
                        session.predict_into(
                            view,
                            RunOptions::new(4).with_seed(frame),
                            &mut prediction,
                        )?;
                        let mean =
                            prediction.depth.iter().sum::<f32>() / prediction.depth.len() as f32;
                        println!("camera {id} frame {frame}: mean depth {mean:.3} m");
                    }
                    Ok(session.memory())
                })
            })
            .collect();
        threads
            .into_iter()
            .map(|t| t.join().expect("a camera thread panicked"))
            .collect::<Result<Vec<_>>>()
    })?;
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    let mut own = 0;
    for (id, r) in reports.iter().enumerate() {
        let mine = r.total() - r.weights;
        own += mine;
        println!("camera {id}: {:.2} MiB of its own", mib(mine));
    }
    println!(
        "weights {:.2} MiB, on the device once; both cameras together {:.2} MiB",
        mib(model.weight_bytes()),
        mib(model.weight_bytes() + own)
    );
    Ok(())
}
