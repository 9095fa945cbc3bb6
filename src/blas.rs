//! The process's BLAS set-up, which the numerical core leaves to its caller.

/// Runs OpenBLAS on one thread. Its worker threads spin while Clarabel factors many tiny dense
/// blocks: they burn the other core without shortening a solve, and the service already runs one
/// synthesis per solver thread. Call it once, before the first solve.
pub fn single_threaded() {
    extern "C" {
        fn openblas_set_num_threads(n: std::os::raw::c_int);
    }
    // SAFETY: a plain setter exported by the OpenBLAS that pdc-core links; it takes an int.
    unsafe { openblas_set_num_threads(1) }
}
