//! Links Debian's OpenBLAS for Clarabel's SDP support, and records the Clarabel version that is
//! built in, for the provenance of every gain table.
//!
//! Clarabel's `sdp-openblas` feature downloads and builds OpenBLAS, which fails offline; instead we
//! enable `blas-src`/`lapack-src` without a provider and link the system library
//! (`apt-get install -y libopenblas-dev`).
use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rustc-link-lib=dylib=openblas");
    println!("cargo:rerun-if-changed=build.rs");
    let lock = lock_file();
    println!("cargo:rerun-if-changed={}", lock.display());
    let text = std::fs::read_to_string(&lock).unwrap_or_else(|e| panic!("{}: {e}", lock.display()));
    let version = locked_version(&text, "clarabel")
        .unwrap_or_else(|| panic!("{}: no clarabel package", lock.display()));
    println!("cargo:rustc-env=PDC_CORE_CLARABEL_VERSION={version}");
}

/// The workspace's `Cargo.lock`: the nearest one above this crate (it is the workspace root's).
fn lock_file() -> PathBuf {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    manifest
        .ancestors()
        .map(|dir: &Path| dir.join("Cargo.lock"))
        .find(|path| path.is_file())
        .expect("a Cargo.lock in this crate's directory or above (cargo writes one on every build)")
}

/// The version of `package` in a lock file (its `[[package]]` entries are `name` then `version`).
fn locked_version(lock: &str, package: &str) -> Option<String> {
    let name = format!("name = \"{package}\"");
    let mut lines = lock.lines();
    while let Some(line) = lines.next() {
        if line.trim() == name {
            let version = lines.next()?.trim().strip_prefix("version = \"")?.strip_suffix('"')?;
            return Some(version.to_string());
        }
    }
    None
}
