//! `conv2d`: a convolution with bias, residual add, activation and dropout fused, reading its
//! input through an optional nearest 2x upsample and an optional channel concatenation (see
//! `shaders/conv2d.wgsl` for the work split).

use crate::gpu::{
    ConvGeometry, ConvPath, ConvReads, GpuContext, StorageBuffer, TexelTexture, WeightPrecision,
    Winograd, WinogradAuto, ACTIVATION_TEXTURE_WIDTH,
};
use crate::kernels::winograd::{self, ScratchTextures, WinogradScratch};
use crate::kernels::philox::{drop_threshold, keep_scale};
use crate::kernels::template::{fill, flag, u, PHILOX_WGSL};

/// shaders/common/conv.wgsl: the parameters, padding fold and fused epilogue both conv
/// kernels share.
pub(crate) const CONV_COMMON_WGSL: &str = include_str!("../../shaders/common/conv.wgsl");
use crate::kernels::{check_len, elements, PASS_INFO_WGSL};
use crate::{Error, Result};

/// The activation applied after the bias (and residual).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Activation {
    None,
    Relu,
    Elu,
}

impl Activation {
    /// Its code in the shaders (`params.act`, STORED_ACT, the output transform's ACT).
    pub(crate) fn code(self) -> u32 {
        match self {
            Activation::None => 0,
            Activation::Relu => 1,
            Activation::Elu => 2,
        }
    }
}

/// How the input is padded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Padding {
    Zero,
    Reflect,
}

/// Which elements share a dropout decision: each element (`F.dropout`) or each channel
/// (`F.dropout2d`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DropoutMode {
    Element,
    Channel,
}

/// Dropout on a conv's output: site id (docs/specification.md section 3), probability and mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dropout {
    pub site: u32,
    pub p: f32,
    pub mode: DropoutMode,
}

/// Everything that fixes one conv layer's shapes and fused operations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conv2dSpec {
    /// Kernel size (1, 3 or 7).
    pub k: u32,
    /// Stride (1 or 2).
    pub stride: u32,
    /// Padding on every side.
    pub pad: u32,
    pub padding: Padding,
    pub act: Activation,
    /// Add a residual tensor of the output's shape before the activation.
    pub residual: bool,
    pub dropout: Option<Dropout>,
    /// Read `src_a` through a nearest 2x upsample.
    pub upsample: bool,
    /// Channels taken from `src_a`.
    pub c_a: u32,
    /// Channels taken from `src_b` (concatenated after those of `src_a`); 0 for none.
    pub c_b: u32,
    pub c_out: u32,
    /// Height and width of the conv's input (after the upsample).
    pub h_in: u32,
    pub w_in: u32,
}

impl Conv2dSpec {
    /// A plain conv: no upsample, no concat, no residual, no dropout.
    pub fn plain(
        k: u32,
        stride: u32,
        pad: u32,
        c_in: u32,
        c_out: u32,
        h_in: u32,
        w_in: u32,
    ) -> Self {
        Self {
            k,
            stride,
            pad,
            padding: Padding::Zero,
            act: Activation::None,
            residual: false,
            dropout: None,
            upsample: false,
            c_a: c_in,
            c_b: 0,
            c_out,
            h_in,
            w_in,
        }
    }

    pub fn c_in(&self) -> u32 {
        self.c_a + self.c_b
    }

    /// Stored height and width of `src_a`.
    pub fn a_size(&self) -> (u32, u32) {
        if self.upsample {
            (self.h_in / 2, self.w_in / 2)
        } else {
            (self.h_in, self.w_in)
        }
    }

    pub fn out_size(&self) -> (u32, u32) {
        let o = |n: u32| (n + 2 * self.pad - self.k) / self.stride + 1;
        (o(self.h_in), o(self.w_in))
    }

    pub fn out_len(&self) -> usize {
        let (h, w) = self.out_size();
        self.c_out as usize * h as usize * w as usize
    }

    /// Multiply-adds of one application, times two.
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub fn flops(&self) -> u64 {
        2 * self.out_len() as u64 * u64::from(self.c_in()) * u64::from(self.k * self.k)
    }

