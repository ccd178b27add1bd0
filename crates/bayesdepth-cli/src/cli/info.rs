//! `bayesdepth info`: the adapter in use, its limits and features, the device profile the
//! kernels' geometry is chosen from, and the geometry each conv of a model gets.

use anyhow::{Context, Result};

use super::common::{self, ModelArgs};

#[derive(clap::Args)]
pub struct Args {
    /// The model whose convs' geometry is listed (default: the shipped demo model).
    #[command(flatten)]
    model: ModelArgs,
    /// Write the same facts as JSON to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let ctx = common::gpu()?;
    let info = ctx.adapter_info();
    let limits = ctx.limits();
    let profile = ctx.profile();
    let geometry = ctx.conv_geometry();
    println!(
        "adapter:   {} ({:?}, {:?})",
        info.name, info.device_type, info.backend
    );
    println!("driver:    {} {}", info.driver, info.driver_info);
    if let Some(note) = common::lavapipe_note() {
        println!("lavapipe:  {note}");
    }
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
        "profile:   {:?}, subgroups {}-{} lanes ({}), {} invocations and {} B of workgroup \
         storage per workgroup, shader-f16 {}, host CPU {} ({})",
        profile.device_type,
        profile.subgroup_sizes.0,
        profile.subgroup_sizes.1,
        if profile.subgroups {
            "enabled"
        } else {
            "not enabled"
        },
        profile.max_invocations,
        profile.workgroup_storage_bytes,
        if profile.shader_f16 { "yes" } else { "no" },
        profile.host_isa.name(),
        profile.host_vendor.name()
    );
    println!(
        "convs:     {:?} path, {} lanes per workgroup{} (force one with {}=per-lane|subgroup|tiled)",
        geometry.path,
        geometry.lanes,
        if geometry.path == bayesdepth::ConvPath::Tiled {
            " at most"
        } else {
            ""
        },
        bayesdepth::diagnostics::CONV_PATH_ENV
    );
    println!("why:       {}", ctx.conv_reason());
    if geometry.path != bayesdepth::ConvPath::Tiled {
        println!(
            "reads:     {} ({}=storage|texture)",
            match geometry.reads {
                bayesdepth::ConvReads::Storage => "weights and inputs from storage buffers",
                bayesdepth::ConvReads::Texture =>
                    "weights and vec4 input rows through textures (textureLoad)",
            },
            bayesdepth::diagnostics::CONV_READS_ENV
        );
        println!(
            "pixels:    {} output pixels a lane per layer (twice for 2 channels a lane{}, half for the stem, at least a row of 32 for a Winograd GEMM of rows of 32; {}=16|32|64){}",
            geometry.pixels,
            match geometry.one_channel_pixels {
                1 => String::new(),
                n => format!(", {n} times for a 3x3 conv of 1 channel a lane"),
            },
            bayesdepth::diagnostics::CONV_PIXELS_ENV,
            if geometry.pixels < bayesdepth::diagnostics::ConvGeometry::DEFAULT_PIXELS {
                ": fewer than 64, for this driver's compile time at the first dispatch"
            } else {
                ""
            }
        );
    } else {
        let tile = geometry.register_tile;
        let names: Vec<&str> = bayesdepth::RegisterTile::NAMES
            .iter()
            .map(|&(n, _)| n)
            .collect();
        println!(
            "registers: {}x{}: output pixels x channels an invocation accumulates, blocks of {} pixels ({}={}; 8x8 on discrete GPUs, 4x4 on other GPUs; not yet timed on a GPU)",
            tile.pixels,
            tile.channels,
            bayesdepth::diagnostics::tiled_pixels(geometry),
            bayesdepth::diagnostics::REGISTER_TILE_ENV,
            names.join("|")
        );
    }
    println!(
        "winograd:  {} ({}=off|f2|f4|auto)",
        match geometry.winograd {
            bayesdepth::Winograd::Off => "off: every conv direct".to_string(),
            bayesdepth::Winograd::Auto(at) => format!(
                "auto: F4 on the 3x3 stride-1 convs of at least {} output channels and {}x{} pixels{}{} (where it measured faster on this driver), direct elsewhere",
                at.channels,
                at.height,
                at.width,
                match at.largest {
                    Some([h, w]) => format!(" and at most {h}x{w}"),
                    None => String::new(),
                },
                match at.f2 {
                    Some([c, h, w]) => format!(", F2 on the others of at least {c} and {h}x{w}"),
                    None => String::new(),
                }
            ),
            tile => format!(
                "{tile:?} on the 3x3 stride-1 convs whose rows are whole vec4s (input transform, GEMM, output transform)"
            ),
        },
        bayesdepth::diagnostics::WINOGRAD_ENV
    );
    if geometry.winograd != bayesdepth::Winograd::Off
        && geometry.reads == bayesdepth::ConvReads::Texture
    {
        println!(
            "           the transformed input in {}, the GEMM's sums in textures",
            match geometry.winograd_input {
                bayesdepth::ConvReads::Texture => "textures",
                bayesdepth::ConvReads::Storage =>
                    "a storage buffer (this driver's texture stores cost more)",
            }
        );
    }
    println!(
        "philox:    {} (shader-int64 {}; {}=portable keeps 32-bit words)",
        if ctx.philox_int64() {
            "64-bit multiplies"
        } else {
            "portable 32-bit words"
        },
        if profile.shader_int64 { "yes" } else { "no" },
        bayesdepth::diagnostics::PHILOX_ENV
    );
    let models = args.model.load()?;
    let predictor = common::session(ctx.clone(), &models, args.model.config()?)
        .context("building the predictor")?;
    let layouts = predictor.model().conv_layouts();
    println!(
        "convs of {} at {}x{} (lanes, tile x rows pixels per workgroup, channels per lane, \
         workgroups; vec4 rows: input rows loaded four columns at a time):",
        models[0].path.display(),
        predictor.model().meta().height,
        predictor.model().meta().width
    );
    for (name, l) in &layouts {
        println!(
            "  {name:<24} {:>3} lanes, {:>2} x {} px, {} ch/lane, {:?}{}{}",
            l.lanes,
            l.tile,
            l.rows,
            l.channels_per_lane,
            l.workgroups,
            if l.vec4_rows { ", vec4 rows" } else { "" },
            match l.winograd {
                bayesdepth::Winograd::Off | bayesdepth::Winograd::Auto(_) => "",
                bayesdepth::Winograd::F2 => ", Winograd F(2x2,3x3): its GEMM",
                bayesdepth::Winograd::F4 => ", Winograd F(4x4,3x3): its GEMM",
            }
        );
    }
    if let Some(path) = args.json {
        let convs: Vec<_> = layouts
            .iter()
            .map(|(name, l)| serde_json::json!({ "name": name, "layout": l }))
            .collect();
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
            "conv_path": format!("{:?}", ctx.conv_path()),
            "conv_reason": ctx.conv_reason(),
            "profile": profile,
            "conv_geometry": geometry,
            "philox_int64": ctx.philox_int64(),
            "convs": convs,
        });
        std::fs::write(&path, serde_json::to_string_pretty(&value)?)
            .with_context(|| format!("writing `{}`", path.display()))?;
    }
    Ok(())
}
