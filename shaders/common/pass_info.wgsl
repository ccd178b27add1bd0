// The per-pass uniform every stochastic kernel binds (`PassInfo` in src/kernels/mod.rs): the
// pass index of the RNG counter, the 1-based Welford count k, and the seed's two halves.

struct PassInfo {
    index: u32,
    count: u32,
    seed_lo: u32,
    seed_hi: u32,
    // Real passes in this batch: sample s is pass index + s, Welford count count + s.
    samples: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}
