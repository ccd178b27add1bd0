//! Weight files (docs/specification.md section 6, docs/weights_format.md): loading, validation against the
//! architecture, and the network description the graph is planned from. Pure CPU code: it
//! never touches the GPU.

mod load;
mod meta;
mod synthetic;

pub use load::{conv_layout, Model, NetWeights, StoredDtype};
#[cfg(feature = "demo-model")]
pub use load::{DEMO_MODEL, DEMO_MODEL_NAME};
pub use meta::{DropoutSettings, ModelMeta};

use crate::kernels::conv2d::DropoutMode;

#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use crate::arch::{site_name, variant_sites, SITE_COUNT};

/// Channel widths, read from the weight shapes: encoder E0..E4, decoder D0..D4.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct Widths {
    pub enc: [u32; 5],
    pub dec: [u32; 5],
}

impl Widths {
    /// Encoder widths E0..E4 and decoder widths D0..D4.
    pub const fn new(enc: [u32; 5], dec: [u32; 5]) -> Self {
        Self { enc, dec }
    }

    /// The paper's network: ResNet18 encoder 64-512, decoder 16-256.
    pub const PAPER: Widths = Widths {
        enc: [64, 64, 128, 256, 512],
        dec: [16, 32, 64, 128, 256],
    };
    /// The shipped demo models' widths (models/demo_cenc.md).
    pub const DEMO: Widths = Widths {
        enc: [16, 16, 32, 64, 96],
        dec: [8, 16, 32, 48, 96],
    };
}

/// One conv's weights: OIHW weight and bias, f32.
#[derive(Clone, Debug)]
pub struct ConvTensor {
    pub c_out: u32,
    pub c_in: u32,
    pub k: u32,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl ConvTensor {
    pub fn param_count(&self) -> usize {
        self.weight.len() + self.bias.len()
    }
}

/// Parses a dropout mode name.
pub fn parse_mode(s: &str) -> Option<DropoutMode> {
    match s {
        "element" => Some(DropoutMode::Element),
        "channel" => Some(DropoutMode::Channel),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn site_names_follow_design_numbering() {
        assert_eq!(site_name(0).unwrap(), "enc.conv1");
        assert_eq!(site_name(1).unwrap(), "enc.layer1.0.conv1");
        assert_eq!(site_name(2).unwrap(), "enc.layer1.0.conv2");
        assert_eq!(site_name(3).unwrap(), "enc.layer1.1.conv1");
        assert_eq!(site_name(16).unwrap(), "enc.layer4.1.conv2");
        assert_eq!(site_name(17).unwrap(), "dec.upconv4");
        assert_eq!(site_name(18).unwrap(), "dec.iconv4");
        assert_eq!(site_name(26).unwrap(), "dec.iconv0");
        assert!(site_name(27).is_none());
        assert_eq!(variant_sites("FDec").unwrap(), vec![17, 18]);
    }
}