    /// Refuses shapes the kernel cannot compute.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Err(Error::invalid("conv2d spec", reason));
        if ![1, 3, 7].contains(&self.k) {
            return bad(format!("kernel size must be 1, 3 or 7, got {}", self.k));
        }
        if ![1, 2].contains(&self.stride) {
            return bad(format!("stride must be 1 or 2, got {}", self.stride));
        }
        if self.c_a == 0 || self.c_out == 0 || self.h_in == 0 || self.w_in == 0 {
            return bad(format!("empty tensor: {self:?}"));
        }
        if self.h_in + 2 * self.pad < self.k || self.w_in + 2 * self.pad < self.k {
            return bad(format!(
                "input {}x{} is smaller than the kernel {}",
                self.h_in, self.w_in, self.k
            ));
        }
        if self.padding == Padding::Reflect && (self.pad >= self.h_in || self.pad >= self.w_in) {
            return bad(format!(
                "reflection padding {} needs an input larger than {}x{}",
                self.pad, self.h_in, self.w_in
            ));
        }
        if self.upsample && (!self.h_in.is_multiple_of(2) || !self.w_in.is_multiple_of(2)) {
            return bad(format!(
                "upsampled size {}x{} must be even",
                self.h_in, self.w_in
            ));
        }
        if let Some(d) = self.dropout {
            drop_threshold(d.p)?;
        }
        Ok(())
    }

    /// Output pixels a lane computes on `geometry` (tile x rows, which share every weight
    /// load): [`ConvGeometry::pixels`]; half of them for the 7x7 stem (compile time), twice
    /// as many for layers of 2 channels per lane, so that their lanes hold as many
    /// accumulators as those of 4, and at least a row of 32 for a Winograd GEMM (the only
    /// 1x1 stride-1 conv) whose rows are 32 tiles wide: on Mesa 25, whose other convs take
    /// 16 for its compile time, those GEMMs ran 14-17% faster so
    /// (docs/perf/amd-epyc-zen3/winograd_gemm_shapes.txt). A 3x3 conv of one channel a lane
    /// (16 output channels on 16 lanes, 8 on 8) takes the geometry's
    /// [`ConvGeometry::one_channel_pixels`] times as many (4 on lavapipe of Mesa 22).
    fn pixels(&self, geometry: ConvGeometry) -> u32 {
        match (self.k, lane_channels(self.c_out, geometry.lanes)) {
            (7, _) => geometry.pixels / 2,
            (_, 2) => geometry.pixels * 2,
            (3, 1) => geometry.pixels * geometry.one_channel_pixels,
            (1, _) if self.stride == 1 && self.out_size().1 >= 32 => geometry.pixels.max(32),
            _ => geometry.pixels,
        }
    }

    /// Output pixels per invocation and row: the widest tile that the output row fills, up to
    /// 32 (every weight a lane loads serves `tile x rows` pixels), 16 for the 7x7 stem,
    /// whose 49 unrolled taps would otherwise double its compile time, the whole row for a
    /// Winograd GEMM's row of fewer than 32 tiles (the only 1x1 stride-1 conv; its rows are
    /// whole vec4s: a 3 x 4 grid is one row of 12, not 16 with 4 computed for nothing), and
    /// at most the layer's [`Conv2dSpec::pixels`].
    fn tile(&self, geometry: ConvGeometry) -> u32 {
        let (_, w_out) = self.out_size();
        let widest = match w_out {
            w if w >= 32 && self.k < 7 => 32,
            w if self.k == 1 && self.stride == 1 && w.is_multiple_of(4) => w,
            w if w >= 16 => 16,
            w if w >= 8 => 8,
            _ => 4,
        };
        widest.min(self.pixels(geometry)).max(4)
    }

    /// Input channels a trip of the direct kernel's channel loop: a 1x1 conv takes 4 (or 2)
    /// where they divide both parts' channels, so that each accumulator gets that many
    /// multiply-adds per load and store (as a 3x3 conv's taps; a Winograd GEMM is a 1x1
    /// conv); 1 for larger kernels.
    fn channel_step(&self) -> u32 {
        if self.k != 1 {
            return 1;
        }
        [4, 2]
            .into_iter()
            .find(|s| self.c_a.is_multiple_of(*s) && self.c_b.is_multiple_of(*s))
            .unwrap_or(1)
    }

    /// Whether the direct kernel's stores apply the activation, which is then a constant of
    /// the pipeline: where it is the layer's whole epilogue (no dropout, no residual), so that
    /// the epilogue loop, which loads every output back, is compiled out.
    fn store_act(&self) -> bool {
        self.dropout.is_none() && !self.residual
    }

    /// Input columns between two entries of a loaded row: a 1x1 conv reads only the columns
    /// its pixels use (every STRIDE-th), the others every column of the tile's span.
    fn col_step(&self) -> u32 {
        if self.k == 1 {
            self.stride
        } else {
            1
        }
    }

    /// Entries of one loaded input row: the tile's span, or its pixels' columns alone (1x1).
    fn row_len(&self, geometry: ConvGeometry) -> u32 {
        let tile = self.tile(geometry);
        if self.k == 1 {
            tile
        } else {
            (tile - 1) * self.stride + self.k
        }
    }

    /// Lanes that share the loads of an input row on the direct paths: a subgroup, or each
    /// lane alone.
    fn loaders(geometry: ConvGeometry) -> u32 {
        if geometry.path == ConvPath::Subgroup {
            geometry.lanes
        } else {
            1
        }
    }

    /// Vec4s a row load takes before the one that holds the tile's first pixel: one where the
    /// conv pads (it holds up to 4 padding columns), none for an unpadded conv (a Winograd
    /// GEMM, whose 32 columns are then the 8 vec4s of one trip of 8 lanes).
    fn quads_before(&self) -> u32 {
        u32::from(self.pad > 0)
    }

    /// Trips of the lane loop that load an input row as vec4s on `loaders` lanes, for part
    /// 0 (`up`: read through the upsample) or part 1: entry j of the row lies in vec4
    /// (4 before + (j - pad) >> up) / 4, counted from [`Conv2dSpec::quads_before`] vec4s
    /// before the tile's.
    fn vec4_trips(&self, up: bool, geometry: ConvGeometry) -> u32 {
        let before = 4 * self.quads_before() as i32;
        let last = before + ((self.row_len(geometry) as i32 - 1 - self.pad as i32) >> u32::from(up));
        (last as u32 / 4 + 1).div_ceil(Self::loaders(geometry))
    }

    /// Whether the direct paths load this conv's input rows as vec4s, four columns a trip
    /// of lavapipe's lane loop instead of one. It needs every row the conv reads to be whole
    /// vec4s and every tile to start on one (for an upsampled input, in the source row too),
    /// so that a row entry lies at the same place in them for every tile; 1x1 convs keep
    /// their column step. Reflection (the decoder's) is mended at the two edge columns, so
    /// it needs stride 1, one column of padding and whole tiles. Read from a buffer, it must
    /// take fewer than half the trips, since a vec4 trip fills four vectors instead of one;
    /// read from a texture, where a load is one gather, it always pays.
    fn vec4_rows(&self, geometry: ConvGeometry) -> bool {
        let tile = self.tile(geometry);
        let span = tile * self.stride;
        let (_, w_a) = self.a_size();
        let reflect_ok = self.padding == Padding::Zero
            || (self.stride == 1
                && self.pad == 1
                && self.k == 3
                && self.out_size().1.is_multiple_of(tile));
        let textures = texture_reads(geometry);
        let scalar_trips = self.row_len(geometry).div_ceil(Self::loaders(geometry));
        let halves = |up| 2 * self.vec4_trips(up, geometry) < scalar_trips;
        (self.k > 1 || self.stride == 1)
            && self.pad <= 4
            && span.is_multiple_of(if self.upsample { 8 } else { 4 })
            && w_a.is_multiple_of(4)
            && (self.c_b == 0 || self.w_in.is_multiple_of(4))
            && reflect_ok
            && (textures || (halves(self.upsample) && (self.c_b == 0 || halves(false))))
    }

    /// The Winograd tile this conv runs with on `geometry`: the geometry's
    /// ([`ConvGeometry::winograd`]; for `Auto`, F4 where the layer has the output channels
    /// and pixels its [`WinogradAuto`] asks and no more pixels than its `largest`, F2 where
    /// it has its `f2`) where the conv is 3x3, stride 1, padded by one, and every
    /// row it reads is whole vec4s (its width a multiple of 4, of 8 where upsampled, since
    /// the transforms load rows four columns at a time); else Off.
    pub fn winograd(&self, geometry: ConvGeometry) -> Winograd {
        let (_, w_a) = self.a_size();
        let fits = self.k == 3
            && self.stride == 1
            && self.pad == 1
            && self.w_in.is_multiple_of(4)
            && w_a.is_multiple_of(4);
        let (h_out, w_out) = self.out_size();
        // At least these output channels and pixels.
        let holds = |[channels, height, width]: [u32; 3]| self.c_out >= channels && h_out >= height && w_out >= width;
        // At most these pixels (where there is a bound).
        let within = |largest: Option<[u32; 2]>| largest.is_none_or(|[height, width]| h_out <= height && w_out <= width);
        match geometry.winograd {
            _ if !fits => Winograd::Off,
            Winograd::Auto(at) if holds([at.channels, at.height, at.width]) && within(at.largest) => Winograd::F4,
            Winograd::Auto(WinogradAuto { f2: Some(f2), .. }) if holds(f2) => Winograd::F2,
            Winograd::Auto(_) => Winograd::Off,
            tile => tile,
        }
    }

    /// The Winograd tile this conv runs with on `ctx` over batches of `samples`: its
    /// [`Conv2dSpec::winograd`], where the scratch between its kernels fits the device's
    /// bindings (or textures) and its dispatches the device's grid; else Off (the direct
    /// kernel), so that a device that holds the network always runs it.
    pub fn winograd_on(&self, ctx: &GpuContext, samples: u32) -> Winograd {
        let geometry = ctx.conv_geometry();
        let tile = self.winograd(geometry);
        let Some(t) = winograd::Transforms::of(tile) else {
            return Winograd::Off;
        };
        let (v, sums, textures) = self.winograd_scratch(geometry, samples);
        let limits = ctx.limits();
        let fits = |floats: usize, texture: bool| {
            let bytes = floats as u64 * 4;
            if texture {
                (floats as u64).div_ceil(4).div_ceil(u64::from(ACTIVATION_TEXTURE_WIDTH))
                    <= u64::from(limits.max_texture_dimension_2d)
            } else {
                bytes <= limits.max_storage_buffer_binding_size && bytes <= limits.max_buffer_size
            }
        };
        let [_, y, zblocks] = self.winograd_gemm(&t, samples).layout(geometry).workgroups;
        let z = u64::from(zblocks) * u64::from(t.taps());
        let max = u64::from(limits.max_compute_workgroups_per_dimension);
        if fits(v, textures.input) && fits(sums, textures.sums) && z <= max && u64::from(y) <= max {
            tile
        } else {
            Winograd::Off
        }
    }

    /// The floats of a Winograd conv's transformed input and of its GEMM's sums for a batch
    /// of `samples` (0, 0 where it runs direct on `geometry`), and which of them go to
    /// textures.
    pub fn winograd_scratch(&self, geometry: ConvGeometry, samples: u32) -> (usize, usize, ScratchTextures) {
        let Some(t) = winograd::Transforms::of(self.winograd(geometry)) else {
            return (0, 0, ScratchTextures::default());
        };
        let sets = t.taps() as usize;
        let gemm = self.winograd_gemm(&t, samples);
        (
            sets * winograd::block_floats(elements(&[gemm.c_in(), gemm.h_in, gemm.w_in])),
            sets * gemm.out_len(),
            winograd_textures(&gemm, geometry),
        )
    }

    /// Whether this conv reads its inputs through textures on `geometry`: where the device
    /// reads through textures ([`ConvReads::Texture`]) and the conv loads its input rows as
    /// vec4s (a texel is a vec4 of the tensor).
    pub fn input_textures(&self, geometry: ConvGeometry) -> bool {
        texture_reads(geometry) && self.layout(geometry).vec4_rows
    }

    /// Output rows per workgroup: the layer's [`Conv2dSpec::pixels`] over the tile's,
    /// split evenly over the output's rows; one for the 1x1 convs where the device asks for
    /// fewer pixels than [`ConvGeometry::DEFAULT_PIXELS`]: the shortcuts (Mesa 25 took 3.6 s
    /// to compile layer 4's at 8 x 2 pixels and 1.3 s at 8 x 1; they are 1% of the FLOPs) and
    /// the Winograd GEMMs (a row of up to 16 tiles, or of 32, [`Conv2dSpec::pixels`]).
    fn rows(&self, geometry: ConvGeometry) -> u32 {
        if self.k == 1 && geometry.pixels < ConvGeometry::DEFAULT_PIXELS {
            return 1;
        }
        let h_out = self.out_size().0.max(1);
        let most = (self.pixels(geometry) / self.tile(geometry)).max(1);
        let blocks = h_out.div_ceil(most);
        h_out.div_ceil(blocks)
    }

    /// Channel groups each lane computes on `geometry` (SETS in shaders/conv2d.wgsl): the
    /// geometry's [`ConvGeometry::lane_sets`] for a 1x1 conv of at most 128 output channels
    /// whose groups fill whole workgroups twice over, so that every activation a lane is
    /// handed feeds two groups' multiply-adds; else 1. Not the 3x3 convs (layer 4 7-34%
    /// slower on Mesa 22.3) nor the GEMMs of 256 and 512 channels (15-23% slower on Mesa 25;
    /// docs/perf/amd-epyc-zen3/lane_sets.txt).
    fn lane_sets(&self, geometry: ConvGeometry) -> u32 {
        let lanes = geometry.lanes;
        let wide = groups(self.c_out, lanes).is_multiple_of(2 * lanes);
        if self.k == 1 && self.c_out <= 128 && wide {
            geometry.lane_sets
        } else {
            1
        }
    }

    /// How this conv is laid over a device of `geometry`.
    pub fn layout(&self, geometry: ConvGeometry) -> ConvLayout {
        let (h_out, w_out) = self.out_size();
        let lanes = geometry.lanes;
        if geometry.path == ConvPath::Tiled {
            let bn = tiled_channels(self.c_out, geometry);
            // Blocks of output pixels on a 2-D grid (x at most TILED_GRID_X), so that wide
            // layers stay within every device's workgroup limit; the channel blocks on z.
            let bm = tiled_pixels(geometry);
            let blocks = (h_out * w_out).div_ceil(bm);
            let rows = blocks.div_ceil(TILED_GRID_X);
            return ConvLayout {
                path: geometry.path,
                lanes: tiled_lanes(self.c_out, geometry),
                channels_per_lane: geometry.register_tile.channels,
                tile: bm,
                rows: 1,
                vec4_rows: false,
                workgroups: [blocks.div_ceil(rows), rows, self.c_out.div_ceil(bn)],
                winograd: Winograd::Off,
            };
        }
        let (tile, rows, sets) = (self.tile(geometry), self.rows(geometry), self.lane_sets(geometry));
        ConvLayout {
            path: geometry.path,
            lanes,
            channels_per_lane: lane_channels(self.c_out, lanes) * sets,
            tile,
            rows,
            vec4_rows: self.vec4_rows(geometry),
            workgroups: [
                w_out.div_ceil(tile),
                h_out.div_ceil(rows),
                groups(self.c_out, lanes).div_ceil(lanes * sets),
            ],
            winograd: Winograd::Off,
        }
    }

    /// What runs this conv on `geometry` with the Winograd `tile` it takes
    /// ([`Conv2dSpec::winograd_on`]; `bayesdepth info`) over batches of `samples`: its
    /// [`Conv2dSpec::layout`], or for a Winograd conv its GEMM's (over the batch's tiles, one
    /// sample per transformed tap) with the tile named.
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub fn running_layout(&self, geometry: ConvGeometry, tile: Winograd, samples: u32) -> ConvLayout {
        let Some(t) = winograd::Transforms::of(tile) else {
            return self.layout(geometry);
        };
        ConvLayout {
            winograd: tile,
            ..self.winograd_gemm(&t, samples).layout(geometry)
        }
    }

    /// A Winograd conv's GEMM with the tiles of `t` over batches of `samples`: a 1x1 conv
    /// over the batch's tile grids (tile rows x tile columns, padded to whole vec4s), each
    /// sample's under the one before, one GEMM sample per transformed tap, so that each
    /// weight a lane loads serves the tiles of several samples. A
    /// 1x1 conv sees only the grid's flat order, so its image is laid as rows of 32 tiles
    /// where 32 divides the grid, a grid of up to 16 tiles as one row, else rows of 16 with
    /// the last row padded (the transforms skip the padding): each row a lane loads serves
    /// that many pixels (layer 1's GEMM shape as one 1x1 conv ran 2.0x faster as rows of 32
    /// than of 16 and 2.6x than of 8). On Mesa 25 the 3 x 4 grids of 12 tiles padded to one
    /// row of 16 took about half the time of 3 rows of 4; the 6 x 8 grids padded to 2 rows of
    /// 32 showed no gain over 3 rows of 16 (docs/perf/amd-epyc-zen3/winograd_flat_gemm.txt).
    /// One row of 12 instead of 16 then took those GEMMs' convs from 0.50 to 0.41 of the
    /// direct convs' time on Mesa 25, 0.69 to 0.62 on Mesa 22.3 at 8 lanes and 0.75 to 0.70
    /// at 16 (docs/perf/amd-epyc-zen5/winograd_gemm_row12.txt).
    fn winograd_gemm(&self, t: &winograd::Transforms, samples: u32) -> Conv2dSpec {
        let (rows, cols) = self.winograd_grid(t);
        let tiles = rows * cols;
        let width = match tiles {
            n if n <= 16 => n,
            n if n.is_multiple_of(32) => 32,
            _ => 16,
        };
        let sample_rows = tiles.div_ceil(width);
        Conv2dSpec::plain(1, 1, 0, self.c_in(), self.c_out, sample_rows * samples.max(1), width)
    }

    /// The one-sample GEMM ([`Conv2dSpec::winograd_gemm`] of 1) that runs a lone sample of a
    /// batch of `samples` on `geometry`, where the batch's GEMM's blocks of rows hold more
    /// rows than a sample's grid (they would multiply-add the other samples' stale tiles for
    /// nothing); None where the batch's GEMM runs it as well (and on the tiled path, whose
    /// pixel blocks are not rows).
    fn lone_gemm(&self, t: &winograd::Transforms, samples: u32, geometry: ConvGeometry) -> Option<Conv2dSpec> {
        let lone = self.winograd_gemm(t, 1);
        let batch_rows = self.winograd_gemm(t, samples).layout(geometry).rows;
        (geometry.path != ConvPath::Tiled && samples > 1 && lone.layout(geometry).rows < batch_rows).then_some(lone)
    }

    /// Its output's tiles with the transforms `t` ([`winograd::tiles`]): rows, and columns
    /// padded to whole vec4s.
    fn winograd_grid(&self, t: &winograd::Transforms) -> (u32, u32) {
        let (h_out, w_out) = self.out_size();
        winograd::tiles(t.m, h_out, w_out)
    }

    /// The WGSL of this specialization on a device of `geometry` (what the pipeline
    /// compiles, and what the naga test validates). A bare [`ConvPath`] means workgroups of 8
    /// lanes. Lanes per workgroup are the same for every layer of a device (its SIMD width, or
    /// one subgroup), so that layers of different widths share pipelines.
    // The network asks source_with (its weights decide); tests and diagnostics ask this.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn source(&self, geometry: impl Into<ConvGeometry>) -> Result<String> {
        self.source_with(geometry, false)
    }

    /// [`Conv2dSpec::source`] for weights in f16 pairs where `half_weights` (storage reads;
    /// weight textures take none).
    pub fn source_with(&self, geometry: impl Into<ConvGeometry>, half_weights: bool) -> Result<String> {
        self.source_full(geometry.into(), half_weights, false, false)
    }

    /// [`Conv2dSpec::source_with`], storing the output to a texture where `texture_out` (a
    /// Winograd GEMM's sums on a device that reads through textures: no epilogue), and
    /// reading its input from a storage buffer where `storage_input` whatever the device
    /// reads (a Winograd GEMM's transformed input, [`ConvGeometry::winograd_input`]).
    fn source_full(
        &self,
        geometry: ConvGeometry,
        half_weights: bool,
        texture_out: bool,
        storage_input: bool,
    ) -> Result<String> {
        if geometry.path == ConvPath::Tiled {
            return self.tiled_source(geometry, half_weights);
        }
        if texture_out && !(self.out_size().1.is_multiple_of(4) && self.store_act() && self.act == Activation::None) {
            return Err(Error::internal(
                "conv2d",
                "a texture output is for a Winograd GEMM: vec4 rows, no epilogue",
            ));
        }
        if half_weights && texture_reads(geometry) {
            return Err(Error::internal(
                "conv2d",
                "f16 pairs are for storage weights, not weight textures",
            ));
        }
        let lanes = geometry.lanes;
        let tile = self.tile(geometry);
        let lane_ch = lane_channels(self.c_out, lanes);
        let (wtype, channel, texel) = match lane_ch {
            1 => ("f32", "v", "t.x"),
            2 => ("vec2<f32>", "v[i]", "t.xy"),
            _ => ("vec4<f32>", "v[i]", "t"),
        };
        // f16 pairs: a W of one value is half a word, of two a word, of four two words.
        let (half_word, half_load) = match lane_ch {
            1 => ("u32", "return unpack2x16float(weights[i >> 1u])[i & 1u];"),
            2 => ("u32", "return unpack2x16float(weights[i]);"),
            _ => (
                "vec2<u32>",
                "let p = weights[i];\n    return vec4<f32>(unpack2x16float(p.x), unpack2x16float(p.y));",
            ),
        };
        let quad_rows = self.layout(geometry).vec4_rows;
        let loaders = Self::loaders(geometry);
        let mut values = self.shared_values();
        values.extend([
                ("tile", u(tile)),
                ("rows", u(self.rows(geometry))),
                ("quads", u(tile / 4)),
                ("quads_out", flag(self.out_size().1.is_multiple_of(4))),
                ("row", u(self.row_len(geometry))),
                ("chunks", u(self.row_len(geometry).div_ceil(lanes))),
                ("quad_rows", flag(quad_rows)),
                ("loaders", u(loaders)),
                ("qchunks0", u(self.vec4_trips(self.upsample, geometry))),
                ("qchunks1", u(self.vec4_trips(false, geometry))),
                ("qbefore", u(self.quads_before())),
                ("colstep", u(self.col_step())),
                ("subgroups", flag(geometry.path == ConvPath::Subgroup)),
                ("workgroup", u(lanes)),
                ("lanech", u(lane_ch)),
                ("sets", u(self.lane_sets(geometry))),
                ("parts", u(if self.c_b > 0 { 2 } else { 1 })),
                ("wtype", wtype.to_string()),
                ("channel", channel.to_string()),
                ("texel", texel.to_string()),
                ("wtex", flag(texture_reads(geometry))),
                ("halfw", flag(half_weights)),
                ("half_word", half_word.to_string()),
                ("half_load", half_load.to_string()),
                ("atex", flag(self.input_textures(geometry) && !storage_input)),
                ("atex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
                ("cstep", u(self.channel_step())),
                ("dtex", flag(texture_out)),
                ("store_act", flag(self.store_act())),
                ("stored_act", u(if self.store_act() { self.act.code() } else { 0 })),
                ("dtex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
        ]);
        fill(
            "conv2d.wgsl",
            include_str!("../../shaders/conv2d.wgsl"),
            &values,
        )
    }

    /// The (label, source) of every pipeline this conv runs on `geometry` with weights in f16
    /// pairs where `half_weights`: the direct kernel's, or with a `winograd` tile (what its
    /// weights were packed for), its GEMM's over batches of `samples` and its transforms'.
    pub(crate) fn sources(
        &self,
        geometry: ConvGeometry,
        half_weights: bool,
        winograd: Winograd,
        samples: u32,
    ) -> Result<Vec<(&'static str, String)>> {
        let Some(t) = winograd::Transforms::of(winograd) else {
            return Ok(vec![("conv2d", self.source_with(geometry, half_weights)?)]);
        };
        let gemm = self.winograd_gemm(&t, samples);
        let textures = winograd_textures(&gemm, geometry);
        let mut sources = vec![
            ("winograd input", self.winograd_input_source(&t, textures)?),
            ("winograd output", self.winograd_output_source(&t, textures)?),
        ];
        for kernel in std::iter::once(gemm).chain(self.lone_gemm(&t, samples, geometry)) {
            sources.push((
                "conv2d",
                kernel.source_full(geometry, half_weights, textures.sums, !textures.input)?,
            ));
        }
        Ok(sources)
    }

    /// Its Winograd input transform's source for tile `t` (through its upsample, padding and
    /// skip), with `textures`; one place for [`Conv2dSpec::sources`] and [`Conv2d`], so that
    /// the pipelines prepared ahead are the ones that run.
    fn winograd_input_source(
        &self,
        t: &winograd::Transforms,
        textures: ScratchTextures,
    ) -> Result<String> {
        let reflect = self.padding == Padding::Reflect;
        winograd::input_source(t, self.upsample, reflect, self.c_b > 0, textures)
    }

    /// Its Winograd output transform's source for tile `t` (its activation, and the Philox
    /// code where it drops out), reading the sums from a texture where `textures.sums`, and
    /// the residual too where [`Conv2dSpec::residual_texture`].
    fn winograd_output_source(&self, t: &winograd::Transforms, textures: ScratchTextures) -> Result<String> {
        let residual_texture = self.residual_texture(textures);
        winograd::output_source(t, self.act, self.dropout.is_some(), textures.sums, residual_texture)
    }

    /// Whether its Winograd output transform reads the residual from a texture (input
    /// texture b, which the conv's input transform leaves alone where it has no skip, the
    /// residual copied into it with the inputs) rather than from its storage buffer: where
    /// the transformed input is a texture too ([`ConvGeometry::winograd_input`]: lavapipe of
    /// Mesa 22.3, where a storage load is a loop over the lanes). On Mesa 22.3 it took
    /// layer 1's residual convs' output transforms from 2.5 ms more than their block's first
    /// conv's to 0.5 ms more a batch of 4, for a copy of 0.45 ms; on Mesa 25, whose storage
    /// loads are inline, it saved about what the copy cost
    /// (docs/perf/amd-epyc-zen3/winograd_residual_texture.txt).
    pub(crate) fn residual_texture(&self, textures: ScratchTextures) -> bool {
        self.residual && self.c_b == 0 && textures.input
    }

    /// The holes both conv kernels have: the shared WGSL, the kernel geometry, the input's
    /// upsample and padding, and whether the Philox code is compiled in.
    fn shared_values(&self) -> Vec<(&'static str, String)> {
        vec![
            ("philox", PHILOX_WGSL.to_string()),
            ("pass_info", PASS_INFO_WGSL.to_string()),
            ("conv_common", CONV_COMMON_WGSL.to_string()),
            ("k", u(self.k)),
            ("stride", u(self.stride)),
            ("pad", u(self.pad)),
            ("upsample", flag(self.upsample)),
            ("reflect", flag(self.padding == Padding::Reflect)),
            ("dropout", flag(self.dropout.is_some())),
        ]
    }

    /// The WGSL of the tiled path (shaders/conv2d_tiled.wgsl) on `geometry` (its lanes and
    /// register tile).
    fn tiled_source(&self, geometry: ConvGeometry, half_weights: bool) -> Result<String> {
        let (bm, threads) = (tiled_pixels(geometry), tiled_lanes(self.c_out, geometry));
        let mut values = self.shared_values();
        values.extend([
            ("halfw", flag(half_weights)),
            ("skip", flag(self.c_b > 0)),
            ("bn", u(tiled_channels(self.c_out, geometry))),
            ("tm", u(geometry.register_tile.pixels)),
            ("tn", u(geometry.register_tile.channels)),
            // The patch tile's columns an invocation fills (more than one where the
            // workgroup has fewer invocations than pixels), and the rows between its loads.
            ("cols", u((bm / threads).max(1))),
            ("a_step", u((threads / bm).max(1))),
            ("vec4_out", {
                let (h, w) = self.out_size();
                flag((h * w).is_multiple_of(4))
            }),
        ]);
        fill(
            "conv2d_tiled.wgsl",
            include_str!("../../shaders/conv2d_tiled.wgsl"),
            &values,
        )
    }
}

/// One conv's geometry on a device (`bayesdepth info` prints it per layer): each workgroup
/// computes `tile` pixels of `rows` output rows for `lanes` x `channels_per_lane` output
/// channels (on the direct paths a lane's are one or two groups of up to 4, `lanes` groups
/// apart); `vec4_rows` where it loads its input rows four columns at a time (the
/// direct paths).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[non_exhaustive]
pub struct ConvLayout {
    pub path: ConvPath,
    pub lanes: u32,
    pub channels_per_lane: u32,
    pub tile: u32,
    pub rows: u32,
    pub vec4_rows: bool,
    /// The dispatch: (tiles along x, blocks of rows, blocks of channel groups).
    pub workgroups: [u32; 3],
    /// The Winograd tile it runs with (then the rest describes its GEMM); Off: direct.
    pub winograd: Winograd,
}

/// A conv's weights on the GPU, repacked for the kernel.
pub struct Conv2dWeights {
    pub(crate) weights: PackedWeights,
    pub bias: StorageBuffer,
    pub c_out: u32,
    pub c_in: u32,
    pub k: u32,
    /// The geometry the weights were packed for.
    pub geometry: ConvGeometry,
    /// The Winograd tile they were transformed for (Off: the direct kernel's).
    pub winograd: Winograd,
}

/// Where a conv's packed weights live (see [`ConvReads`]).
pub(crate) enum PackedWeights {
    Storage(StorageBuffer),
    /// A storage buffer of f16 pairs (`unpack2x16float`): the tiled path's and the head's
    /// storage reads of weights that are all f16.
    HalfStorage(StorageBuffer),
    Texture(TexelTexture),
}

impl PackedWeights {
    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        match self {
            PackedWeights::Storage(b) | PackedWeights::HalfStorage(b) => b.buffer.as_entire_binding(),
            PackedWeights::Texture(t) => wgpu::BindingResource::TextureView(&t.view),
        }
    }

    pub(crate) fn len_bytes(&self) -> u64 {
        match self {
            PackedWeights::Storage(b) | PackedWeights::HalfStorage(b) => b.len as u64 * 4,
            PackedWeights::Texture(t) => t.texels * t.texel_bytes,
        }
    }

    /// Rewrites them with `host` (another member's weights, in this slot's layout).
    pub(crate) fn write(&self, ctx: &GpuContext, host: &HostPacked) -> Result<()> {
        match (self, host) {
            (PackedWeights::Texture(t), HostPacked::Bytes { bytes, .. }) => {
                ctx.write_texture_bytes(t, bytes)
            }
            (PackedWeights::Storage(b), HostPacked::Words(words)) => ctx.write_storage(b, words),
            (PackedWeights::HalfStorage(b), HostPacked::HalfWords(words)) => {
                ctx.write_storage(b, words)
            }
            _ => Err(Error::internal(
                "weight slot",
                "a member packed for other reads than the slot's",
            )),
        }
    }
}

