//! `bayesdepth info`: the adapter in use, its limits and features.

use anyhow::{Context, Result};
use bayesdepth::GpuContext;

#[derive(clap::Args)]
pub struct Args {
    /// Write the same facts as JSON to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let ctx = GpuContext::new().context("opening the gpu")?;
    let info = ctx.adapter_info();
    let limits = ctx.limits();
    println!(
        "adapter:   {} ({:?}, {:?})",
        info.name, info.device_type, info.backend
    );
    println!("driver:    {} {}", info.driver, info.driver_info);
    println!("features:  {:?}", ctx.device().features());
    println!(
        "limits:    max_storage_buffer_binding_size {} B, max_buffer_size {} B, \
         max_compute_workgroups_per_dimension {}, max_storage_buffers_per_shader_stage {}",
        limits.max_storage_buffer_binding_size,
        limits.max_buffer_size,
        limits.max_compute_workgroups_per_dimension,
        limits.max_storage_buffers_per_shader_stage
    );
    println!(
        "timestamps: {}",
        if ctx.has_timestamps() { "yes" } else { "no" }
    );
    println!(
        "subgroups: {}-{} lanes; conv row loads {:?}",
        info.subgroup_min_size,
        info.subgroup_max_size,
        ctx.row_loads()
    );
    if let Some(path) = args.json {
        let value = serde_json::json!({
            "adapter": info.name,
            "device_type": format!("{:?}", info.device_type),
            "backend": format!("{:?}", info.backend),
            "driver": info.driver,
            "driver_info": info.driver_info,
            "features": format!("{:?}", ctx.device().features()),
            "max_storage_buffer_binding_size": limits.max_storage_buffer_binding_size,
            "max_buffer_size": limits.max_buffer_size,
            "timestamps": ctx.has_timestamps(),
            "subgroup_sizes": [info.subgroup_min_size, info.subgroup_max_size],
            "row_loads": format!("{:?}", ctx.row_loads()),
        });
        std::fs::write(&path, serde_json::to_string_pretty(&value)?)
            .with_context(|| format!("writing `{}`", path.display()))?;
    }
    Ok(())
}
