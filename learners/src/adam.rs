//! The optimiser every backend uses: Adam (Kingma & Ba 2015) without weight decay,
//! with the same constants everywhere, so the backends' loss curves can agree.

/// First-moment decay.
pub const BETA1: f64 = 0.9;
/// Second-moment decay.
pub const BETA2: f64 = 0.999;
/// Added to √v̂ (PyTorch's placement and value; burn's default differs, so it is set).
pub const EPSILON: f64 = 1e-8;
