//! The resnet18-unet written down once (docs/specification.md sections 2 and 3): every conv layer with its
//! weight name, shape, stride, padding, activation, how it reads its inputs and its dropout
//! site. The weight loader checks files against [`Network::convs`], the plan wires the same
//! layers into a pass, and the site names and variants are read off it; a test holds
//! weights_tools/model.py to the same site list and variants.

use crate::kernels::conv2d::{Activation, Conv2dSpec, Padding};
use crate::model::Widths;

/// One conv layer of the network.
#[derive(Clone, Debug, PartialEq)]
pub struct Conv {
    /// The weight name (`enc.layer1.0.conv1`; tensors `NAME.weight` and `NAME.bias`).
    pub name: String,
    pub c_out: u32,
    /// Input channels of the weight: the main input's plus a concatenated skip's.
    pub c_in: u32,
    /// Channels of the skip concatenated after the main input (decoder iconv 1..4), else 0.
    pub c_skip: u32,
    pub k: u32,
    pub stride: u32,
    pub padding: Padding,
    pub act: Activation,
    /// Adds the block's shortcut before the activation (a BasicBlock's second conv).
    pub residual: bool,
    /// Reads the main input upsampled 2x, nearest (decoder iconv).
    pub upsample: bool,
    /// The dropout site on its output (docs/specification.md section 3), if any.
    pub site: Option<u32>,
}

impl Conv {
    fn new(name: String, c_out: u32, c_in: u32, k: u32, stride: u32) -> Self {
        Self {
            name,
            c_out,
            c_in,
            c_skip: 0,
            k,
            stride,
            padding: Padding::Zero,
            act: Activation::Relu,
            residual: false,
            upsample: false,
            site: None,
        }
    }

    /// The kernel's spec for an input of `h` x `w` (for an upsampling conv: the size after
    /// the upsample), dropout not yet decided.
    pub fn spec(&self, h: u32, w: u32) -> Conv2dSpec {
        Conv2dSpec {
            padding: self.padding,
            act: self.act,
            residual: self.residual,
            upsample: self.upsample,
            c_b: self.c_skip,
            ..Conv2dSpec::plain(
                self.k,
                self.stride,
                self.k / 2,
                self.c_in - self.c_skip,
                self.c_out,
                h,
                w,
            )
        }
    }
}

/// A BasicBlock: conv1, the optional 1x1 shortcut, conv2 (residual).
#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    pub conv1: Conv,
    pub downsample: Option<Conv>,
    pub conv2: Conv,
}

/// Decoder stage `i` (4 down to 0): upconv, then iconv over upsample(x) ++ skip f_{i-1}.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage {
    pub i: usize,
    pub upconv: Conv,
    pub iconv: Conv,
}

/// The whole network at widths `w`.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    /// 7x7 stride-2 conv, relu; the 3x3 stride-2 maxpool follows it.
    pub stem: Conv,
    /// layer1..layer4, two blocks each.
    pub layers: Vec<[Block; 2]>,
    /// Stages i = 4, 3, 2, 1, 0 in that order.
    pub decoder: Vec<Stage>,
    /// The full-resolution head: 2 channels (depth, log scale), reflection padding.
    pub head: Conv,
}

/// Number of dropout sites (docs/specification.md section 3).
pub const SITE_COUNT: u32 = 27;

/// The named variants of docs/specification.md section 3.
pub const VARIANTS: [&str; 8] = [
    "none", "CEnc", "FEnc", "LEnc", "CDec", "FDec", "LDec", "CEncCDec",
];

