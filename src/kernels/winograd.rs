//! Winograd convolutions F(MxM, 3x3) for the 3x3 stride-1 convs (Lavin and Gray, "Fast
//! Algorithms for Convolutional Neural Networks", 2016): an output tile of M x M pixels is
//!
//!   Y = A^T [ sum_ci (G g G^T) (.) (B^T d B) ] A
//!
//! with g a 3x3 filter and d the (M + 2) x (M + 2) input patch. Three kernels run it:
//! - `winograd_input.wgsl` computes V = B^T d B for every tile and input channel, reading
//!   through the conv's upsample, skip and padding exactly as conv2d.wgsl;
//! - the direct conv kernel as a 1x1 conv (its GEMM) sums U[p] V[p] over input channels, one
//!   weight set U[p] per transformed tap p (the filters, transformed once at load time,
//!   [`filter`]), over an image of the batch's tile grids one under the other, so that each
//!   weight it loads serves every sample;
//! - `winograd_output.wgsl` computes A^T (.) A with the bias and the fused epilogue (residual,
//!   activation, dropout: the Philox decisions of the direct conv, which act on outputs).
//!
//! The transforms' coefficients live here once ([`Transforms`]); the shaders' 1-D transforms
//! are generated from them, and the filter transform uses them too.

use crate::gpu::{GpuContext, StorageBuffer, TexelTexture, Winograd, ACTIVATION_TEXTURE_WIDTH};
use crate::kernels::template::{fill, flag, u, PHILOX_WGSL};
use crate::kernels::PASS_INFO_WGSL;
use crate::{Error, Result};

/// The three matrices of one tile size, rows of coefficients.
#[derive(Clone, Debug, PartialEq)]
pub struct Transforms {
    /// Output tile M.
    pub m: u32,
    /// B^T: N x N (N = M + 2), the input transform.
    pub bt: Vec<Vec<f64>>,
    /// G: N x 3, the filter transform.
    pub g: Vec<Vec<f64>>,
    /// A^T: M x N, the output transform.
    pub at: Vec<Vec<f64>>,
}

