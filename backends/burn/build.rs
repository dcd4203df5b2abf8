//! No build step. The script exists so that `libc` is a build dependency of this crate
//! (see `[build-dependencies]` in Cargo.toml): the host then always compiles it with
//! its default features, as the tch and ort feature builds do, and those builds reuse
//! burn instead of compiling it again.

fn main() {}