impl Network {
    pub fn new(w: &Widths) -> Self {
        let (e, d) = (w.enc, w.dec);
        let mut site = 0u32;
        let mut next_site = || {
            site += 1;
            Some(site - 1)
        };
        let stem = Conv {
            site: next_site(),
            ..Conv::new("enc.conv1".into(), e[0], 3, 7, 2)
        };
        let layers = (1..=4usize)
            .map(|l| {
                let mut block = |b: usize| {
                    let stride = if l > 1 && b == 0 { 2 } else { 1 };
                    let c_in = if b == 0 { e[l - 1] } else { e[l] };
                    let p = format!("enc.layer{l}.{b}");
                    let conv1 = Conv {
                        site: next_site(),
                        ..Conv::new(format!("{p}.conv1"), e[l], c_in, 3, stride)
                    };
                    let conv2 = Conv {
                        residual: true,
                        site: next_site(),
                        ..Conv::new(format!("{p}.conv2"), e[l], e[l], 3, 1)
                    };
                    let downsample = (b == 0 && (l > 1 || e[0] != e[1])).then(|| Conv {
                        act: Activation::None,
                        ..Conv::new(format!("{p}.downsample"), e[l], c_in, 1, stride)
                    });
                    Block {
                        conv1,
                        downsample,
                        conv2,
                    }
                };
                let first = block(0);
                [first, block(1)]
            })
            .collect();
        let decoder_conv = |name: String, c_out, c_in| Conv {
            padding: Padding::Reflect,
            act: Activation::Elu,
            ..Conv::new(name, c_out, c_in, 3, 1)
        };
        let decoder = (0..5usize)
            .rev()
            .map(|i| {
                let c_up = if i == 4 { e[4] } else { d[i + 1] };
                let c_skip = if i > 0 { e[i - 1] } else { 0 };
                let upconv = Conv {
                    site: next_site(),
                    ..decoder_conv(format!("dec.upconv{i}"), d[i], c_up)
                };
                let iconv = Conv {
                    c_skip,
                    upsample: true,
                    site: next_site(),
                    ..decoder_conv(format!("dec.iconv{i}"), d[i], d[i] + c_skip)
                };
                Stage { i, upconv, iconv }
            })
            .collect();
        let head = Conv {
            padding: Padding::Reflect,
            act: Activation::None,
            ..Conv::new("dec.head0".into(), 2, d[0], 3, 1)
        };
        Self {
            stem,
            layers,
            decoder,
            head,
        }
    }

    /// Every conv in weight-file order: the stem, per block conv1, conv2 and the shortcut,
    /// per decoder stage upconv and iconv, the head.
    pub fn convs(&self) -> Vec<&Conv> {
        let mut out = vec![&self.stem];
        for block in self.layers.iter().flatten() {
            out.push(&block.conv1);
            out.push(&block.conv2);
            out.extend(block.downsample.as_ref());
        }
        for stage in &self.decoder {
            out.push(&stage.upconv);
            out.push(&stage.iconv);
        }
        out.push(&self.head);
        out
    }

    /// The convs that carry a dropout site, in site order.
    pub fn sites(&self) -> Vec<&Conv> {
        let mut out: Vec<&Conv> = self.convs().into_iter().filter(|c| c.site.is_some()).collect();
        out.sort_by_key(|c| c.site);
        out
    }
}

/// The site names in id order, read once off the network (they do not depend on widths).
fn site_names() -> &'static [String] {
    static NAMES: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    NAMES.get_or_init(|| {
        Network::new(&Widths::PAPER)
            .sites()
            .iter()
            .map(|c| c.name.clone())
            .collect()
    })
}

/// The name of site `id` (docs/specification.md section 3), e.g. 1 -> `enc.layer1.0.conv1`.
#[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
pub fn site_name(id: u32) -> Option<String> {
    site_names().get(id as usize).cloned()
}

/// The sites of a named variant (docs/specification.md section 3), or None for an unknown name.
pub fn variant_sites(variant: &str) -> Option<Vec<u32>> {
    let ids = |prefix: &str| -> Vec<u32> {
        (0..)
            .zip(site_names())
            .filter(|(_, name)| name.starts_with(prefix))
            .map(|(id, _)| id)
            .collect()
    };
    let (enc, dec) = (ids("enc."), ids("dec."));
    Some(match variant {
        "none" => vec![],
        "CEnc" => enc,
        "FEnc" => enc[..1].to_vec(),
        "LEnc" => enc[enc.len() - 1..].to_vec(),
        "CDec" => dec,
        // The first decoder stage: upconv4 and iconv4.
        "FDec" => dec[..2].to_vec(),
        "LDec" => dec[dec.len() - 1..].to_vec(),
        "CEncCDec" => [enc, dec].concat(),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_site_once_in_order() {
        let net = Network::new(&Widths::PAPER);
        let ids: Vec<u32> = net.sites().iter().filter_map(|c| c.site).collect();
        assert_eq!(ids, (0..SITE_COUNT).collect::<Vec<_>>());
    }
}
