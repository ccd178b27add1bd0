// dropout_mask: keep[e] = 1 if element e of (site, pass) survives dropout, else 0, for e < n.
// Used to test the mask statistics and that a mask does not depend on how work is dispatched:
// the workgroup size WG and the elements per invocation PER are template holes.
// Bindings: 0 params (uniform), 1 keep (u32, read_write).
// Dispatch: ceil(n / (WG * PER)) workgroups in x.

{{ philox }}

const WG: u32 = {{ workgroup }};
const PER: u32 = {{ per_invocation }};

struct Params {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    site: u32,
    pass_index: u32,
    threshold: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> keep: array<u32>;

@compute @workgroup_size(WG, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let key = vec2<u32>(params.seed_lo, params.seed_hi);
    for (var j = 0u; j < PER; j = j + 1u) {
        let e = gid.x * PER + j;
        if (e < params.n) {
            keep[e] = select(0u, 1u, philox_keep(e, params.site, params.pass_index, key, params.threshold));
        }
    }
}
