//! `cargo xtask`: project tasks that are not part of the product.
//!
//! - `tidy`: the house rules that a compiler does not check (imost-core depends on no
//!   backend, every source file opens with a `//!` line, every crate uses the workspace
//!   lints). The same checks run as a `#[test]`, so `cargo test` enforces them too.
//! - `fetch-textures`: the richer ground textures (Debian's extremetuxracer-data).
//! - `setup-libtorch`: libtorch for the `tch` backend, from PyPI, cached outside the clone.
//! - `bench memories|sim|learners`: IDM insert and sample cost; simulator render speed;
//!   learner step and inference time per backend.

mod libtorch;
mod textures;
mod tidy;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "imost project tasks")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check the house rules (fast; no build).
    Tidy,
    /// Run a benchmark: `memories` (IDM insert and sample against k and d), `sim` (render speed).
    Bench {
        /// Which benchmark.
        #[arg(value_parser = ["memories", "sim"])]
        which: String,
    },
    /// Fetch libtorch (CPU) for the `tch` backend from PyPI with pip, into the cache
    /// ($IMOST_CACHE, else ~/.cache/imost); prints the `export` lines to eval.
    SetupLibtorch {
        /// Cache folder instead of the default.
        #[arg(long)]
        cache: Option<std::path::PathBuf>,
    },
    /// Fetch the richer texture set with apt (never committed).
    FetchTextures {
        /// Where to put the textures, their licence and materials.toml.
        #[arg(long, default_value = "textures-fetched/etr")]
        out: std::path::PathBuf,
    },
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::FetchTextures { out } => textures::fetch(&out),
        Command::SetupLibtorch { cache } => libtorch::setup(cache),
        Command::Bench { which } => {
            let (package, bench) = if which == "sim" { ("imost-sim", "render") } else { ("imost-memories", "idm") };
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
            let status = std::process::Command::new(cargo)
                .current_dir(tidy::workspace_root())
                .args(["bench", "-p", package, "--bench", bench])
                .status()?;
            anyhow::ensure!(status.success(), "the {which} benchmark failed ({status})");
            Ok(())
        }
        Command::Tidy => {
            let problems = tidy::check(&tidy::workspace_root())?;
            if problems.is_empty() {
                println!("tidy: ok");
                Ok(())
            } else {
                for problem in &problems {
                    eprintln!("tidy: {problem}");
                }
                anyhow::bail!("{} house-rule violation(s)", problems.len())
            }
        }
    }
}
