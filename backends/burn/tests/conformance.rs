//! The learner conformance suite on the burn backend, and its agreement with candle.

use imost_learners::BackendName;
use imost_learners::conformance::{Tolerance, check_backend, compare_backends};

// Link both crates so their backend registrations are present.
use imost_burn as _;
use imost_candle as _;

#[test]
fn both_learners_conform_on_burn() {
    check_backend(BackendName::BURN);
}

#[test]
fn burn_agrees_with_candle() {
    let agreement = compare_backends(BackendName::CANDLE, BackendName::BURN, Tolerance::default());
    eprintln!("burn vs candle: {agreement:?}");
}
