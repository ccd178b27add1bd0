//! `bayesdepth inspect FILE`: what a weight file holds.

use anyhow::Result;
use bayesdepth::diagnostics::site_name;
use bayesdepth::Model;

#[derive(clap::Args)]
pub struct Args {
    /// The weight file (safetensors, docs/weights_format.md).
    file: std::path::PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let model = Model::load(&args.file)?;
    let m = &model.meta;
    let w = &model.widths;
    println!(
        "file:        {} ({} bytes, {})",
        model.path.display(),
        model.file_bytes,
        model.stored_dtype
    );
    println!("arch:        resnet18-unet, schema format 1");
    println!("members:     {}", model.member_count());
    println!("encoder:     {:?}", w.enc);
    println!("decoder:     {:?}", w.dec);
    println!(
        "input:       {}x{} (h x w), mean {:?}, std {:?}",
        m.height, m.width, m.mean, m.std
    );
    println!("heads:       depth {:?}, scale {:?}", m.depth, m.scale);
    println!("max depth:   {} m", m.max_depth_m);
    let d = &m.dropout;
    println!(
        "dropout:     {} p = {} ({:?} mode), {} sites",
        d.variant,
        d.p,
        d.mode,
        d.sites.len()
    );
    for s in &d.sites {
        println!(
            "             site {s:>2}: {}",
            site_name(*s).unwrap_or_default()
        );
    }
    let params = model.param_count();
    println!(
        "parameters:  {params} per member ({:.2} M), {} bytes as f32",
        params as f64 / 1e6,
        params * 4 * model.member_count()
    );
    Ok(())
}
