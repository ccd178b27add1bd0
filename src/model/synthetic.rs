//! Models with synthetic weights, for benchmarks at any width and size (`bayesdepth bench`
//! without `--model`). Deterministic by seed; weights uniform with fan-in scaling, so
//! activations keep their magnitude through the network (no overflow, no denormals).

use std::path::PathBuf;

use crate::kernels::head::{DepthActivation, ScaleActivation};
use crate::model::{
    conv_layout, ConvTensor, DropoutSettings, Model, ModelMeta, NetWeights, Widths,
};

impl Model {
    /// A model of widths `widths` at `height` x `width` with synthetic weights.
    pub fn synthetic(
        widths: Widths,
        height: u32,
        width: u32,
        dropout: DropoutSettings,
        seed: u64,
    ) -> Model {
        let mut state = seed ^ 0x9E37_79B9_7F4A_7C15;
        let mut next = move || {
            // SplitMix64 -> uniform in [-1, 1)
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        };
        let convs = conv_layout(&widths)
            .into_iter()
            .map(|(name, c_out, c_in, k)| {
                let bound = (3.0 / (c_in * k * k) as f32).sqrt();
                let weight = (0..c_out * c_in * k * k).map(|_| next() * bound).collect();
                let bias = (0..c_out).map(|_| next() * 0.1).collect();
                (
                    name,
                    ConvTensor {
                        c_out,
                        c_in,
                        k,
                        weight,
                        bias,
                    },
                )
            })
            .collect();
        Model {
            path: PathBuf::from(format!("synthetic(seed {seed})")),
            meta: ModelMeta {
                height,
                width,
                mean: [0.45; 3],
                std: [0.225; 3],
                dropout,
                depth: DepthActivation::Softplus,
                scale: ScaleActivation::Exp,
                max_depth_m: 10.0,
                members: 1,
            },
            widths,
            members: vec![NetWeights { convs }],
            file_bytes: 0,
            stored_dtype: super::StoredDtype::F32,
        }
    }
}
