//! The `bayesdepth` metadata object of a weight file (schema version 1).

use std::collections::BTreeSet;

use serde::Deserialize;

use crate::kernels::conv2d::DropoutMode;
use crate::kernels::head::{DepthActivation, ScaleActivation};
use crate::model::{parse_mode, SITE_COUNT};

/// The only schema version this build reads.
pub const FORMAT: u32 = 1;
/// Input sides beyond this are refused as absurd before anything is allocated.
pub const MAX_INPUT_SIDE: u32 = 8192;

#[derive(Deserialize)]
struct RawMeta {
    format: u32,
    arch: String,
    input: RawInput,
    dropout: RawDropout,
    heads: RawHeads,
    max_depth: f64,
    #[serde(default)]
    members: Option<u32>,
}

#[derive(Deserialize)]
struct RawInput {
    height: u32,
    width: u32,
    mean: [f64; 3],
    std: [f64; 3],
}

#[derive(Deserialize)]
struct RawDropout {
    variant: String,
    sites: Vec<u32>,
    p: f64,
    mode: String,
}

#[derive(Deserialize)]
struct RawHeads {
    depth: String,
    scale: String,
}

/// Which sites drop, with what probability and in which mode.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct DropoutSettings {
    pub variant: String,
    pub sites: BTreeSet<u32>,
    pub p: f32,
    pub mode: DropoutMode,
}

impl DropoutSettings {
    /// The sites of a named variant (docs/specification.md section 3: `none`, `CEnc`, `FEnc`, `LEnc`, `CDec`,
    /// `FDec`, `LDec`, `CEncCDec`) dropping with probability `p`.
    pub fn variant(name: &str, p: f32, mode: DropoutMode) -> crate::Result<Self> {
        let sites = crate::model::variant_sites(name).ok_or_else(|| {
            crate::Error::invalid("dropout variant", format!("unknown variant `{name}`"))
        })?;
        Ok(Self {
            variant: name.to_string(),
            sites: sites.into_iter().collect(),
            p,
            mode,
        })
    }

    /// Whether any site drops anything.
    pub fn is_active(&self) -> bool {
        self.p > 0.0 && !self.sites.is_empty()
    }

    /// Whether site `id` drops.
    pub fn drops(&self, id: u32) -> bool {
        self.p > 0.0 && self.sites.contains(&id)
    }
}

/// The validated metadata of a weight file.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct ModelMeta {
    pub height: u32,
    pub width: u32,
    pub mean: [f32; 3],
    pub std: [f32; 3],
    pub dropout: DropoutSettings,
    pub depth: DepthActivation,
    pub scale: ScaleActivation,
    pub max_depth_m: f32,
    pub members: u32,
}

impl ModelMeta {
    /// Parses and validates the JSON text; the error names the offending field.
    pub fn parse(json: &str) -> Result<Self, String> {
        let raw: RawMeta = serde_json::from_str(json)
            .map_err(|e| format!("metadata `bayesdepth` is not valid: {e}"))?;
        if raw.format != FORMAT {
            return Err(format!(
                "metadata `format`: expected {FORMAT}, got {}",
                raw.format
            ));
        }
        if raw.arch != "resnet18-unet" {
            return Err(format!(
                "metadata `arch`: expected `resnet18-unet`, got `{}`",
                raw.arch
            ));
        }
        let (h, w) = (raw.input.height, raw.input.width);
        for (name, v) in [("input.height", h), ("input.width", w)] {
            if v < 64 || v % 32 != 0 || v > MAX_INPUT_SIDE {
                return Err(format!(
                    "metadata `{name}`: expected a multiple of 32 in 64..={MAX_INPUT_SIDE}, got {v}"
                ));
            }
        }
        let finite3 = |name: &str, v: [f64; 3], positive: bool| -> Result<[f32; 3], String> {
            if v.iter().any(|x| !x.is_finite() || (positive && *x <= 0.0)) {
                let what = if positive {
                    "positive finite numbers"
                } else {
                    "finite numbers"
                };
                return Err(format!("metadata `{name}`: expected {what}, got {v:?}"));
            }
            Ok(v.map(|x| x as f32))
        };
        let mean = finite3("input.mean", raw.input.mean, false)?;
        let std = finite3("input.std", raw.input.std, true)?;
        let mut sites = BTreeSet::new();
        for &s in &raw.dropout.sites {
            if s >= SITE_COUNT {
                return Err(format!(
                    "metadata `dropout.sites`: expected ids in 0..{SITE_COUNT}, got {s}"
                ));
            }
            if !sites.insert(s) {
                return Err(format!(
                    "metadata `dropout.sites`: site {s} is listed twice"
                ));
            }
        }
        let p = raw.dropout.p;
        if !(0.0..1.0).contains(&p) {
            return Err(format!(
                "metadata `dropout.p`: expected 0 <= p < 1, got {p}"
            ));
        }
        let mode = parse_mode(&raw.dropout.mode).ok_or_else(|| {
            format!(
                "metadata `dropout.mode`: expected `element` or `channel`, got `{}`",
                raw.dropout.mode
            )
        })?;
        let depth = parse_depth(&raw.heads.depth)?;
        let scale = match raw.heads.scale.as_str() {
            "exp" => ScaleActivation::Exp,
            "softplus" => ScaleActivation::Softplus,
            other => {
                return Err(format!(
                    "metadata `heads.scale`: expected `exp` or `softplus`, got `{other}`"
                ))
            }
        };
        if !(raw.max_depth.is_finite() && raw.max_depth > 0.0) {
            return Err(format!(
                "metadata `max_depth`: expected a positive number, got {}",
                raw.max_depth
            ));
        }
        let members = raw.members.unwrap_or(1);
        if members == 0 || members > 1024 {
            return Err(format!(
                "metadata `members`: expected 1..=1024, got {members}"
            ));
        }
        Ok(Self {
            height: h,
            width: w,
            mean,
            std,
            dropout: DropoutSettings {
                variant: raw.dropout.variant,
                sites,
                p: p as f32,
                mode,
            },
            depth,
            scale,
            max_depth_m: raw.max_depth as f32,
            members,
        })
    }
}

fn parse_depth(s: &str) -> Result<DepthActivation, String> {
    match s {
        "identity" => return Ok(DepthActivation::Identity),
        "softplus" => return Ok(DepthActivation::Softplus),
        "exp" => return Ok(DepthActivation::Exp),
        _ => {}
    }
    let bad = || {
        format!("metadata `heads.depth`: expected `identity`, `softplus`, `exp` or `sigmoid_range(lo,hi)`, got `{s}`")
    };
    let inner = s
        .strip_prefix("sigmoid_range(")
        .and_then(|r| r.strip_suffix(')'))
        .ok_or_else(bad)?;
    let (lo, hi) = inner.split_once(',').ok_or_else(bad)?;
    let lo: f32 = lo.trim().parse().map_err(|_| bad())?;
    let hi: f32 = hi.trim().parse().map_err(|_| bad())?;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(bad());
    }
    Ok(DepthActivation::SigmoidRange { lo, hi })
}
