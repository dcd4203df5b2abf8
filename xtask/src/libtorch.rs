//! `cargo xtask setup-libtorch`: libtorch for the `tch` backend, from PyPI's `torch`
//! wheel, fetched with pip into a cache outside the clone and unpacked into a folder
//! `LIBTORCH` can point at.
//!
//! Only the CPU half of the wheel is kept: `libtorch_cpu.so`, `libc10.so`, the
//! bundled `libgomp` and the headers. `libtorch_cpu.so` still links the CUDA runtime
//! and CUPTI, so those two libraries come from NVIDIA's `nvidia-cuda-runtime-cu12` and
//! `nvidia-cuda-cupti-cu12` wheels (the versions torch pins). The wheel's
//! `libtorch.so` is a shim that also pulls in `libtorch_cuda.so` (a gigabyte); the
//! CPU build needs none of it, so `libtorch.so` is linked to `libtorch_cpu.so` instead.
//!
//! Versions: tch 0.22 / torch 2.9.0. burn 0.22 (the burn backend) carries an optional
//! `burn-tch` → `torch-sys 0.22`, and Cargo allows one `links = "tch"` crate per lock
//! file, so the workspace cannot take tch 0.26 / torch 2.13 while it has burn 0.22.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, ensure};

use crate::wheels::{self, Wheel};

/// The libtorch version tch 0.22's torch-sys expects.
pub const TORCH_VERSION: &str = "2.9.0";

/// The wheels, as PyPI serves them.
const WHEELS: [Wheel; 3] = [
    Wheel {
        requirement: "torch==2.9.0",
        file: "torch-2.9.0-cp311-cp311-manylinux_2_28_x86_64.whl",
        sha256: "51de31219c97c51cf4bf2be94d622e3deb5dcc526c6dc00e97c17eaec0fc1d67",
    },
    Wheel {
        requirement: "nvidia-cuda-runtime-cu12==12.8.90",
        file: "nvidia_cuda_runtime_cu12-12.8.90-py3-none-manylinux2014_x86_64.manylinux_2_17_x86_64.whl",
        sha256: "adade8dcbd0edf427b7204d480d6066d33902cab2a4707dcfc48a2d0fd44ab90",
    },
    Wheel {
        requirement: "nvidia-cuda-cupti-cu12==12.8.90",
        file: "nvidia_cuda_cupti_cu12-12.8.90-py3-none-manylinux2014_x86_64.manylinux_2_17_x86_64.whl",
        sha256: "ea0cb07ebda26bb9b29ba82cda34849e73c166c18162d3913575b0c9db9a6182",
    },
];

/// Files taken from each wheel: (path in the wheel, name in `lib/`).
const LIBRARIES: [(usize, &str, &str); 5] = [
    (0, "torch/lib/libtorch_cpu.so", "libtorch_cpu.so"),
    (0, "torch/lib/libc10.so", "libc10.so"),
    (0, "torch/lib/libgomp.so.1", "libgomp.so.1"),
    (1, "nvidia/cuda_runtime/lib/libcudart.so.12", "libcudart.so.12"),
    (2, "nvidia/cuda_cupti/lib/libcupti.so.12", "libcupti.so.12"),
];

/// Fetches (or reuses) libtorch and prints the environment to export on stdout.
pub fn setup(cache: Option<PathBuf>) -> anyhow::Result<()> {
    wheels::print_exports(&environment(cache)?);
    Ok(())
}

/// Fetches (or reuses) libtorch; the variables a build and run of the tch backend need.
pub fn environment(cache: Option<PathBuf>) -> anyhow::Result<Vec<(&'static str, String)>> {
    let cache = match cache {
        Some(dir) => dir,
        None => imost_core::cache::dir()?,
    };
    let target = cache.join(format!("libtorch-{TORCH_VERSION}-cpu"));
    let marker = target.join(".complete");
    if marker.exists() {
        eprintln!("setup-libtorch: reusing {}", target.display());
    } else {
        install(&cache, &target)?;
        std::fs::write(&marker, TORCH_VERSION)?;
    }
    let lib = target.join("lib").display().to_string();
    let library_path = match std::env::var("LD_LIBRARY_PATH") {
        Ok(existing) if !existing.is_empty() && !existing.split(':').any(|p| p == lib) => format!("{lib}:{existing}"),
        Ok(existing) if !existing.is_empty() => existing,
        _ => lib,
    };
    Ok(vec![("LIBTORCH", target.display().to_string()), ("LD_LIBRARY_PATH", library_path)])
}

fn install(cache: &Path, target: &Path) -> anyhow::Result<()> {
    let paths = wheels::fetch(cache, &WHEELS)?;

    // Unpack into a fresh folder beside the target, then rename: a half-done set-up is never used.
    let staging = target.with_extension("partial");
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(staging.join("lib"))?;
    let mut torch = zip::ZipArchive::new(std::fs::File::open(&paths[0])?).context("reading the torch wheel")?;
    let mut headers = 0usize;
    for i in 0..torch.len() {
        let mut entry = torch.by_index(i)?;
        let Some(name) = entry.enclosed_name() else { continue };
        let Ok(relative) = name.strip_prefix("torch/include") else { continue };
        if entry.is_dir() {
            continue;
        }
        let out = staging.join("include").join(relative);
        std::fs::create_dir_all(out.parent().context("header path")?)?;
        std::io::copy(&mut entry, &mut std::fs::File::create(&out)?)?;
        headers += 1;
    }
    ensure!(headers > 1000, "the torch wheel held only {headers} headers");
    for (wheel, inside, name) in LIBRARIES {
        std::fs::write(staging.join("lib").join(name), wheels::read_member(&paths[wheel], inside)?)?;
    }
    let lib = staging.join("lib");
    std::os::unix::fs::symlink("libtorch_cpu.so", lib.join("libtorch.so"))?;
    std::os::unix::fs::symlink("libgomp.so.1", lib.join("libgomp.so"))?;
    std::fs::write(staging.join("build-version"), TORCH_VERSION)?;
    let _ = std::fs::remove_dir_all(target);
    std::fs::rename(&staging, target)?;
    eprintln!("setup-libtorch: libtorch {TORCH_VERSION} (CPU) in {} ({headers} headers)", target.display());
    Ok(())
}
