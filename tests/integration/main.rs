//! The integration tests, as one binary (issue 19): linking the whole workspace once
//! instead of once per file saves a full link per area and feature set. Each module is
//! one area; `cargo test --workspace --test integration <module>::` runs one.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod ablation;
mod ablation_stats;
mod backends;
mod checkpoint;
mod cli;
mod common;
mod hostile;
mod pipeline;
mod plugin;
mod predict;
mod resolution;
mod session;
mod slurm;
mod visual_log;
