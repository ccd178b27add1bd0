//! One file per WGSL kernel: its uniform struct (mirroring the WGSL struct field by field), its
//! pipeline and bind group, an `encode` method, and `reference`, the CPU definition the shader
//! must match. Kernels know nothing of the network; the graph module strings them together.

pub mod conv2d;
pub mod finalize;
pub mod head;
pub mod maxpool;
pub mod philox;
pub mod preprocess;
pub mod template;
pub mod welford_update;

/// The per-pass uniform every stochastic kernel reads (WGSL `PassInfo`): the pass index used
/// by the RNG, the 1-based count k used by Welford, and the seed. Before each MC pass the
/// executor copies the next entry of a table of these into the one bound buffer, so bind
/// groups never change and all M passes go into one submission.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PassInfo {
    pub index: u32,
    pub count: u32,
    pub seed_lo: u32,
    pub seed_hi: u32,
}

impl PassInfo {
    /// Pass `index` (0-based) of a prediction with `seed`.
    pub fn new(index: u32, seed: u64) -> Self {
        let key = philox::seed_key(seed);
        Self {
            index,
            count: index + 1,
            seed_lo: key[0],
            seed_hi: key[1],
        }
    }
}

/// Size of one [`PassInfo`] in bytes (a multiple of the copy alignment).
pub const PASS_INFO_BYTES: u64 = std::mem::size_of::<PassInfo>() as u64;

/// How `work` invocations of a 1-D kernel are laid over a 2-D grid of workgroups, since one
/// dimension holds at most 65535 of them. The shader recovers `g = gid.x + gid.y * row_stride`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dispatch {
    pub groups_x: u32,
    pub groups_y: u32,
    pub row_stride: u32,
}

impl Dispatch {
    pub fn new(work: u32, workgroup: u32) -> Self {
        let groups = work.div_ceil(workgroup).max(1);
        let groups_x = groups.min(65535);
        Self {
            groups_x,
            groups_y: groups.div_ceil(groups_x),
            row_stride: groups_x * workgroup,
        }
    }

    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.dispatch_workgroups(self.groups_x, self.groups_y, 1);
    }
}

/// Checks that a buffer holds exactly `expected` f32 elements.
pub(crate) fn check_len(what: &str, got: usize, expected: usize) -> crate::Result<()> {
    if got != expected {
        return Err(crate::Error::shape(
            what,
            format!("{expected} elements"),
            format!("{got}"),
        ));
    }
    Ok(())
}
