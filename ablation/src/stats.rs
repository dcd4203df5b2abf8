//! The statistics a multi-walk ablation reports: a mean with its 95 % t-interval over
//! walks, and the paired comparison of two variants over walks × seeds (the mean
//! difference, a bootstrap interval that resamples walks and then seeds within them, and
//! Wilcoxon's signed-rank test), so a reader can tell a real ordering from noise.

use imost_core::init::rng_for;
use rand::Rng;
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

use super::summary::MeanStd;

/// A mean and its two-sided 95 % confidence interval (Student's t over `n` values).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    pub mean: f64,
    pub low: f64,
    pub high: f64,
    pub n: usize,
}

impl Interval {
    /// The interval of `values`' mean; for one value, the interval is the value.
    pub fn of(values: &[f64]) -> Option<Self> {
        let MeanStd { mean, std, n } = MeanStd::of(values)?;
        if n == 1 {
            return Some(Self { mean, low: mean, high: mean, n });
        }
        let t = StudentsT::new(0.0, 1.0, (n - 1) as f64).map_or(1.96, |d| d.inverse_cdf(0.975));
        let half = t * std / (n as f64).sqrt();
        Some(Self { mean, low: mean - half, high: mean + half, n })
    }
}

/// One pair of runs: the same walk and seed, two variants.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    pub walk: String,
    /// The variant's value minus the reference's.
    pub difference: f64,
}

/// How two variants compare on one metric over matched runs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairedComparison {
    pub variant: String,
    pub reference: String,
    pub metric: String,
    /// Matched runs (walks × seeds).
    pub pairs: usize,
    pub walks: usize,
    /// Mean of variant − reference.
    pub mean_difference: f64,
    /// 95 % bootstrap interval of the mean difference: walks resampled, then the seeds of
    /// each drawn walk (10 000 resamples, seeded).
    pub bootstrap_low: f64,
    pub bootstrap_high: f64,
    /// Wilcoxon's signed-rank test, two-sided (exact up to 20 non-zero pairs).
    pub wilcoxon_p: Option<f64>,
}

impl PairedComparison {
    /// Compares on `pairs` (at least one).
    pub fn new(variant: &str, reference: &str, metric: &str, pairs: &[Pair]) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let differences: Vec<f64> = pairs.iter().map(|p| p.difference).collect();
        let mean_difference = differences.iter().sum::<f64>() / differences.len() as f64;
        let (bootstrap_low, bootstrap_high) = hierarchical_bootstrap(pairs, 10_000);
        let mut walks: Vec<&str> = pairs.iter().map(|p| p.walk.as_str()).collect();
        walks.sort_unstable();
        walks.dedup();
        Some(Self {
            variant: variant.to_owned(),
            reference: reference.to_owned(),
            metric: metric.to_owned(),
            pairs: pairs.len(),
            walks: walks.len(),
            mean_difference,
            bootstrap_low,
            bootstrap_high,
            wilcoxon_p: wilcoxon_signed_rank(&differences),
        })
    }

    /// Whether the difference is real: the bootstrap interval excludes 0 and Wilcoxon's
    /// p is below 0.05.
    pub fn is_real(&self) -> bool {
        (self.bootstrap_low > 0.0 || self.bootstrap_high < 0.0) && self.wilcoxon_p.is_some_and(|p| p < 0.05)
    }
}

/// The 2.5 and 97.5 percentiles of the mean difference over `resamples` hierarchical
/// resamples: walks with replacement, then each drawn walk's pairs with replacement.
fn hierarchical_bootstrap(pairs: &[Pair], resamples: usize) -> (f64, f64) {
    let mut groups: Vec<(&str, Vec<f64>)> = Vec::new();
    for pair in pairs {
        match groups.iter_mut().find(|(walk, _)| *walk == pair.walk) {
            Some((_, values)) => values.push(pair.difference),
            None => groups.push((&pair.walk, vec![pair.difference])),
        }
    }
    let mut rng = rng_for(0, "ablation.bootstrap");
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            let (mut sum, mut count) = (0.0, 0usize);
            for _ in 0..groups.len() {
                let values = &groups[rng.random_range(0..groups.len())].1;
                for _ in 0..values.len() {
                    sum += values[rng.random_range(0..values.len())];
                    count += 1;
                }
            }
            sum / count as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    (at(0.025), at(0.975))
}

/// Wilcoxon's signed-rank test of "the differences are symmetric about 0", two-sided.
/// Zero differences are dropped and ties get mid-ranks; the null distribution of the
/// positive rank sum is enumerated exactly up to 20 pairs, else approximated by the
/// normal with the tie-corrected variance. `None` when every difference is zero.
pub fn wilcoxon_signed_rank(differences: &[f64]) -> Option<f64> {
    let mut nonzero: Vec<f64> = differences.iter().copied().filter(|d| *d != 0.0).collect();
    let n = nonzero.len();
    if n == 0 {
        return None;
    }
    nonzero.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    // Mid-ranks, doubled so they stay integers.
    let mut ranks2 = vec![0u64; n];
    let mut i = 0;
    let mut tie_term = 0.0;
    while i < n {
        let mut j = i;
        while j + 1 < n && nonzero[j + 1].abs() == nonzero[i].abs() {
            j += 1;
        }
        let t = (j - i + 1) as f64;
        tie_term += t * t * t - t;
        for rank in &mut ranks2[i..=j] {
            *rank = (i + j + 2) as u64; // (i + 1 + j + 1) / 2, doubled
        }
        i = j + 1;
    }
    let observed: u64 = nonzero.iter().zip(&ranks2).filter(|(d, _)| **d > 0.0).map(|(_, r)| *r).sum();
    let total: u64 = ranks2.iter().sum();
    // Two-sided: as extreme as the observed sum, on either side of the centre.
    let extreme = observed.min(total - observed);
    if n <= 20 {
        // counts[s]: sign patterns whose doubled positive rank sum is s.
        let mut counts = vec![0u64; total as usize + 1];
        counts[0] = 1;
        for &rank in &ranks2 {
            for s in (rank as usize..=total as usize).rev() {
                counts[s] += counts[s - rank as usize];
            }
        }
        let tail: u64 = counts[..=extreme as usize].iter().sum();
        let p = 2.0 * tail as f64 / (1u64 << n) as f64;
        return Some(p.min(1.0));
    }
    let mean = total as f64 / 2.0; // of the doubled sum: n(n+1)/2
    let variance = (n * (n + 1) * (2 * n + 1)) as f64 / 6.0 - tie_term / 12.0; // of the doubled sum
    let z = (extreme as f64 - mean + 1.0) / variance.sqrt(); // continuity: half a rank, doubled
    let normal = Normal::new(0.0, 1.0).ok()?;
    Some((2.0 * normal.cdf(z)).min(1.0))
}