/// Packed weights on the host, as they are uploaded: vec4 texels for a texture, f32 words
/// for a storage buffer; or a texture's bytes in a fixed format, whole rows, which a
/// streamed ensemble keeps of every member and writes into its slot per image without
/// converting or copying them again.
#[derive(Clone, Debug)]
pub(crate) enum HostPacked {
    Texels(Vec<[f32; 4]>),
    Bytes {
        texels: usize,
        bytes: Vec<u8>,
        format: wgpu::TextureFormat,
    },
    Words(Vec<f32>),
    /// f16 pairs, two values a word (`unpack2x16float` order: the first in the low half).
    HalfWords(Vec<u32>),
}

/// `values` (all f16, an even count) as f16 pairs, two a word.
fn half_words(values: &[f32]) -> Vec<u32> {
    values
        .chunks(2)
        .map(|p| {
            let lo = half::f16::from_f32(p[0]).to_bits();
            let hi = half::f16::from_f32(p.get(1).copied().unwrap_or(0.0)).to_bits();
            u32::from(lo) | (u32::from(hi) << 16)
        })
        .collect()
}

/// f16 pairs back to their f32 values.
fn unpacked_words(words: &[u32]) -> Vec<f32> {
    words
        .iter()
        .flat_map(|&w| {
            [w as u16, (w >> 16) as u16].map(|b| half::f16::from_bits(b).to_f32())
        })
        .collect()
}

