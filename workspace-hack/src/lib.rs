//! No code: the dependencies in `Cargo.toml` make a one-package build share the workspace's build.
