//! Links Debian's OpenBLAS for Clarabel's SDP support.
//!
//! Clarabel's `sdp-openblas` feature downloads and builds OpenBLAS, which fails offline; instead we
//! enable `blas-src`/`lapack-src` without a provider and link the system library
//! (`apt-get install -y libopenblas-dev`).
fn main() {
    println!("cargo:rustc-link-lib=dylib=openblas");
    println!("cargo:rerun-if-changed=build.rs");
}