impl HostPacked {
    /// Storage words as the kernels read them: f16 pairs where `precision` allows it, the
    /// device unpacks them ([`crate::diagnostics::DeviceProfile::f16_pairs`]) and every value
    /// is an f16 (half the bytes, the same values), else f32.
    pub(crate) fn storage(ctx: &GpuContext, values: Vec<f32>, precision: WeightPrecision) -> Self {
        if precision != WeightPrecision::F32
            && ctx.profile().f16_pairs
            && values.len().is_multiple_of(2)
            && values.iter().all(|&v| crate::gpu::is_f16(v))
        {
            HostPacked::HalfWords(half_words(&values))
        } else {
            HostPacked::Words(values)
        }
    }
}

impl HostPacked {
    /// Whether every value is an f16 (what lets a texture be `rgba16float`; storage buffers
    /// stay f32).
    pub(crate) fn all_f16(&self) -> bool {
        match self {
            HostPacked::Texels(t) => t.iter().flatten().all(|&v| crate::gpu::is_f16(v)),
            HostPacked::Bytes { format, .. } => *format == wgpu::TextureFormat::Rgba16Float,
            HostPacked::Words(_) => false,
            HostPacked::HalfWords(_) => true,
        }
    }

    /// Texels as the bytes of a texture in `rgba16float` where `half` (every value must be
    /// an f16) else `rgba32float`, padded to whole rows; the other forms as they are.
    pub(crate) fn into_bytes(self, half: bool) -> Self {
        let mut texels = match self {
            HostPacked::Texels(texels) => texels,
            // A member of f16 pairs among members that need f32: widened (exactly).
            HostPacked::HalfWords(words) if !half => return HostPacked::Words(unpacked_words(&words)),
            other => return other,
        };
        let n = texels.len();
        texels.resize(crate::gpu::texel_rows(n), [0.0; 4]);
        let (bytes, format) = if half {
            let bits: Vec<[u16; 4]> = texels
                .iter()
                .map(|t| t.map(|v| half::f16::from_f32(v).to_bits()))
                .collect();
            (bytemuck::cast_slice(&bits).to_vec(), wgpu::TextureFormat::Rgba16Float)
        } else {
            (bytemuck::cast_slice(&texels).to_vec(), wgpu::TextureFormat::Rgba32Float)
        };
        HostPacked::Bytes {
            texels: n,
            bytes,
            format,
        }
    }

    /// Uploads them: texels as `precision` says, bytes in their format, words to a storage
    /// buffer.
    pub(crate) fn upload(
        &self,
        ctx: &GpuContext,
        label: &str,
        precision: WeightPrecision,
    ) -> Result<PackedWeights> {
        Ok(match self {
            HostPacked::Texels(t) => PackedWeights::Texture(ctx.weight_texture(label, t, precision)?),
            HostPacked::Bytes {
                texels,
                bytes,
                format,
            } => PackedWeights::Texture(ctx.texture_of_bytes(label, *texels, bytes, *format)?),
            HostPacked::Words(w) => PackedWeights::Storage(ctx.storage_from(label, w)?),
            HostPacked::HalfWords(w) => PackedWeights::HalfStorage(ctx.storage_from(label, w)?),
        })
    }
}

/// A conv's weights packed on the host for the context's geometry (see [`HostPacked`]).
#[derive(Clone, Debug)]
pub(crate) struct HostConv {
    label: String,
    weights: HostPacked,
    /// The bias, zero-padded to the packed columns.
    bias: Vec<f32>,
    c_out: u32,
    c_in: u32,
    k: u32,
    geometry: ConvGeometry,
    /// The Winograd tile its weights were transformed for (Off: as they are).
    winograd: Winograd,
}

impl HostConv {
    /// Packs OIHW weights and a bias (`c_out` values) for the context's geometry, the weights
    /// rounded as `precision` says (the bias stays f32), and where `winograd` is a tile, the
    /// 3x3 filters then transformed for it: the GEMM's weights, a 1x1 conv's over
    /// `taps x c_in` inputs (row p c_in + ci: tap p of filter (co, ci)), f32 (transformed
    /// values are no longer f16s), the tiled path's with a block of zero rows past the last
    /// set (which its last K step reads).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        ctx: &GpuContext,
        label: &str,
        oihw: &[f32],
        bias: &[f32],
        c_out: u32,
        c_in: u32,
        k: u32,
        precision: WeightPrecision,
        winograd: Winograd,
    ) -> Result<Self> {
        check_len(
            &format!("`{label}` weights"),
            oihw.len(),
            elements(&[c_out, c_in, k, k]),
        )?;
        check_len(&format!("`{label}` bias"), bias.len(), c_out as usize)?;
        let geometry = ctx.conv_geometry();
        let (_, columns) = packed_shape(c_out, c_in, k, geometry);
        let mut padded_bias = bias.to_vec();
        padded_bias.resize(columns as usize, 0.0);
        let name = format!("{label}.weight");
        let rounded = rounded(&name, oihw, precision)?;
        let packed = match winograd::Transforms::of(winograd) {
            None => repack(&rounded, c_out, c_in, k, geometry),
            Some(_) if k != 3 => {
                return Err(Error::internal(
                    format!("`{label}`"),
                    format!("Winograd weights for a {k}x{k} conv"),
                ))
            }
            Some(t) => {
                let taps = t.taps() as usize;
                let spare = if geometry.path == ConvPath::Tiled { TILED_DEPTH as usize } else { 0 };
                let row = taps * c_in as usize + spare;
                let mut u = vec![0.0; c_out as usize * row];
                for co in 0..c_out as usize {
                    for ci in 0..c_in as usize {
                        let at = (co * c_in as usize + ci) * 9;
                        for (p, v) in t.filter(&rounded[at..at + 9]).into_iter().enumerate() {
                            u[co * row + p * c_in as usize + ci] = v;
                        }
                    }
                }
                repack(&u, c_out, row as u32, 1, geometry)
            }
        };
        let weights = if texture_reads(geometry) {
            // One texel per group of lane channels, zero-padded to four.
            let per = lane_channels(c_out, geometry.lanes) as usize;
            HostPacked::Texels(
                packed
                    .chunks(per)
                    .map(|g| std::array::from_fn(|i| g.get(i).copied().unwrap_or(0.0)))
                    .collect(),
            )
        } else {
            // f16 pairs where the values allow: the tiled path's vec4s of 4 channels as two
            // words, the direct paths' groups of lane channels as one or two words, or two
            // groups of one channel to a word.
            HostPacked::storage(ctx, packed, precision)
        };
        Ok(Self {
            label: label.to_string(),
            weights,
            bias: padded_bias,
            c_out,
            c_in,
            k,
            geometry,
            winograd,
        })
    }

    pub(crate) fn all_f16(&self) -> bool {
        self.weights.all_f16()
    }

    /// Whether its weights are f16 pairs for a storage buffer.
    pub(crate) fn half_storage(&self) -> bool {
        matches!(self.weights, HostPacked::HalfWords(_))
    }

    /// The Winograd tile its weights were transformed for.
    pub(crate) fn winograd(&self) -> Winograd {
        self.winograd
    }

    /// [`HostPacked::into_bytes`] of its weights.
    pub(crate) fn into_bytes(self, half: bool) -> Self {
        Self {
            weights: self.weights.into_bytes(half),
            ..self
        }
    }
}

/// Output channels per lane on workgroups of `lanes`: 4 (one vec4) where that leaves a group
/// for every lane, else 2, else 1, so that narrow layers (16 or 8 channels on 8 lanes) do not
/// leave half the lanes idle.
pub fn lane_channels(c_out: u32, lanes: u32) -> u32 {
    if c_out.div_ceil(4) >= lanes {
        4
    } else if c_out.div_ceil(2) >= lanes {
        2
    } else {
        1
    }
}

