// Philox4x32-10 (Salmon et al. 2011, Random123), shared by every kernel that draws dropout
// masks. The Rust twin is src/kernels/philox.rs; docs/specification.md section 4 fixes the
// counter (element, site, pass, 0) and key (seed lo, seed hi).

// The 64-bit product of a and b as (high word, low word). Core WGSL has no 64-bit
// integers, so the high word is built here from 16-bit halves, whose partial products fit in
// 32 bits. On a device with `wgpu::Features::SHADER_INT64`, GpuContext::pipeline replaces
// this function (whole, as it stands here) by one 64-bit multiply (`philox::MUL_INT64` in
// src/kernels/philox.rs): the same bits, and faster on lavapipe.
fn philox_mul(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let t = a0 * b0;
    let u = a1 * b0 + (t >> 16u);
    let w1 = (u & 0xffffu) + a0 * b1;
    return vec2<u32>(a1 * b1 + (u >> 16u) + (w1 >> 16u), a * b);
}

fn philox_round(c: vec4<u32>, k: vec2<u32>) -> vec4<u32> {
    let p0 = philox_mul(0xD2511F53u, c.x);
    let p1 = philox_mul(0xCD9E8D57u, c.z);
    return vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
}

// The ten rounds unrolled by the template (every shader that includes this file is filled by
// it), not looped: lavapipe does not unroll loops, a loop costs mask bookkeeping per trip, and
// straight code lets the compiler drop what the caller never reads (philox_keep reads word 0
// only).
fn philox4x32_10(counter: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    let bump = vec2<u32>(0x9E3779B9u, 0xBB67AE85u);
    var c = counter;
    var k = key;
    //@unroll round < 9
    c = philox_round(c, k);
    k = k + bump;
    //@end
    return philox_round(c, k);
}

// True where the element is kept: dropped iff word 0 < floor(p * 2^32) (`threshold`).
fn philox_keep(element: u32, site: u32, pass_index: u32, key: vec2<u32>, threshold: u32) -> bool {
    let r = philox4x32_10(vec4<u32>(element, site, pass_index, 0u), key);
    return r.x >= threshold;
}
