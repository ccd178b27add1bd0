//! One file per WGSL kernel: its uniform struct (mirroring the WGSL struct field by field), its
//! pipeline and bind group, an `encode` method, and `reference`, the CPU definition the shader
//! must match. Kernels know nothing of the network; the graph module strings them together.

/// Declares a uniform struct that a WGSL struct mirrors field by field: `#[repr(C)]`, Pod,
/// and `host_layout()` (its size and the offsets of its named fields) for the test that
/// checks the two layouts agree (naga's layouter on the WGSL side).
macro_rules! uniform_struct {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $($fvis:vis $field:ident : $ty:ty),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name {
            $($fvis $field: $ty),*
        }

        impl $name {
            /// Size in bytes and (field, offset) of every field whose name does not start with
            /// `_` (padding).
            #[allow(dead_code)]
            pub(crate) fn host_layout() -> crate::kernels::HostLayout {
                crate::kernels::HostLayout {
                    size: std::mem::size_of::<Self>(),
                    fields: [$((stringify!($field), std::mem::offset_of!(Self, $field))),*]
                        .into_iter()
                        .filter(|(name, _)| !name.starts_with('_'))
                        .collect(),
                }
            }
        }
    };
}

pub mod conv2d;
pub mod dropout;
pub mod finalize;
pub mod head;
pub mod maxpool;
pub mod philox;
pub mod preprocess;
pub mod template;
pub mod winograd;
pub mod welford_update;

uniform_struct! {
    /// The per-pass uniform every stochastic kernel reads (WGSL `PassInfo`): the pass index used
    /// by the RNG, the 1-based count k used by Welford, and the seed, all of the first sample of
    /// a batch, and how many samples of the batch are real passes (the last batch of a
    /// prediction may be partial). Sample s of a batch is pass `index + s`, Welford count
    /// `count + s`. Before each batch the executor copies the next entry of a table of these
    /// into the one bound buffer, so bind groups never change and all M passes go into one
    /// submission.
    #[derive(Debug, Default, PartialEq, Eq)]
    pub struct PassInfo {
        pub index: u32,
        pub count: u32,
        pub seed_lo: u32,
        pub seed_hi: u32,
        pub samples: u32,
        pub _pad: [u32; 3],
    }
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
            samples: 1,
            _pad: [0; 3],
        }
    }
}

/// A host struct's layout: its size and its named fields' offsets, in bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HostLayout {
    pub size: usize,
    pub fields: Vec<(&'static str, usize)>,
}

/// Every uniform the kernels bind, by (shader stem, WGSL struct name), with the layout of the
/// Rust struct that fills it.
#[cfg(any(test, feature = "internals"))]
pub fn uniform_layouts() -> Vec<(&'static str, &'static str, HostLayout)> {
    vec![
        ("conv2d", "Params", conv2d::Params::host_layout()),
        ("conv2d", "PassInfo", PassInfo::host_layout()),
        ("finalize", "Params", finalize::Params::host_layout()),
        ("head", "Params", head::Params::host_layout()),
        ("head", "PassInfo", PassInfo::host_layout()),
        ("maxpool", "Params", maxpool::Params::host_layout()),
        ("dropout", "Params", dropout::Params::host_layout()),
        ("dropout", "PassInfo", PassInfo::host_layout()),
        ("preprocess", "Params", preprocess::Params::host_layout()),
        ("welford_update", "Params", welford_update::Params::host_layout()),
        ("welford_update", "PassInfo", PassInfo::host_layout()),
        ("philox_fill", "Params", philox::FillParams::host_layout()),
        ("dropout_mask", "Params", philox::MaskParams::host_layout()),
    ]
}

/// Size of one [`PassInfo`] in bytes (a multiple of the copy alignment).
pub const PASS_INFO_BYTES: u64 = std::mem::size_of::<PassInfo>() as u64;

/// Invocations per workgroup of every 1-D kernel (preprocess, maxpool, dropout, head,
/// finalize, welford_update, philox_fill): filled into shaders/common/grid.wgsl as `WG`.
pub const WORKGROUP_1D: u32 = 64;

/// shaders/common/pass_info.wgsl: the WGSL twin of [`PassInfo`], pasted into every shader that
/// binds it.
pub(crate) const PASS_INFO_WGSL: &str = include_str!("../../shaders/common/pass_info.wgsl");