/// Where the scratch of a Winograd conv whose GEMM is `gemm` lives on `geometry`: the sums
/// (and the transforms' reads) in textures where the GEMM reads textures, the transformed
/// input too unless the device keeps it in a storage buffer.
fn winograd_textures(gemm: &Conv2dSpec, geometry: ConvGeometry) -> ScratchTextures {
    let sums = gemm.input_textures(geometry);
    ScratchTextures {
        input: sums && geometry.winograd_input == ConvReads::Texture,
        sums,
    }
}

/// Groups of [`lane_channels`] output channels (the last one zero-padded).
fn groups(c_out: u32, lanes: u32) -> u32 {
    c_out.div_ceil(lane_channels(c_out, lanes))
}

/// The most workgroups the tiled path puts on dispatch x (WebGPU's least
/// `max_compute_workgroups_per_dimension`); more pixel blocks go on further rows of y.
pub const TILED_GRID_X: u32 = 65535;

/// Invocations of a tiled workgroup along its output pixels (PX in shaders/conv2d_tiled.wgsl).
pub const TILED_PIXEL_LANES: u32 = 16;
/// Rows of the K dimension (input channels x taps) the tiled path stages per step (BK).
pub const TILED_DEPTH: u32 = 16;

/// Output pixels of one workgroup of the tiled path (BM): 16 invocations (`TILED_PIXEL_LANES`)
/// of the register tile's pixels each (64 or 128).
pub fn tiled_pixels(geometry: ConvGeometry) -> u32 {
    TILED_PIXEL_LANES * geometry.register_tile.pixels
}

/// The widest channel block (BN) of the tiled path on `geometry`: a workgroup has
/// [`TILED_PIXEL_LANES`] x BN / (the register tile's channels) invocations, at most `lanes`.
fn tiled_widest(geometry: ConvGeometry) -> u32 {
    let per_lane = geometry.register_tile.channels;
    [128, 64, 32, 16]
        .into_iter()
        .find(|&n| TILED_PIXEL_LANES * n / per_lane <= geometry.lanes)
        .unwrap_or(16)
}

/// Output channels of one workgroup of the tiled path (BN): 16, 32, 64 or 128, the least that
/// covers `c_out` (so that narrow layers do not compute zero channels), within what the
/// workgroup's lanes hold ([`tiled_widest`]).
pub fn tiled_channels(c_out: u32, geometry: ConvGeometry) -> u32 {
    [16, 32, 64, 128]
        .into_iter()
        .find(|&n| n >= c_out)
        .unwrap_or(128)
        .min(tiled_widest(geometry))
}

/// Invocations of a tiled workgroup for `c_out` channels: [`TILED_PIXEL_LANES`] x its channel
/// block / the register tile's channels (at most the geometry's lanes).
fn tiled_lanes(c_out: u32, geometry: ConvGeometry) -> u32 {
    TILED_PIXEL_LANES * tiled_channels(c_out, geometry) / geometry.register_tile.channels
}

/// Workgroup storage the tiled path on `geometry` needs at most: the BK x BM patch tile and
/// the BK x BN weight tile of its widest channel block, f32 (8 KiB for 4 x 4 register tiles
/// on 256 lanes, 16 KiB for 8 x 8).
pub fn tiled_workgroup_bytes(geometry: ConvGeometry) -> u32 {
    4 * TILED_DEPTH * (tiled_pixels(geometry) + tiled_widest(geometry))
}

/// The packed weight matrix of a conv on `geometry`: (rows, columns) of f32, rows = input
/// channels x taps, columns = output channels, each zero-padded. Per-lane and subgroup
/// loads: `c_in k k` rows of whole groups of [`lane_channels`]; tiled: rows to a multiple of
/// [`TILED_DEPTH`], columns to one of [`tiled_channels`].
pub fn packed_shape(c_out: u32, c_in: u32, k: u32, geometry: ConvGeometry) -> (u32, u32) {
    let rows = c_in * k * k;
    match geometry.path {
        ConvPath::Tiled => (
            rows.next_multiple_of(TILED_DEPTH),
            c_out.next_multiple_of(tiled_channels(c_out, geometry)),
        ),
        _ => (
            rows,
            groups(c_out, geometry.lanes) * lane_channels(c_out, geometry.lanes),
        ),
    }
}

/// Whether convs on `geometry` read their weights through a texture (and the kernels
/// whose rows are whole vec4s, their inputs: the convs, the head and the maxpool).
pub(crate) fn texture_reads(geometry: ConvGeometry) -> bool {
    geometry.path != ConvPath::Tiled && geometry.reads == ConvReads::Texture
}

/// Repacks OIHW weights into the kernels' layout `[ci][ky][kx][co]` of
/// [`packed_shape`] for `geometry` (per-lane and subgroup loads read a row as groups of
/// [`lane_channels`], the tiled path as vec4s), zero-padded.
pub fn repack(oihw: &[f32], c_out: u32, c_in: u32, k: u32, geometry: ConvGeometry) -> Vec<f32> {
    let (rows, columns) = packed_shape(c_out, c_in, k, geometry);
    let (columns, taps) = (columns as usize, (c_in * k * k) as usize);
    let mut out = vec![0.0; rows as usize * columns];
    for co in 0..c_out as usize {
        for t in 0..taps {
            out[t * columns + co] = oihw[co * taps + t];
        }
    }
    out
}

impl Conv2dWeights {
    /// Uploads OIHW weights and a bias (`c_out` values), packed for the context's geometry,
    /// the weights as `precision` says (the bias stays f32).
    #[allow(clippy::too_many_arguments)]
    // The network packs on the host first (HostMember); kernel tests and benches upload directly.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn new(
        ctx: &GpuContext,
        label: &str,
        oihw: &[f32],
        bias: &[f32],
        c_out: u32,
        c_in: u32,
        k: u32,
        precision: WeightPrecision,
    ) -> Result<Self> {
        let host = HostConv::new(ctx, label, oihw, bias, c_out, c_in, k, precision, Winograd::Off)?;
        Self::upload(ctx, &host, precision)
    }

    /// [`Conv2dWeights::new`] for a conv of `spec`: transformed where it runs as a Winograd
    /// conv on the context ([`Conv2dSpec::winograd_on`], one sample).
    // The network packs on the host first (HostMember); kernel tests and benches upload directly.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn for_conv(
        ctx: &GpuContext,
        label: &str,
        oihw: &[f32],
        bias: &[f32],
        spec: &Conv2dSpec,
        precision: WeightPrecision,
    ) -> Result<Self> {
        let winograd = spec.winograd_on(ctx, 1);
        let host = HostConv::new(ctx, label, oihw, bias, spec.c_out, spec.c_in(), spec.k, precision, winograd)?;
        Self::upload(ctx, &host, precision)
    }

    /// Uploads weights packed on the host, the texture as `precision` says.
    pub(crate) fn upload(ctx: &GpuContext, host: &HostConv, precision: WeightPrecision) -> Result<Self> {
        let name = format!("{}.weight", host.label);
        Ok(Self {
            weights: host.weights.upload(ctx, &name, precision)?,
            bias: ctx.storage_from(&format!("{}.bias", host.label), &host.bias)?,
            c_out: host.c_out,
            c_in: host.c_in,
            k: host.k,
            geometry: host.geometry,
            winograd: host.winograd,
        })
    }

    /// Rewrites them with another member's weights of the same shape (a streamed ensemble's
    /// slot).
    pub(crate) fn write(&self, ctx: &GpuContext, host: &HostConv) -> Result<()> {
        if (host.c_out, host.c_in, host.k, host.geometry, host.winograd)
            != (self.c_out, self.c_in, self.k, self.geometry, self.winograd)
        {
            return Err(Error::internal(
                "weight slot",
                format!("`{}` packed for another shape than the slot's", host.label),
            ));
        }
        self.weights.write(ctx, &host.weights)?;
        ctx.write_storage(&self.bias, &host.bias)
    }

    pub fn len_bytes(&self) -> u64 {
        self.weights.len_bytes() + self.bias.len as u64 * 4
    }
}

/// `weights` as the kernels get them: rounded to f16 for [`WeightPrecision::F16`] (a value
/// past f16's range refused, naming `label`), else as they are.
pub(crate) fn rounded<'a>(
    label: &str,
    weights: &'a [f32],
    precision: WeightPrecision,
) -> Result<std::borrow::Cow<'a, [f32]>> {
    if precision != WeightPrecision::F16 {
        return Ok(std::borrow::Cow::Borrowed(weights));
    }
    weights
        .iter()
        .map(|&v| {
            let h = half::f16::from_f32(v);
            if h.is_finite() {
                Ok(h.to_f32())
            } else {
                Err(Error::invalid(
                    "f16 weights",
                    format!("`{label}` holds {v}, past f16's range (65504)"),
                ))
            }
        })
        .collect::<Result<Vec<f32>>>()
        .map(std::borrow::Cow::Owned)
}

/// The buffers one conv reads and writes.
pub struct Conv2dIo<'a> {
    pub a: &'a StorageBuffer,
    pub b: Option<&'a StorageBuffer>,
    pub residual: Option<&'a StorageBuffer>,
    pub dst: &'a StorageBuffer,
    /// The uniform [`PassInfo`](crate::kernels::PassInfo) buffer.
    pub pass_info: &'a wgpu::Buffer,
    pub batch: ConvBatch,
    /// The textures its inputs are copied into where it reads them through textures
    /// ([`Conv2dSpec::input_textures`]); None: the conv makes its own.
    pub textures: Option<&'a InputTextures>,
    /// The buffers between a Winograd conv's kernels ([`Conv2dSpec::winograd_scratch`]);
    /// None: the conv makes its own where it needs them.
    pub scratch: Option<&'a WinogradScratch>,
}

/// The textures that convs reading their inputs through textures copy them into before they
/// run: one for input a, one for the skip b, each as large as the largest input of its kind
/// (one pair serves every conv of a network, since the convs run one after another).
pub struct InputTextures {
    pub(crate) a: TexelTexture,
    pub(crate) b: TexelTexture,
}

impl InputTextures {
    /// Textures for inputs a of up to `a_floats` and skips of up to `b_floats` f32 values
    /// (whole vec4s).
    pub fn new(ctx: &GpuContext, a_floats: usize, b_floats: usize) -> Result<Self> {
        let texels = |floats: usize| (floats as u64).div_ceil(4);
        Ok(Self {
            a: ctx.input_texture("conv input a (texture)", texels(a_floats))?,
            b: ctx.input_texture("conv input b (texture)", texels(b_floats))?,
        })
    }

    /// Bytes of the two textures.
    pub fn len_bytes(&self) -> u64 {
        (self.a.texels + self.b.texels) * 16
    }

