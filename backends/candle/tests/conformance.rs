//! The learner conformance suite on the candle backend.

use imost_learners::BackendName;

// Links the crate so its backend registration is present.
use imost_candle as _;

#[test]
fn both_learners_conform_on_candle() {
    imost_learners::conformance::check_backend(BackendName::CANDLE);
}

#[test]
fn candle_agrees_with_itself_across_the_comparison() {
    let agreement =
        imost_learners::conformance::compare_backends(BackendName::CANDLE, BackendName::CANDLE, Default::default());
    assert_eq!(agreement.max_loss_relative, 0.0, "one backend is bit-identical to itself");
}
