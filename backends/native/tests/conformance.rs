//! The learner conformance suite on the native backend, and its agreement with candle.

use imost_learners::BackendName;
use imost_learners::conformance::{Tolerance, check_backend, compare_backends};

// Links both crates so their backend registrations are present.
use imost_candle as _;
use imost_native as _;

#[test]
fn both_learners_conform_on_native() {
    check_backend(BackendName::NATIVE);
}

#[test]
fn native_agrees_with_candle() {
    let agreement = compare_backends(BackendName::CANDLE, BackendName::NATIVE, Tolerance::default());
    println!("native vs candle: {agreement:?}");
}
