//! `cargo xtask setup-onnxruntime`: onnxruntime for the `ort` backend, from PyPI's
//! `onnxruntime` wheel (CPU), fetched with pip into the cache outside the clone. The
//! `ort` crate loads it at run time (`load-dynamic`) from `ORT_DYLIB_PATH`; nothing is
//! downloaded at build time.

use std::path::{Path, PathBuf};

use anyhow::ensure;

use crate::wheels::{self, Wheel};

/// The onnxruntime release `ort` 2.0.0-rc.15 (API 31) runs against.
pub const ONNXRUNTIME_VERSION: &str = "1.32.0";

const WHEEL: Wheel = Wheel {
    requirement: "onnxruntime==1.32.0",
    file: "onnxruntime-1.32.0-cp311-cp311-manylinux_2_28_x86_64.whl",
    sha256: "5a34fc4dfeb5a7b4a74c95dcba1e773d722abda720b474edf1b0c419dc6d163d",
};

const LIBRARY: &str = "libonnxruntime.so.1.32.0";

/// Fetches (or reuses) onnxruntime and prints the `export` line on stdout.
pub fn setup(cache: Option<PathBuf>) -> anyhow::Result<()> {
    wheels::print_exports(&environment(cache)?);
    Ok(())
}

/// Fetches (or reuses) onnxruntime; the variables a run of the ort backend needs.
pub fn environment(cache: Option<PathBuf>) -> anyhow::Result<Vec<(&'static str, String)>> {
    let cache = match cache {
        Some(dir) => dir,
        None => imost_core::cache::dir()?,
    };
    let target = cache.join(format!("onnxruntime-{ONNXRUNTIME_VERSION}"));
    if target.join(".complete").exists() {
        eprintln!("setup-onnxruntime: reusing {}", target.display());
    } else {
        install(&cache, &target)?;
    }
    Ok(vec![("ORT_DYLIB_PATH", target.join(LIBRARY).display().to_string())])
}

fn install(cache: &Path, target: &Path) -> anyhow::Result<()> {
    let paths = wheels::fetch(cache, &[WHEEL])?;
    let library = wheels::read_member(&paths[0], &format!("onnxruntime/capi/{LIBRARY}"))?;
    ensure!(library.starts_with(b"\x7fELF"), "{LIBRARY} in {} is not a shared library", WHEEL.file);
    // Staged, then renamed: a half-done set-up is never used.
    let staging = target.with_extension("partial");
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(&staging)?;
    std::fs::write(staging.join(LIBRARY), library)?;
    std::fs::write(staging.join(".complete"), ONNXRUNTIME_VERSION)?;
    let _ = std::fs::remove_dir_all(target);
    std::fs::rename(&staging, target)?;
    eprintln!("setup-onnxruntime: onnxruntime {ONNXRUNTIME_VERSION} (CPU) in {}", target.display());
    Ok(())
}