    /// `lent` (the workspace's), or textures of their own for inputs of (a, b) `floats`,
    /// kept in `own`.
    fn lent_or_own<'t>(
        lent: Option<&'t InputTextures>,
        own: &'t mut Option<InputTextures>,
        ctx: &GpuContext,
        (a_floats, b_floats): (usize, usize),
    ) -> Result<&'t InputTextures> {
        match lent {
            Some(t) => Ok(t),
            None => Ok(own.insert(InputTextures::new(ctx, a_floats, b_floats)?)),
        }
    }

    /// The copies of a kernel's input `a` and skip `b` (of `floats` per batch, one tensor a
    /// sample where the batch says so) into these textures, and their bindings (a dummy
    /// texture for no skip).
    fn bind<'t>(
        &'t self,
        ctx: &'t GpuContext,
        label: &str,
        a: &StorageBuffer,
        b: Option<&StorageBuffer>,
        batch: ConvBatch,
        (a_floats, b_floats): (usize, usize),
    ) -> Result<(Vec<InputCopy>, [wgpu::BindingResource<'t>; 2])> {
        let per_sample = |yes: bool| yes.then_some(batch.samples);
        let mut copies = vec![InputCopy::new(label, a, &self.a, a_floats, per_sample(batch.a))?];
        let b_view = match b {
            Some(b) => {
                copies.push(InputCopy::new(label, b, &self.b, b_floats, per_sample(batch.b))?);
                &self.b.view
            }
            None => &ctx.dummy_texture()?.view,
        };
        Ok((
            copies,
            [
                wgpu::BindingResource::TextureView(&self.a.view),
                wgpu::BindingResource::TextureView(b_view),
            ],
        ))
    }
}

/// A copy of one input buffer into its texture before a kernel runs: `texels` of it per
/// sample where the input holds one tensor per sample, else `texels` in all.
pub(crate) struct InputCopy {
    buffer: wgpu::Buffer,
    texture: TexelTexture,
    texels: u64,
    per_sample: bool,
}

impl InputCopy {
    /// The copy of `floats` f32 values of `input` (one tensor per sample of `samples` where
    /// `per_sample`) into `texture`, which must hold them (else an error naming `label`).
    pub(crate) fn new(
        label: &str,
        input: &StorageBuffer,
        texture: &TexelTexture,
        floats: usize,
        per_sample: Option<u32>,
    ) -> Result<Self> {
        let texels = (floats as u64).div_ceil(4);
        if texels > texture.texels {
            return Err(Error::internal(
                format!("`{label}`"),
                format!(
                    "its input of {texels} texels does not fit a texture of {}",
                    texture.texels
                ),
            ));
        }
        Ok(Self {
            buffer: input.buffer.clone(),
            texture: texture.clone(),
            texels: per_sample.map_or(texels, |samples| texels / u64::from(samples)),
            per_sample: per_sample.is_some(),
        })
    }

    /// The copy of all of `input` (one tensor per sample of `samples` where `per_sample`)
    /// into texture a of `textures` (the workspace's), or into a texture of its own where
    /// none is lent: what a kernel of one input (the head, the maxpool, the dropout) reads
    /// in place of the buffer ([`InputCopy::binding`]).
    pub(crate) fn into_texture_a(
        ctx: &GpuContext,
        label: &str,
        input: &StorageBuffer,
        textures: Option<&InputTextures>,
        per_sample: Option<u32>,
    ) -> Result<Self> {
        let texture = match textures {
            Some(t) => t.a.clone(),
            None => InputTextures::new(ctx, input.len, 0)?.a,
        };
        Self::new(label, input, &texture, input.len, per_sample)
    }

    /// The texture it copies into, to bind where the kernel reads its input.
    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::TextureView(&self.texture.view)
    }

    /// Records the copy for the first `n` samples.
    pub(crate) fn encode(&self, enc: &mut wgpu::CommandEncoder, n: u32) {
        let texels = if self.per_sample {
            self.texels * u64::from(n)
        } else {
            self.texels
        };
        self.texture.copy_from(enc, &self.buffer, texels);
    }
}

/// The MC samples one dispatch computes, and which inputs hold one tensor per sample (the
/// others, of the deterministic prefix, are read by every sample). The output always holds
/// `samples` tensors, sample s at `s x out_len`, each drawing the masks of pass
/// `PassInfo::index + s`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvBatch {
    pub samples: u32,
    pub a: bool,
    pub b: bool,
    pub residual: bool,
}

impl ConvBatch {
    /// One sample: every tensor single.
    #[cfg(any(test, feature = "internals"))]
    pub const ONE: ConvBatch = ConvBatch {
        samples: 1,
        a: false,
        b: false,
        residual: false,
    };

    /// Tensors of `len` elements per sample, `samples` of them where `per_sample`.
    fn len(&self, per_sample: bool, len: usize) -> usize {
        if per_sample {
            len * self.samples as usize
        } else {
            len
        }
    }

    /// The element stride between samples of a tensor of `len` elements per sample.
    fn stride(&self, per_sample: bool, len: usize) -> u32 {
        if per_sample {
            len as u32
        } else {
            0
        }
    }
}

uniform_struct! {
    pub(crate) struct Params {
        c_a: u32,
        c_in: u32,
        h_in: u32,
        w_in: u32,
        h_a: u32,
        w_a: u32,
        c_out: u32,
        groups: u32,
        h_out: u32,
        w_out: u32,
        tiles_x: u32,
        act: u32,
        dropout: u32,
        residual: u32,
        site: u32,
        threshold: u32,
        scale: f32,
        a_sample: u32,
        b_sample: u32,
        r_sample: u32,
        zblocks: u32,
        // log2 of the weight texture's width (ConvReads::Texture).
        wtex_shift: u32,
        // Weight sets (a Winograd GEMM: of n wsets samples, sample s reads set s / n; else 1).
        wsets: u32,
        // The Winograd transforms' tile columns, the vec4s of one channel's plane of the
        // transformed input and the sums (every sample's), and of one sample's part of it
        // (else 0).
        tile_cols: u32,
        tile_plane: u32,
        sample_plane: u32,
    }
}

/// One conv layer, bound to its buffers, ready to encode: one dispatch of the direct kernel,
/// or a Winograd conv's three (input transform, the direct kernel as its GEMM, output
/// transform).
pub struct Conv2d {
    #[cfg(any(test, feature = "internals"))]
    pub spec: Conv2dSpec,
    /// The conv, or a Winograd conv's GEMM.
    direct: DirectDispatch,
    winograd: Option<Box<WinogradStages>>,
    /// The input copies [`Conv2d::encode_inputs`] records (none where it reads buffers).
    copies: Vec<InputCopy>,
    uniform_bytes: u64,
}

/// One dispatch of the direct kernel over a batch.
struct DirectDispatch {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    dispatch: [u32; 3],
    /// Workgroups along z per sample, and the samples of its batch.
    zblocks: u32,
    samples: u32,
}

impl DirectDispatch {
    fn encode(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        self.encode_rows(pass, self.dispatch[1], n);
    }

    /// The first `rows` blocks of rows of the first `n` samples.
    fn encode_rows(&self, pass: &mut wgpu::ComputePass<'_>, rows: u32, n: u32) {
        let n = n.clamp(1, self.samples);
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups(self.dispatch[0], rows.clamp(1, self.dispatch[1]), self.zblocks * n);
    }
}

/// A Winograd conv's transforms around its GEMM ([`crate::kernels::winograd`]).
struct WinogradStages {
    input: TransformDispatch,
    output: TransformDispatch,
    /// Transformed taps: the GEMM's samples (each over every sample of the batch).
    taps: u32,
    /// The samples of the conv's batch, the GEMM rows of one sample's tiles, and the GEMM's
    /// rows a workgroup (None on the tiled path, whose pixel blocks are not rows: it runs
    /// them all), from which the dispatch that covers the first n samples follows.
    samples: u32,
    sample_rows: u32,
    block_rows: Option<u32>,
    /// The one-sample GEMM that runs a lone sample of the batch, and its dispatch along y
    /// (where the batch's GEMM's blocks of rows hold more rows than a sample has).
    lone_gemm: Option<(DirectDispatch, u32)>,
    /// The multiply-adds (x 2) of the GEMM per sample of the conv.
    #[cfg_attr(any(target_arch = "wasm32", not(feature = "diagnostics")), allow(dead_code))]
    gemm_flops: u64,
}

/// One transform kernel: workgroups on a 2-D grid of one sample's invocations, one sample a
/// step of z.
struct TransformDispatch {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    grid: [u32; 2],
}

impl TransformDispatch {
    fn encode(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups(self.grid[0], self.grid[1], n);
    }
}

/// A grid of workgroups of 64 for `items` invocations: (x, y), x at most [`TILED_GRID_X`].
fn transform_grid(items: u32) -> [u32; 2] {
    let groups = items.div_ceil(64).max(1);
    let rows = groups.div_ceil(TILED_GRID_X);
    [groups.div_ceil(rows), rows]
}

