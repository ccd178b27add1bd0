// What the conv kernels (conv2d.wgsl, conv2d_tiled.wgsl, winograd_input.wgsl,
// winograd_output.wgsl) share: their parameters (`Params`
// in src/kernels/conv2d.rs), the padding fold and the fused epilogue. The kernel including
// it declares the bindings `params` and `pass_info`, the constants REFLECT and DROPOUT, and
// `residual_at(sample, e)`, element e of sample `sample`'s residual.

struct Params {
    c_a: u32,
    c_in: u32,
    h_in: u32,
    w_in: u32,
    h_a: u32,
    w_a: u32,
    c_out: u32,
    // conv2d: groups of LANE_CH output channels; tiled: vec4s of one packed weight row.
    groups: u32,
    h_out: u32,
    w_out: u32,
    // Workgroups along x.
    tiles_x: u32,
    // 0 none, 1 relu, 2 elu
    act: u32,
    // 0 none, 1 element, 2 channel
    dropout: u32,
    residual: u32,
    site: u32,
    threshold: u32,
    scale: f32,
    // Elements between two samples of src_a, src_b and residual: 0 where all samples of a
    // batch read one tensor (of the deterministic prefix).
    a_sample: u32,
    b_sample: u32,
    r_sample: u32,
    // Workgroups along z per sample (conv2d: blocks of channel groups; tiled: blocks of BN
    // output channels).
    zblocks: u32,
    // log2 of the weight texture's width (conv2d with WTEX).
    wtex_shift: u32,
    // Weight sets: of the n wsets samples dispatched, sample s reads set s / n (a Winograd
    // conv's GEMM, one set per transformed tap, its samples tap by tap; 1 for every other
    // conv).
    wsets: u32,
    // The Winograd transforms: tile columns (a multiple of 4); vec4s between two channels of
    // the transformed input and of the sums (the GEMM's image: every sample's grid, one under
    // the other); and between two samples' grids in it (at least tile rows x tile columns /
    // 4: Conv2dSpec::winograd_gemm pads each to whole rows); 0 elsewhere.
    tile_cols: u32,
    tile_plane: u32,
    sample_plane: u32,
}

// Maps a padded coordinate into 0..n (reflection), or leaves it out of range (zero padding).
fn fold(i: i32, n: i32) -> i32 {
    if (REFLECT == 1u) {
        var r = abs(i);
        if (r >= n) {
            r = 2 * (n - 1) - r;
        }
        return r;
    }
    return i;
}

// Residual, activation and dropout of output element `e` (the flat NCHW index within one
// sample) of channel `co` of batch sample `sample`, whose conv sum plus bias is `x`. Dropout
// follows docs/specification.md section 4: element index = e (channel mode: co), counter (element, site,
// pass, 0), the sample's pass being pass_info.index + sample.
fn fused(e: u32, co: u32, sample: u32, x: f32) -> f32 {
    var v = x;
    if (params.residual == 1u) {
        v = v + residual_at(sample, e);
    }
    return activate_and_drop(e, co, sample, v);
}

// Activation `act` (as params.act: 0 none, 1 ReLU, 2 ELU) of one value; a constant `act`
// compiles only its own.
fn activation(act: u32, x: f32) -> f32 {
    if (act == 1u) {
        return max(x, 0.0);
    } else if (act == 2u) {
        return select(exp(x) - 1.0, x, x > 0.0);
    }
    return x;
}

// The activation and dropout of `fused`, on the sum with the residual already added.
fn activate_and_drop(e: u32, co: u32, sample: u32, x: f32) -> f32 {
    return drop_out(e, co, sample, activation(params.act, x));
}

// The dropout of `fused`, on the activated value.
fn drop_out(e: u32, co: u32, sample: u32, x: f32) -> f32 {
    var v = x;
    if (DROPOUT == 1u && params.dropout != 0u) {
        let element = select(e, co, params.dropout == 2u);
        let key = vec2<u32>(pass_info.seed_lo, pass_info.seed_hi);
        if (philox_keep(element, params.site, pass_info.index + sample, key, params.threshold)) {
            v = v * params.scale;
        } else {
            v = 0.0;
        }
    }
    return v;
}