/// shaders/common/grid.wgsl with [`WORKGROUP_1D`] filled in: `WG` and `flat_index`, the
/// shader's half of [`Dispatch`].
pub(crate) fn grid_wgsl() -> crate::Result<String> {
    template::fill(
        "common/grid.wgsl",
        include_str!("../../shaders/common/grid.wgsl"),
        &[("workgroup", WORKGROUP_1D.to_string())],
    )
}

/// How `work` invocations of a 1-D kernel are laid over a 2-D grid of workgroups of
/// [`WORKGROUP_1D`], since one dimension holds at most the device's
/// `max_compute_workgroups_per_dimension`. The shader recovers the flat index from the
/// dispatch itself (`flat_index` in shaders/common/grid.wgsl: `gid.x + gid.y * groups.x * WG`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dispatch {
    pub groups_x: u32,
    pub groups_y: u32,
}

impl Dispatch {
    /// The grid for `work` invocations of the kernel `what` on a device whose dimensions hold
    /// `max_per_dimension` workgroups; refuses work that not even a square grid holds.
    pub fn new(what: &str, work: u32, max_per_dimension: u32) -> crate::Result<Self> {
        let groups = work.div_ceil(WORKGROUP_1D).max(1);
        let max = max_per_dimension.max(1);
        let groups_x = groups.min(max);
        let groups_y = groups.div_ceil(groups_x);
        if groups_y > max {
            return Err(crate::Error::DeviceLimit {
                what: what.to_string(),
                requested: u64::from(groups),
                limit: u64::from(max) * u64::from(max),
                unit: "workgroups",
                limit_name: "max_compute_workgroups_per_dimension (squared)",
            });
        }
        Ok(Self { groups_x, groups_y })
    }

    /// The grid for `work` invocations on `ctx`'s device.
    pub(crate) fn on(ctx: &crate::GpuContext, what: &str, work: u32) -> crate::Result<Self> {
        Self::new(what, work, ctx.limits().max_compute_workgroups_per_dimension)
    }

    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.dispatch_workgroups(self.groups_x, self.groups_y, 1);
    }
}

/// A 1-D kernel over a batch of samples (maxpool, dropout): its pipeline, bind group and the
/// dispatch of the first n + 1 samples' work, so that a partial batch computes only its
/// samples.
pub(crate) struct BatchedKernel {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    dispatches: Vec<Dispatch>,
    uniform_bytes: u64,
}

impl BatchedKernel {
    /// `kernel` with `per_sample` invocations for each of up to `samples` samples; `params`
    /// is its parameter uniform (counted in [`BatchedKernel::uniform_bytes`]).
    pub(crate) fn new(
        ctx: &crate::GpuContext,
        kernel: &str,
        pipeline: std::sync::Arc<wgpu::ComputePipeline>,
        bind_group: wgpu::BindGroup,
        params: &wgpu::Buffer,
        samples: u32,
        per_sample: u32,
    ) -> crate::Result<Self> {
        let dispatches = (1..=samples)
            .map(|n| Dispatch::on(ctx, kernel, n * per_sample))
            .collect::<crate::Result<Vec<_>>>()?;
        Ok(Self {
            pipeline,
            bind_group,
            dispatches,
            uniform_bytes: params.size(),
        })
    }

    pub(crate) fn uniform_bytes(&self) -> u64 {
        self.uniform_bytes
    }

    /// `n` samples as it records them: at least 1, at most its samples.
    pub(crate) fn clamp(&self, n: u32) -> u32 {
        n.clamp(1, self.dispatches.len() as u32)
    }

    /// Records the work of the first `n` samples (all of them where `n` is larger).
    pub(crate) fn encode_samples(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        let n = self.clamp(n) as usize;
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        self.dispatches[n - 1].encode(pass);
    }
}

/// The number of elements of a tensor of `dims`, computed in usize (u32 products overflow at
/// the widths and sizes the loader accepts); saturates, so a check against it fails cleanly.
pub fn elements(dims: &[u32]) -> usize {
    dims.iter()
        .fold(1usize, |n, &d| n.saturating_mul(d as usize))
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
