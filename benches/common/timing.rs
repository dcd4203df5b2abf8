//! The benches' shared timing: a median of timed calls after untimed warm-up calls.

use std::time::Instant;

/// Median seconds of `runs` calls of `f`, after `warm` untimed ones.
pub fn median(warm: usize, runs: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warm {
        f();
    }
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[runs / 2]
}