/// What the direct kernel reads as its input a: a buffer (copied into a texture where the
/// conv reads textures), or a Winograd GEMM's transformed input, a texture already written
/// or a storage buffer read as one whatever the device reads.
#[derive(Clone, Copy)]
enum SourceA<'a> {
    Buffer(&'a StorageBuffer),
    Texture(&'a TexelTexture),
    Transformed(&'a StorageBuffer),
}

impl Conv2d {
    pub fn new(
        ctx: &GpuContext,
        label: &str,
        spec: Conv2dSpec,
        weights: &Conv2dWeights,
        io: Conv2dIo<'_>,
    ) -> Result<Self> {
        spec.validate()?;
        if (weights.c_out, weights.c_in, weights.k) != (spec.c_out, spec.c_in(), spec.k) {
            return Err(Error::shape(
                format!("`{label}` weights"),
                format!("{}x{}x{k}x{k}", spec.c_out, spec.c_in(), k = spec.k),
                format!("{}x{}x{k}x{k}", weights.c_out, weights.c_in, k = weights.k),
            ));
        }
        let (h_a, w_a) = spec.a_size();
        let batch = io.batch;
        if batch.samples == 0 {
            return Err(Error::invalid(format!("`{label}` batch"), "0 samples"));
        }
        let a_len = elements(&[spec.c_a, h_a, w_a]);
        let b_len = elements(&[spec.c_b, spec.h_in, spec.w_in]);
        check_len(
            &format!("`{label}` input a"),
            io.a.len,
            batch.len(batch.a, a_len),
        )?;
        match (io.b, spec.c_b) {
            (None, 0) => {}
            (Some(b), c_b) if c_b > 0 => check_len(
                &format!("`{label}` input b"),
                b.len,
                batch.len(batch.b, b_len),
            )?,
            (b, c_b) => {
                return Err(Error::shape(
                    format!("`{label}` input b"),
                    format!("{c_b} channels"),
                    if b.is_some() { "a buffer" } else { "none" },
                ))
            }
        }
        match (io.residual, spec.residual) {
            (Some(r), true) => check_len(
                &format!("`{label}` residual"),
                r.len,
                batch.len(batch.residual, spec.out_len()),
            )?,
            (None, false) => {}
            (r, _) => {
                return Err(Error::shape(
                    format!("`{label}` residual"),
                    if spec.residual { "a buffer" } else { "none" },
                    if r.is_some() { "a buffer" } else { "none" },
                ))
            }
        }
        check_len(
            &format!("`{label}` output"),
            io.dst.len,
            batch.len(true, spec.out_len()),
        )?;

        let geometry = ctx.conv_geometry();
        if weights.geometry != geometry {
            return Err(Error::internal(
                format!("`{label}`"),
                format!(
                    "weights packed for {:?}, the device's convs run {geometry:?}",
                    weights.geometry
                ),
            ));
        }
        if weights.winograd == Winograd::Off {
            let (direct, copies, uniform_bytes) = Self::direct(
                ctx,
                label,
                (&spec, &spec),
                (&weights.weights, &weights.bias),
                SourceA::Buffer(io.a),
                &io,
                batch,
                1,
                None,
            )?;
            return Ok(Self {
                #[cfg(any(test, feature = "internals"))]
                spec,
                direct,
                winograd: None,
                copies,
                uniform_bytes,
            });
        }
        if weights.winograd != spec.winograd(geometry) {
            return Err(Error::internal(
                format!("`{label}`"),
                format!(
                    "weights packed for Winograd {:?}, the conv runs {:?}",
                    weights.winograd,
                    spec.winograd(geometry)
                ),
            ));
        }
        Self::winograd(ctx, label, spec, weights, io)
    }

    /// A Winograd conv: the input transform into the scratch's transformed input, the GEMM
    /// (the direct kernel as a 1x1 conv over the batch's tiles, one weight set per
    /// transformed tap, no bias) into its sums, and the output transform with the bias and
    /// the epilogue.
    fn winograd(
        ctx: &GpuContext,
        label: &str,
        spec: Conv2dSpec,
        weights: &Conv2dWeights,
        io: Conv2dIo<'_>,
    ) -> Result<Self> {
        let geometry = ctx.conv_geometry();
        let t = winograd::transforms(weights.winograd)?;
        let taps = t.taps();
        let batch = io.batch;
        let gemm = spec.winograd_gemm(&t, batch.samples);
        let lone = spec.winograd_gemm(&t, 1);
        let sample_rows = lone.h_in;
        let (tile_rows, tile_cols) = spec.winograd_grid(&t);
        let gemm_batch = ConvBatch {
            samples: taps,
            a: true,
            b: false,
            residual: false,
        };
        // Where the device reads through textures: the inputs copied into textures, the
        // transformed input and the sums written to textures, each read with textureLoad.
        let (input_floats, sum_floats, textures) = spec.winograd_scratch(geometry, batch.samples);
        // (Its own scratch, where none is lent, lives on in the bind groups.)
        let own;
        let scratch = match io.scratch {
            Some(s) => {
                s.check(label, input_floats, sum_floats, textures)?;
                s
            }
            None => {
                own = WinogradScratch::new(ctx, input_floats, sum_floats, textures)?;
                &own
            }
        };
        let zero_bias = ctx.storage_zeroed(&format!("{label} gemm bias"), weights.bias.len)?;
        let source = match &scratch.input {
            winograd::Transformed::Buffer(b) => SourceA::Transformed(b),
            winograd::Transformed::Texture(t) => SourceA::Texture(t),
        };
        let (sums, sums_texture) = match &scratch.sums {
            winograd::Transformed::Buffer(b) => (
                StorageBuffer {
                    buffer: b.buffer.clone(),
                    len: sum_floats,
                },
                None,
            ),
            winograd::Transformed::Texture(t) => (ctx.dummy()?.clone(), Some(t)),
        };
        let gemm_io = Conv2dIo {
            a: io.a,
            b: None,
            residual: None,
            dst: &sums,
            pass_info: io.pass_info,
            batch: gemm_batch,
            textures: None,
            scratch: None,
        };
        let gemm_direct = |kernel: &Conv2dSpec| {
            Self::direct(
                ctx,
                &format!("{label} gemm"),
                (&gemm, kernel),
                (&weights.weights, &zero_bias),
                source,
                &gemm_io,
                gemm_batch,
                taps,
                sums_texture,
            )
        };
        let (direct, _, mut gemm_uniform) = gemm_direct(&gemm)?;
        // A lone sample of a batch (a prediction of one pass, the last batch of M = 4k + 1
        // at the CPU's 4).
        let lone_gemm = match spec.lone_gemm(&t, batch.samples, geometry) {
            Some(kernel) => {
                let (d, _, bytes) = gemm_direct(&kernel)?;
                gemm_uniform += bytes;
                Some((d, sample_rows.div_ceil(kernel.layout(geometry).rows)))
            }
            None => None,
        };

        let (h_a, w_a) = spec.a_size();
        let (a_len, b_len) = (
            elements(&[spec.c_a, h_a, w_a]),
            elements(&[spec.c_b, spec.h_in, spec.w_in]),
        );
        let (site, threshold, scale) = dropout_params(&spec)?;
        let quads = tile_rows * (tile_cols / 4);
        let params = |items: u32| -> Params {
            let grid = transform_grid(items);
            Params {
                tiles_x: grid[0],
                zblocks: tile_rows,
                tile_cols,
                tile_plane: gemm.h_in * gemm.w_in / 4,
                sample_plane: sample_rows * gemm.w_in / 4,
                wsets: 1,
                ..Params::of(&spec, batch, (a_len, b_len), 0, 0, 0)
            }
        };
        let dummy = ctx.dummy()?;
        let in_params = ctx.uniform(
            &format!("{label} input transform params"),
            &params(spec.c_in().saturating_mul(quads)),
        )?;
        let out_params = ctx.uniform(
            &format!("{label} output transform params"),
            &Params {
                site,
                threshold,
                scale,
                ..params(spec.c_out.saturating_mul(quads))
            },
        )?;
        let in_pipeline = ctx.pipeline(
            "winograd input",
            &spec.winograd_input_source(&t, textures)?,
        )?;
        let mut own_textures = None;
        // The residual, copied into texture b beside the inputs' copies where the output
        // transform reads it there (the input transform, without a skip, leaves b alone).
        let residual_texture = io.residual.filter(|_| spec.residual_texture(textures));
        let residual_buffer = || io.residual.unwrap_or(dummy).buffer.as_entire_binding();
        let (copies, [a_binding, b_binding], residual_binding) = if textures.sums {
            let floats = (batch.len(batch.a, a_len), batch.len(batch.b, b_len));
            let residual_floats = batch.len(batch.residual, spec.out_len());
            let b_floats = residual_texture.map_or(floats.1, |_| floats.1.max(residual_floats));
            let inputs = InputTextures::lent_or_own(io.textures, &mut own_textures, ctx, (floats.0, b_floats))?;
            let (mut copies, bindings) = inputs.bind(ctx, label, io.a, io.b, batch, floats)?;
            let residual_binding = match residual_texture {
                Some(r) => {
                    let per_sample = batch.residual.then_some(batch.samples);
                    copies.push(InputCopy::new(label, r, &inputs.b, residual_floats, per_sample)?);
                    wgpu::BindingResource::TextureView(&inputs.b.view)
                }
                None => residual_buffer(),
            };
            (copies, bindings, residual_binding)
        } else {
            (
                Vec::new(),
                [
                    io.a.buffer.as_entire_binding(),
                    io.b.unwrap_or(dummy).buffer.as_entire_binding(),
                ],
                residual_buffer(),
            )
        };
        let input = TransformDispatch {
            bind_group: ctx.bind_group(
                &format!("{label} input transform"),
                &in_pipeline,
                &[
                    in_params.as_entire_binding(),
                    a_binding,
                    b_binding,
                    scratch.input.binding(),
                ],
            )?,
            pipeline: in_pipeline,
            grid: transform_grid(spec.c_in().saturating_mul(quads)),
        };
        let out_pipeline = ctx.pipeline(
            "winograd output",
            &spec.winograd_output_source(&t, textures)?,
        )?;
        let output = TransformDispatch {
            bind_group: ctx.bind_group(
                &format!("{label} output transform"),
                &out_pipeline,
                &[
                    out_params.as_entire_binding(),
                    io.pass_info.as_entire_binding(),
                    scratch.sums.binding(),
                    weights.bias.buffer.as_entire_binding(),
                    residual_binding,
                    io.dst.buffer.as_entire_binding(),
                ],
            )?,
            pipeline: out_pipeline,
            grid: transform_grid(spec.c_out.saturating_mul(quads)),
        };
        let max = ctx.limits().max_compute_workgroups_per_dimension;
        for grid in [input.grid, output.grid] {
            check_dispatch(label, [grid[0], grid[1], batch.samples], max)?;
        }
        let block_rows = (geometry.path != ConvPath::Tiled).then(|| gemm.layout(geometry).rows);
        Ok(Self {
            #[cfg(any(test, feature = "internals"))]
            spec,
            direct,
            winograd: Some(Box::new(WinogradStages {
                input,
                output,
                taps,
                samples: batch.samples.max(1),
                sample_rows,
                block_rows,
                lone_gemm,
                gemm_flops: lone.flops() * u64::from(taps),
            })),
            copies,
            uniform_bytes: gemm_uniform + in_params.size() + out_params.size(),
        })
    }

    /// The direct kernel for `spec` over `batch` with packed `weights` and a bias, reading
    /// `a` as its input a and the rest of `io`, writing `io.dst` or the texture `out`;
    /// `wsets` weight sets (1 but for a GEMM). The pipeline is `kernel`'s (the same conv, or
    /// for a Winograd GEMM the one-sample GEMM, whose blocks of rows are a sample's: a conv
    /// of other rows alone, it runs `spec`'s parameters). With the copies of its inputs
    /// into textures where it reads them there, and the bytes of its uniform.
    #[allow(clippy::too_many_arguments)]
    fn direct(
        ctx: &GpuContext,
        label: &str,
        (spec, kernel): (&Conv2dSpec, &Conv2dSpec),
        (weights, bias): (&PackedWeights, &StorageBuffer),
        a: SourceA<'_>,
        io: &Conv2dIo<'_>,
        batch: ConvBatch,
        wsets: u32,
        out: Option<&TexelTexture>,
    ) -> Result<(DirectDispatch, Vec<InputCopy>, u64)> {
        let geometry = ctx.conv_geometry();
        let (h_a, w_a) = spec.a_size();
        let a_len = match a {
            SourceA::Buffer(_) => elements(&[spec.c_a, h_a, w_a]),
            // A Winograd GEMM's samples are the transformed input's padded blocks.
            SourceA::Texture(_) | SourceA::Transformed(_) => {
                winograd::block_floats(elements(&[spec.c_a, h_a, w_a]))
            }
        };
        let b_len = elements(&[spec.c_b, spec.h_in, spec.w_in]);
        let layout = spec.layout(geometry);
        let zblocks = layout.workgroups[2];
        let samples_z = zblocks.saturating_mul(batch.samples);
        let rows = match geometry.path {
            ConvPath::Tiled => layout.workgroups[1],
            _ => spec.out_size().0.div_ceil(kernel.layout(geometry).rows),
        };
        let dispatch = [layout.workgroups[0], rows, samples_z];
        // The packed weights' row: groups of lane channels, or vec4s for the tiled path.
        let groups = match geometry.path {
            ConvPath::Tiled => packed_shape(spec.c_out, spec.c_in(), spec.k, geometry).1 / 4,
            _ => groups(spec.c_out, geometry.lanes),
        };
        check_dispatch(label, dispatch, ctx.limits().max_compute_workgroups_per_dimension)?;
        let (site, threshold, scale) = dropout_params(spec)?;
        let params = Params {
            site,
            threshold,
            scale,
            wsets,
            ..Params::of(
                spec,
                batch,
                (a_len, b_len),
                groups,
                dispatch[0],
                zblocks,
            )
        };
        let params = Params {
            wtex_shift: match weights {
                PackedWeights::Texture(t) => t.width.trailing_zeros(),
                PackedWeights::Storage(_) | PackedWeights::HalfStorage(_) => 0,
            },
            ..params
        };
        let half = matches!(weights, PackedWeights::HalfStorage(_));
        let transformed = matches!(a, SourceA::Transformed(_));
        let pipeline = ctx.pipeline(
            "conv2d",
            &kernel.source_full(geometry, half, out.is_some(), transformed)?,
        )?;
        let params = ctx.uniform(&format!("{label} params"), &params)?;
        let dummy = ctx.dummy()?;
        let (a_floats, b_floats) = (batch.len(batch.a, a_len), batch.len(batch.b, b_len));
        let mut own = None;
        let textures = spec.input_textures(geometry) && !transformed;
        let (copies, [a_binding, b_binding]) = match a {
            SourceA::Texture(t) if textures => (
                Vec::new(),
                [
                    wgpu::BindingResource::TextureView(&t.view),
                    wgpu::BindingResource::TextureView(&ctx.dummy_texture()?.view),
                ],
            ),
            SourceA::Buffer(a) if textures => {
                let floats = (a_floats, b_floats);
                InputTextures::lent_or_own(io.textures, &mut own, ctx, floats)?
                    .bind(ctx, label, a, io.b, batch, floats)?
            }
            SourceA::Buffer(a) | SourceA::Transformed(a) => (
                Vec::new(),
                [
                    a.buffer.as_entire_binding(),
                    io.b.unwrap_or(dummy).buffer.as_entire_binding(),
                ],
            ),
            SourceA::Texture(_) => {
                return Err(Error::internal(
                    format!("`{label}`"),
                    "a texture input for a conv that reads buffers",
                ))
            }
        };
        let bind_group = ctx.bind_group(
            label,
            &pipeline,
            &[
                params.as_entire_binding(),
                io.pass_info.as_entire_binding(),
                a_binding,
                b_binding,
                weights.binding(),
                bias.buffer.as_entire_binding(),
                io.residual.unwrap_or(dummy).buffer.as_entire_binding(),
                match out {
                    Some(t) => wgpu::BindingResource::TextureView(&t.view),
                    None => io.dst.buffer.as_entire_binding(),
                },
            ],
        )?;
        Ok((
            DirectDispatch {
                pipeline,
                bind_group,
                dispatch,
                zblocks,
                samples: batch.samples,
            },
            copies,
            params.size(),
        ))
    }

    /// The samples of its batch.
    fn samples(&self) -> u32 {
        self.winograd.as_ref().map_or(self.direct.samples, |w| w.samples)
    }

    /// Bytes of its parameter uniforms (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.uniform_bytes
    }

    /// Records every sample of its batch.
    #[cfg(any(test, feature = "internals"))]
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.encode_samples(pass, u32::MAX);
    }

    /// Whether it copies its inputs into textures before it runs ([`Conv2d::encode_inputs`]).
    pub fn copies_inputs(&self) -> bool {
        !self.copies.is_empty()
    }

    /// Records the copies of its inputs into their textures for the first `n` samples of its
    /// batch (nothing where it reads buffers), outside any compute pass and before
    /// [`Conv2d::encode_samples`].
    pub fn encode_inputs(&self, enc: &mut wgpu::CommandEncoder, n: u32) {
        let n = n.clamp(1, self.samples());
        for c in &self.copies {
            c.encode(enc, n);
        }
    }

    /// Records the first `n` samples of its batch (all of them where `n` is larger): the
    /// last batch of a prediction may be partial.
    pub fn encode_samples(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        for stage in 0..self.stages().len() {
            self.encode_stage(pass, stage, n);
        }
    }

    /// The dispatches it records, by name: the conv, or a Winograd conv's input transform,
    /// GEMM and output transform (`bench --profile` times each).
    pub fn stages(&self) -> &'static [&'static str] {
        match self.winograd {
            None => &["conv"],
            Some(_) => &["input transform", "gemm", "output transform"],
        }
    }

    /// The FLOPs stage `stage` of [`Conv2d::stages`] computes per sample where the conv has
    /// several stages and that one is multiply-adds (a Winograd conv's GEMM); None for the
    /// transforms and for a direct conv (its op's FLOPs are its one stage's).
    #[cfg_attr(any(target_arch = "wasm32", not(feature = "diagnostics")), allow(dead_code))]
    pub fn stage_flops(&self, stage: usize) -> Option<u64> {
        match (&self.winograd, stage) {
            (Some(w), 1) => Some(w.gemm_flops),
            _ => None,
        }
    }

    /// Records stage `stage` of [`Conv2d::stages`] for the first `n` samples of its batch.
    pub fn encode_stage(&self, pass: &mut wgpu::ComputePass<'_>, stage: usize, n: u32) {
        let Some(w) = &self.winograd else {
            return self.direct.encode(pass, n);
        };
        let n = n.clamp(1, self.samples());
        match stage {
            0 => w.input.encode(pass, n),
            1 => match &w.lone_gemm {
                Some((lone, rows)) if n == 1 => lone.encode_rows(pass, *rows, w.taps),
                // The blocks of rows that hold the first n samples' tiles (encode_rows clamps
                // to the whole grid).
                _ => {
                    let rows = w.block_rows.map_or(u32::MAX, |r| (n * w.sample_rows).div_ceil(r));
                    self.direct.encode_rows(pass, rows, w.taps)
                }
            },
            _ => w.output.encode(pass, n),
        }
    }
}

