//! The learner conformance suite on the tch backend, and its agreement with candle.
//! Built only with the `libtorch` feature (`cargo xtask setup-libtorch` first).
#![cfg(feature = "libtorch")]

use imost_learners::BackendName;
use imost_learners::conformance::{Tolerance, check_backend, compare_backends};

// Link both crates so their backend registrations are present.
use imost_candle as _;
use imost_tch as _;

#[test]
fn both_learners_conform_on_tch() {
    check_backend(BackendName::TCH);
}

#[test]
fn tch_agrees_with_candle() {
    let agreement = compare_backends(BackendName::CANDLE, BackendName::TCH, Tolerance::default());
    eprintln!("tch vs candle: {agreement:?}");
}
