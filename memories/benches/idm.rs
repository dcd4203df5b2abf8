//! IDM insert and sample cost against the number of clusters k and channels d.
//!
//! `cargo bench -p imost-memories --bench idm` (or `cargo xtask bench memories`). Each
//! figure is also given as a ratio to one symmetric-KL evaluation at the same d,
//! measured in the same run, and insert time is fitted against k·d by least squares.

use std::hint::black_box;
use std::time::Instant;

use imost_core::Memory;
use imost_core::init::rng_for;
use imost_memories::conformance::synthetic_node;
use imost_memories::divergence::{Gaussian, Reduction, symmetric_kl};
use imost_memories::{Idm, IdmConfig};

const PIXELS_PER_NODE: usize = 1024;

/// A node of group `group` (groups are far apart in the first 8 channels) with `d` channels.
fn node(id: u64, group: usize, d: usize) -> imost_core::ImageNode {
    let mut mean = vec![0.5f32; d];
    for m in mean.iter_mut().take(8) {
        *m = 10.0 * group as f32 + ((id * 7919) % 11) as f32 / 110.0;
    }
    synthetic_node(id, &mean, 0.5, 8)
}

/// Median seconds of `runs` timings of `f`.
fn median(runs: usize, mut f: impl FnMut() -> f64) -> f64 {
    let mut times: Vec<f64> = (0..runs).map(|_| f()).collect();
    times.sort_by(f64::total_cmp);
    times[runs / 2]
}

fn main() {
    println!("IDM insert + sample (median of 5 runs; one insert joins a full cluster and trims it)");
    println!(
        "{:>4} {:>4} {:>12} {:>12} {:>14} {:>12}",
        "d", "k", "insert µs", "sample8 µs", "insert / KL_d", "KL_d ns"
    );
    let mut fit: Vec<(f64, f64)> = Vec::new();
    for d in [32usize, 90, 384] {
        let (a, b) = (Gaussian::of(&node(0, 0, d).stats, 1e-3), Gaussian::of(&node(1, 1, d).stats, 1e-3));
        let kl_s = median(5, || {
            let start = Instant::now();
            for _ in 0..10_000 {
                black_box(symmetric_kl(black_box(&a), black_box(&b), Reduction::Mean));
            }
            start.elapsed().as_secs_f64() / 10_000.0
        });
        for k in [1usize, 5, 10, 20, 50] {
            let mut idm = Idm::new(IdmConfig { lambda: 1.0, capacity: 20, ..Default::default() });
            let mut id = 0u64;
            for group in 0..k {
                for _ in 0..20 {
                    idm.insert(node(id, group, d));
                    id += 1;
                }
            }
            assert_eq!(idm.clusters().len(), k);
            let inserts = 200;
            let stream: Vec<_> = (0..inserts).map(|i| node(id + i as u64, i % k, d)).collect();
            let insert_s = median(5, || {
                let mut memory = idm.clone();
                let batch = stream.clone();
                let start = Instant::now();
                for n in batch {
                    black_box(memory.insert(n));
                }
                start.elapsed().as_secs_f64() / inserts as f64
            });
            let mut rng = rng_for(0, "bench");
            let sample_s = median(5, || {
                let start = Instant::now();
                for _ in 0..100 {
                    black_box(idm.sample(8, &mut rng));
                }
                start.elapsed().as_secs_f64() / 100.0
            });
            println!(
                "{d:>4} {k:>4} {:>12.2} {:>12.2} {:>14.1} {:>12.1}",
                insert_s * 1e6,
                sample_s * 1e6,
                insert_s / kl_s,
                kl_s * 1e9
            );
            fit.push(((k * d) as f64, insert_s * 1e9));
        }
    }
    let n = fit.len() as f64;
    let (mx, my) = (fit.iter().map(|p| p.0).sum::<f64>() / n, fit.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = fit.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = fit.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = fit.iter().map(|p| (p.1 - my).powi(2)).sum();
    let slope = sxy / sxx;
    println!("insert ≈ {:.0} ns + {slope:.2} ns × k·d   (R² = {:.3})", my - slope * mx, sxy * sxy / (sxx * syy));
    println!("\nbytes per stored node ({PIXELS_PER_NODE} labelled pixels, stratified):");
    for d in [32usize, 90, 384] {
        let n = synthetic_node(0, &vec![0.0; d], 1.0, PIXELS_PER_NODE);
        println!("  d = {d:>3}: {:>8} bytes (a full 320×240 map would be {} bytes)", n.bytes(), 320 * 240 * d * 4);
    }
}
