//! The ablation's statistics against hand-computed values: the t-interval, Wilcoxon's
//! signed-rank test (exact and normal), and the paired verdict on real and noisy
//! differences.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use imost::ablation::stats::{Interval, Pair, PairedComparison, wilcoxon_signed_rank};

#[test]
fn the_t_interval_matches_the_textbook() {
    // Five values, mean 3, sd √2.5; t(4, 0.975) = 2.776445.
    let i = Interval::of(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
    let half = 2.776_445 * 2.5f64.sqrt() / 5f64.sqrt();
    assert!((i.mean - 3.0).abs() < 1e-12 && (i.high - 3.0 - half).abs() < 1e-5, "{i:?}");
    assert_eq!(Interval::of(&[0.7]).unwrap().low, 0.7);
    assert!(Interval::of(&[]).is_none());
}

#[test]
fn wilcoxon_matches_hand_counts_and_the_normal_limit() {
    // All 5 positive: only 1 of 32 patterns has sum 15, two-sided p = 2/32.
    assert!((wilcoxon_signed_rank(&[0.1, 0.2, 0.3, 0.4, 0.5]).unwrap() - 0.0625).abs() < 1e-12);
    // Ranks 1..4, negative rank 1 only: positive sum 9 of 10; patterns with sum ≤ 1:
    // {} and {1} → 2 of 16, two-sided 0.25.
    assert!((wilcoxon_signed_rank(&[-0.1, 0.2, 0.3, 0.4]).unwrap() - 0.25).abs() < 1e-12);
    // Zeros are dropped; symmetric differences give p = 1.
    assert_eq!(wilcoxon_signed_rank(&[0.0, 0.0]), None);
    assert!((wilcoxon_signed_rank(&[-0.1, 0.1]).unwrap() - 1.0).abs() < 1e-12);
    // Ties: |0.1| twice share rank 1.5; both positive with 0.3 negative: sum 3 (doubled 6)
    // of total 12 → centre; p = 1.
    assert!((wilcoxon_signed_rank(&[0.1, 0.1, -0.3]).unwrap() - 1.0).abs() < 1e-12);
    // 25 pairs, all positive: far into the tail either way.
    let many: Vec<f64> = (1..=25).map(|k| f64::from(k) * 0.01).collect();
    assert!(wilcoxon_signed_rank(&many).unwrap() < 1e-4);
    let exact: Vec<f64> = (1..=20).map(|k| if k % 3 == 0 { -f64::from(k) } else { f64::from(k) }).collect();
    let mut approx = exact.clone();
    approx.push(21.0);
    let (e, a) = (wilcoxon_signed_rank(&exact).unwrap(), wilcoxon_signed_rank(&approx).unwrap());
    assert!(e > 0.01 && e < 0.5 && a > 0.01 && a < 0.5, "exact {e}, normal {a}");
}

#[test]
fn a_consistent_difference_is_real_and_noise_is_not() {
    let pairs = |f: fn(usize) -> f64| -> Vec<Pair> {
        (0..15).map(|k| Pair { walk: format!("w{}", k / 3), difference: f(k) }).collect()
    };
    let better = PairedComparison::new("a", "b", "iou", &pairs(|k| 0.05 + 0.01 * (k % 3) as f64)).unwrap();
    assert!(better.is_real() && better.bootstrap_low > 0.0, "{better:?}");
    assert_eq!((better.pairs, better.walks), (15, 5));
    let noise = PairedComparison::new("a", "b", "iou", &pairs(|k| if k % 2 == 0 { 0.03 } else { -0.031 })).unwrap();
    assert!(!noise.is_real(), "{noise:?}");
    assert!(noise.bootstrap_low < 0.0 && noise.bootstrap_high > 0.0);
}
