// The contract of the 1-D kernels with `Dispatch` (src/kernels/mod.rs): WG invocations per
// workgroup (`WORKGROUP_1D`, filled in from Rust), and the workgroups laid over x first, then
// y, since one dimension holds at most the device's `max_compute_workgroups_per_dimension`.
// The row stride is read from the dispatch itself (`num_workgroups`), never assumed.

const WG: u32 = {{ workgroup }}u;

fn flat_index(gid: vec3<u32>, grid: vec3<u32>) -> u32 {
    return gid.x + gid.y * grid.x * WG;
}