/// Refuses a dispatch past the device's workgroups per dimension.
fn check_dispatch(label: &str, dispatch: [u32; 3], max: u32) -> Result<()> {
    if let Some(&d) = dispatch.iter().find(|&&d| d > max) {
        return Err(Error::DeviceLimit {
            what: format!("`{label}` dispatch {dispatch:?}"),
            requested: u64::from(d),
            limit: u64::from(max),
            unit: "workgroups",
            limit_name: "max_compute_workgroups_per_dimension",
        });
    }
    Ok(())
}

/// The dropout's site, threshold and keep scale (0, 0, 1 without dropout).
fn dropout_params(spec: &Conv2dSpec) -> Result<(u32, u32, f32)> {
    Ok(match spec.dropout {
        Some(d) => (d.site, drop_threshold(d.p)?, keep_scale(d.p)),
        None => (0, 0, 1.0),
    })
}

impl Params {
    /// The parameters of `spec` over `batch` (input a and b of `lens` elements a sample) with
    /// `groups` packed weight columns, `tiles_x` workgroups along x and `zblocks` along z a
    /// sample; no dropout (the caller sets it), one weight set, no tile columns.
    fn of(
        spec: &Conv2dSpec,
        batch: ConvBatch,
        (a_len, b_len): (usize, usize),
        groups: u32,
        tiles_x: u32,
        zblocks: u32,
    ) -> Self {
        let (h_a, w_a) = spec.a_size();
        let (h_out, w_out) = spec.out_size();
        Params {
            c_a: spec.c_a,
            c_in: spec.c_in(),
            h_in: spec.h_in,
            w_in: spec.w_in,
            h_a,
            w_a,
            c_out: spec.c_out,
            groups,
            h_out,
            w_out,
            tiles_x,
            act: spec.act.code(),
            dropout: match spec.dropout.map(|d| d.mode) {
                None => 0,
                Some(DropoutMode::Element) => 1,
                Some(DropoutMode::Channel) => 2,
            },
            residual: u32::from(spec.residual),
            site: 0,
            threshold: 0,
            scale: 1.0,
            a_sample: batch.stride(batch.a, a_len),
            b_sample: batch.stride(batch.b, b_len),
            r_sample: batch.stride(batch.residual, spec.out_len()),
            zblocks,
            wtex_shift: 0,
            wsets: 1,
            tile_cols: 0,
            tile_plane: 0,
            sample_plane: 0,
        }
    }
}

/// The CPU definition of the kernel (f32 inputs, f64 accumulation per output).
#[cfg(any(test, feature = "internals"))]
pub fn reference(
    spec: &Conv2dSpec,
    a: &[f32],
    b: &[f32],
    oihw: &[f32],
    bias: &[f32],
    residual: &[f32],
    pass: crate::kernels::PassInfo,
) -> Result<Vec<f32>> {
    spec.validate()?;
    let threshold = spec.dropout.map(|d| drop_threshold(d.p)).transpose()?;
    let (h_a, w_a) = spec.a_size();
    let (h_out, w_out) = spec.out_size();
    let (k, s, pad) = (spec.k as i64, spec.stride as i64, spec.pad as i64);
    let (h_in, w_in) = (spec.h_in as i64, spec.w_in as i64);
    let fold = |i: i64, n: i64| -> Option<i64> {
        match spec.padding {
            Padding::Zero => (0..n).contains(&i).then_some(i),
            Padding::Reflect => {
                let r = i.abs();
                Some(if r >= n { 2 * (n - 1) - r } else { r })
            }
        }
    };
    let input = |ci: u32, iy: i64, ix: i64| -> f32 {
        if ci < spec.c_a {
            let (y, x) = if spec.upsample {
                (iy / 2, ix / 2)
            } else {
                (iy, ix)
            };
            a[(ci as usize * h_a as usize + y as usize) * w_a as usize + x as usize]
        } else {
            let c = (ci - spec.c_a) as usize;
            b[(c * h_in as usize + iy as usize) * w_in as usize + ix as usize]
        }
    };
    let seed = u64::from(pass.seed_lo) | (u64::from(pass.seed_hi) << 32);
    let c_in = spec.c_in();
    let mut out = vec![0.0f32; spec.out_len()];
    for co in 0..spec.c_out {
        for oy in 0..h_out as i64 {
            for ox in 0..w_out as i64 {
                let mut sum = f64::from(bias[co as usize]);
                for ci in 0..c_in {
                    for ky in 0..k {
                        let Some(iy) = fold(oy * s + ky - pad, h_in) else {
                            continue;
                        };
                        for kx in 0..k {
                            let Some(ix) = fold(ox * s + kx - pad, w_in) else {
                                continue;
                            };
                            let w = oihw[((co * c_in + ci) as usize * k as usize + ky as usize)
                                * k as usize
                                + kx as usize];
                            sum += f64::from(w) * f64::from(input(ci, iy, ix));
                        }
                    }
                }
                let e = (co as usize * h_out as usize + oy as usize) * w_out as usize + ox as usize;
                let mut v = sum as f32;
                if spec.residual {
                    v += residual[e];
                }
                v = match spec.act {
                    Activation::None => v,
                    Activation::Relu => v.max(0.0),
                    Activation::Elu => {
                        if v > 0.0 {
                            v
                        } else {
                            v.exp() - 1.0
                        }
                    }
                };
                if let Some(d) = spec.dropout {
                    let element = match d.mode {
                        DropoutMode::Element => e as u32,
                        DropoutMode::Channel => co,
                    };
                    v = if crate::kernels::philox::keep(seed, d.site, pass.index, element, threshold.unwrap_or(0)) {
                        v * keep_scale(d.p)
                    } else {
                        0.0
                    };
                }
                out[e] = v;
            }
        }
    }
    Ok(out)
}