impl Transforms {
    /// Lavin and Gray's matrices for F(2x2, 3x3) (interpolation points 0, 1, -1) and
    /// F(4x4, 3x3) (0, 1, -1, 2, -2).
    pub fn of(tile: Winograd) -> Option<Self> {
        let rows = |r: &[&[f64]]| r.iter().map(|row| row.to_vec()).collect::<Vec<_>>();
        match tile {
            // Auto is resolved per layer before (Conv2dSpec::winograd).
            Winograd::Off | Winograd::Auto(_) => None,
            Winograd::F2 => Some(Self {
                m: 2,
                bt: rows(&[
                    &[1.0, 0.0, -1.0, 0.0],
                    &[0.0, 1.0, 1.0, 0.0],
                    &[0.0, -1.0, 1.0, 0.0],
                    &[0.0, 1.0, 0.0, -1.0],
                ]),
                g: rows(&[
                    &[1.0, 0.0, 0.0],
                    &[0.5, 0.5, 0.5],
                    &[0.5, -0.5, 0.5],
                    &[0.0, 0.0, 1.0],
                ]),
                at: rows(&[&[1.0, 1.0, 1.0, 0.0], &[0.0, 1.0, -1.0, -1.0]]),
            }),
            Winograd::F4 => Some(Self {
                m: 4,
                bt: rows(&[
                    &[4.0, 0.0, -5.0, 0.0, 1.0, 0.0],
                    &[0.0, -4.0, -4.0, 1.0, 1.0, 0.0],
                    &[0.0, 4.0, -4.0, -1.0, 1.0, 0.0],
                    &[0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
                    &[0.0, 2.0, -1.0, -2.0, 1.0, 0.0],
                    &[0.0, 4.0, 0.0, -5.0, 0.0, 1.0],
                ]),
                g: rows(&[
                    &[1.0 / 4.0, 0.0, 0.0],
                    &[-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
                    &[-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
                    &[1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
                    &[1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
                    &[0.0, 0.0, 1.0],
                ]),
                at: rows(&[
                    &[1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
                    &[0.0, 1.0, -1.0, 2.0, -2.0, 0.0],
                    &[0.0, 1.0, 1.0, 4.0, 4.0, 0.0],
                    &[0.0, 1.0, -1.0, 8.0, -8.0, 1.0],
                ]),
            }),
        }
    }

    /// Input tile N = M + 2.
    pub fn n(&self) -> u32 {
        self.m + 2
    }

    /// Transformed taps per filter, N^2.
    pub fn taps(&self) -> u32 {
        self.n() * self.n()
    }

    /// One 3x3 filter (row-major) transformed: U = G g G^T, N^2 values row-major (tap
    /// p = xi N + nu), in f64 and rounded once.
    pub fn filter(&self, g3: &[f32]) -> Vec<f32> {
        let n = self.n() as usize;
        // G g: N x 3.
        let gg: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                std::array::from_fn(|c| {
                    (0..3).map(|r| self.g[i][r] * f64::from(g3[r * 3 + c])).sum()
                })
            })
            .collect();
        let mut out = Vec::with_capacity(n * n);
        for row in &gg {
            for j in 0..n {
                out.push((0..3).map(|c| row[c] * self.g[j][c]).sum::<f64>() as f32);
            }
        }
        out
    }

    /// The WGSL of the 1-D transforms: `in_tf` (B^T on N f32s) and `out_tf` (A^T on N vec4s,
    /// to M), one expression per output with the zero coefficients left out.
    fn wgsl(&self) -> String {
        let n = self.n();
        format!(
            "{}\n{}",
            one_d("in_tf", &self.bt, n, "f32"),
            one_d("out_tf", &self.at, n, "vec4<f32>")
        )
    }
}

/// `fn name(d: array<ty, n>) -> array<ty, rows>`: the product of `matrix` with `d`.
fn one_d(name: &str, matrix: &[Vec<f64>], n: u32, ty: &str) -> String {
    let mut body = String::new();
    for (i, row) in matrix.iter().enumerate() {
        let mut terms = String::new();
        for (j, &c) in row.iter().enumerate() {
            if c == 0.0 {
                continue;
            }
            let sign = if c < 0.0 { "-" } else { "+" };
            let term = if c.abs() == 1.0 {
                format!("d[{j}]")
            } else {
                format!("{:?} * d[{j}]", c.abs())
            };
            if terms.is_empty() && sign == "+" {
                terms = term;
            } else if terms.is_empty() {
                terms = format!("-{term}");
            } else {
                terms = format!("{terms} {sign} {term}");
            }
        }
        if terms.is_empty() {
            terms = format!("{ty}(0.0)");
        }
        body.push_str(&format!("    t[{i}] = {terms};\n"));
    }
    format!(
        "fn {name}(d: array<{ty}, {n}>) -> array<{ty}, {rows}> {{\n    var t: array<{ty}, {rows}>;\n{body}    return t;\n}}\n",
        rows = matrix.len()
    )
}

/// The tiles of a layer's output of `h x w` pixels: (rows, columns padded to a multiple of
/// 4, one invocation's group).
pub fn tiles(m: u32, h: u32, w: u32) -> (u32, u32) {
    (h.div_ceil(m), w.div_ceil(m).next_multiple_of(4))
}

/// Where a Winograd conv's scratch lives: whether its transforms read the conv's input and
/// its GEMM's sums through textures, the sums being textures (`sums`), and whether the
/// transformed input is a texture (`input`: only where `sums`, unless the device keeps it in
/// a storage buffer, [`ConvGeometry::winograd_input`](crate::gpu::ConvGeometry)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ScratchTextures {
    pub input: bool,
    pub sums: bool,
}

impl ScratchTextures {
    /// Either scratch's in textures (the network's shared scratch for every conv's).
    pub fn or(self, other: ScratchTextures) -> ScratchTextures {
        ScratchTextures {
            input: self.input || other.input,
            sums: self.sums || other.sums,
        }
    }
}

/// Vec4s of padding after each tap's block of the transformed input (every sample's), so that
/// the blocks' starts are not a multiple of 4 KiB apart: an invocation of the input transform
/// stores one vec4 into each of NN blocks, a block of 64 channels of 48 vec4s (one sample) is
/// 48 KiB, and without the pad every one of layer 1's 36 stores fell in one set of the L1
/// cache. 17 (272 bytes, the blocks 4.25 cache lines apart) measured faster than one line
/// (4) or 1: layer 1's input transforms 4.9-5.0 -> 3.6-3.7 ms a batch of 4 on Mesa 22.3,
/// layer 2's 20-37% faster, dec.iconv2's 9.3 -> 7.8 (against 4.0-5.1 with 4, 4.1-4.3 with 1;
/// docs/perf/amd-epyc-zen3/winograd_input_stores.txt).
pub(crate) const BLOCK_PAD: u32 = 17;

/// Floats of one tap's block of a transformed input of `floats` floats a tap (the batch's):
/// the GEMM's stride between its samples (its taps).
pub(crate) fn block_floats(floats: usize) -> usize {
    floats + 4 * BLOCK_PAD as usize
}

/// The input transform's source for a conv with `upsample`, `reflect` and a `skip` input,
/// reading its inputs from textures where `textures.sums` and writing a texture where
/// `textures.input`.
pub(crate) fn input_source(
    t: &Transforms,
    upsample: bool,
    reflect: bool,
    skip: bool,
    textures: ScratchTextures,
) -> Result<String> {
    let m = t.m;
    // Vec4s per row: entries up to 4 + (4M >> up) from the first loaded column.
    let span = |up: bool| (4 + ((4 * m) >> u32::from(up))) / 4 + 1;
    fill(
        "winograd_input.wgsl",
        include_str!("../../shaders/winograd_input.wgsl"),
        &[
            ("philox", PHILOX_WGSL.to_string()),
            ("pass_info", PASS_INFO_WGSL.to_string()),
            ("conv_common", super::conv2d::CONV_COMMON_WGSL.to_string()),
            ("transforms", t.wgsl()),
            ("m", u(m)),
            ("n", u(t.n())),
            ("row", u(4 * m + 2)),
            ("span0", u(span(upsample))),
            ("span1", u(span(false))),
            ("upsample", flag(upsample)),
            ("reflect", flag(reflect)),
            ("skip", flag(skip)),
            ("atex", flag(textures.sums)),
            ("atex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
            ("block_pad", u(BLOCK_PAD)),
            ("vtex", flag(textures.input)),
            ("vtex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
        ],
    )
}

/// The output transform's source, with the Philox code where the conv drops out and its
/// activation `act` compiled in, reading the sums from a texture where `textures` and the
/// residual from one where `residual_texture`.
pub(crate) fn output_source(
    t: &Transforms,
    act: super::conv2d::Activation,
    dropout: bool,
    textures: bool,
    residual_texture: bool,
) -> Result<String> {
    fill(
        "winograd_output.wgsl",
        include_str!("../../shaders/winograd_output.wgsl"),
        &[
            ("philox", PHILOX_WGSL.to_string()),
            ("pass_info", PASS_INFO_WGSL.to_string()),
            ("conv_common", super::conv2d::CONV_COMMON_WGSL.to_string()),
            ("transforms", t.wgsl()),
            ("m", u(t.m)),
            ("n", u(t.n())),
            ("dropout", flag(dropout)),
            ("act", u(act.code())),
            ("stex", flag(textures)),
            ("stex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
            ("rtex", flag(residual_texture)),
        ],
    )
}

/// Where a Winograd conv's transformed input or sums go: storage buffers, or textures the
/// next kernel reads where the device reads through textures.
pub(crate) enum Transformed {
    Buffer(StorageBuffer),
    Texture(TexelTexture),
}

impl Transformed {
    fn new(ctx: &GpuContext, label: &str, floats: usize, texture: bool) -> Result<Self> {
        Ok(if texture {
            Transformed::Texture(ctx.storage_texture(label, (floats as u64).div_ceil(4))?)
        } else {
            Transformed::Buffer(ctx.storage_zeroed(label, floats)?)
        })
    }

    /// Floats it holds, and whether it is a texture.
    fn room(&self) -> (u64, bool) {
        match self {
            Transformed::Buffer(b) => (b.len as u64, false),
            Transformed::Texture(t) => (t.texels * 4, true),
        }
    }

    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        match self {
            Transformed::Buffer(b) => b.buffer.as_entire_binding(),
            Transformed::Texture(t) => wgpu::BindingResource::TextureView(&t.view),
        }
    }

    fn len_bytes(&self) -> u64 {
        match self {
            Transformed::Buffer(b) => b.len as u64 * 4,
            Transformed::Texture(t) => t.texels * t.texel_bytes,
        }
    }
}

/// The buffers between a Winograd conv's three kernels: the transformed input V and the GEMM's
/// sums. One pair serves every Winograd conv of a network (they run one after another), each
/// as large as the largest conv's.
pub struct WinogradScratch {
    pub(crate) input: Transformed,
    pub(crate) sums: Transformed,
}

impl WinogradScratch {
    /// Scratch for transformed inputs of up to `input_floats` and sums of up to `sum_floats`
    /// f32 values, each in a texture where `textures` says.
    pub fn new(ctx: &GpuContext, input_floats: usize, sum_floats: usize, textures: ScratchTextures) -> Result<Self> {
        Ok(Self {
            input: Transformed::new(ctx, "winograd transformed input", input_floats, textures.input)?,
            sums: Transformed::new(ctx, "winograd sums", sum_floats, textures.sums)?,
        })
    }

    /// Refuses a conv whose transformed input or sums (`input_floats`, `sum_floats`, in
    /// textures where `textures` says) do not fit (the network sizes one scratch for its
    /// largest Winograd conv).
    pub(crate) fn check(
        &self,
        label: &str,
        input_floats: usize,
        sum_floats: usize,
        textures: ScratchTextures,
    ) -> Result<()> {
        let (v_room, v_tex) = self.input.room();
        let (s_room, s_tex) = self.sums.room();
        let have = ScratchTextures {
            input: v_tex,
            sums: s_tex,
        };
        if v_room < input_floats as u64 || s_room < sum_floats as u64 || have != textures {
            return Err(Error::internal(
                format!("`{label}`"),
                format!(
                    "its Winograd scratch ({input_floats} + {sum_floats} floats, {textures:?}) does not fit the network's ({v_room} + {s_room}, {have:?})"
                ),
            ));
        }
        Ok(())
    }

    /// Bytes of the two.
    pub fn len_bytes(&self) -> u64 {
        self.input.len_bytes() + self.sums.len_bytes()
    }
}

/// Refuses a tile size that is not one.
pub(crate) fn transforms(tile: Winograd) -> Result<Transforms> {
    Transforms::of(tile).ok_or_else(|| Error::internal("winograd", "no transforms for `Off`"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// F(M, 3) in one dimension against the direct correlation, for every tile size: the
    /// matrices are the algorithm (a wrong coefficient fails here before any GPU test).
    #[test]
    fn transforms_compute_the_correlation() {
        for tile in [Winograd::F2, Winograd::F4] {
            let t = Transforms::of(tile).unwrap();
            let (m, n) = (t.m as usize, t.n() as usize);
            let d: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() + 0.1).collect();
            let g = [0.3, -1.1, 0.7];
            let u: Vec<f64> = (0..n).map(|i| (0..3).map(|k| t.g[i][k] * g[k]).sum()).collect();
            let v: Vec<f64> = (0..n).map(|i| (0..n).map(|j| t.bt[i][j] * d[j]).sum()).collect();
            for y in 0..m {
                let got: f64 = (0..n).map(|i| t.at[y][i] * u[i] * v[i]).sum();
                let want: f64 = (0..3).map(|k| g[k] * d[y + k]).sum();
                assert!((got - want).abs() < 1e-12, "{tile:?} output {y}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn generated_transforms_leave_out_zeros() {
        let t = Transforms::of(Winograd::F2).unwrap();
        let src = t.wgsl();
        assert!(src.contains("t[0] = d[0] - d[2];"), "{src}");
        assert!(src.contains("t[3] = d[1] - d[3];"), "{src}");
        let t4 = Transforms::of(Winograd::F4).unwrap();
        assert!(t4.wgsl().contains("t[0] = 4.0 * d[0] - 5.0 * d[2] + d[4];"), "{}", t4.wgsl());
    }
}
