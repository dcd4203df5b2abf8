//! The distance of the information expansion criterion (paper Sec. III-C, eq. (2)):
//! D(V1‖V2) = ½·KL(V1‖V2) + ½·KL(V2‖V1), with V = [μ, σ] read as a diagonal Gaussian.
//!
//! Per channel, for N(μ1, σ1²) and N(μ2, σ2²), the log terms cancel and
//! D = (σ1² + Δ²)/(4σ2²) + (σ2² + Δ²)/(4σ1²) − ½, with Δ = μ1 − μ2.

use imost_core::NodeStats;

/// How the per-channel divergences are combined; this sets the scale of λ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reduction {
    /// Sum over channels: grows with the channel count.
    Sum,
    /// Mean over channels: λ keeps its meaning across feature extractors.
    Mean,
}

/// Mean and variance of a distribution, per channel, with σ floored.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gaussian {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

impl Gaussian {
    /// From a node's V, with σ raised to at least `sigma_floor` so a constant channel
    /// gives a finite divergence.
    pub fn of(stats: &NodeStats, sigma_floor: f64) -> Self {
        Self {
            mean: stats.mean.iter().map(|&m| f64::from(m)).collect(),
            var: stats.std.iter().map(|&s| f64::from(s).max(sigma_floor).powi(2)).collect(),
        }
    }

    /// Pooled over members weighted by their pixel counts: the mean of the union of
    /// their pixels and its variance (within plus between), not a mean of σs.
    pub fn pooled<'a>(members: impl IntoIterator<Item = (&'a NodeStats, usize)>, sigma_floor: f64) -> Option<Self> {
        let mut total = 0.0;
        let mut sum: Vec<f64> = Vec::new();
        let mut sum_sq: Vec<f64> = Vec::new();
        for (stats, weight) in members {
            let w = weight as f64;
            if sum.is_empty() {
                sum = vec![0.0; stats.mean.len()];
                sum_sq = vec![0.0; stats.mean.len()];
            }
            for (c, (&m, &s)) in stats.mean.iter().zip(&stats.std).enumerate() {
                let (m, s) = (f64::from(m), f64::from(s));
                sum[c] += w * m;
                sum_sq[c] += w * (s * s + m * m);
            }
            total += w;
        }
        if total <= 0.0 {
            return None;
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / total).collect();
        let var = sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / total - m * m).max(0.0).max(sigma_floor * sigma_floor))
            .collect();
        Some(Self { mean, var })
    }
}

/// The symmetric divergence between two diagonal Gaussians.
pub fn symmetric_kl(a: &Gaussian, b: &Gaussian, reduction: Reduction) -> f64 {
    let mut total = 0.0;
    for c in 0..a.mean.len().min(b.mean.len()) {
        let delta2 = (a.mean[c] - b.mean[c]).powi(2);
        total += (a.var[c] + delta2) / (4.0 * b.var[c]) + (b.var[c] + delta2) / (4.0 * a.var[c]) - 0.5;
    }
    match reduction {
        Reduction::Sum => total,
        Reduction::Mean => total / a.mean.len().max(1) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(mean: &[f64], std: &[f64]) -> Gaussian {
        Gaussian { mean: mean.to_vec(), var: std.iter().map(|s| s * s).collect() }
    }

    #[test]
    fn matches_the_closed_form_by_hand() {
        // Equal variances: D = Δ²/(2σ²). μ 0 vs 2, σ 1: 2.
        assert!((symmetric_kl(&g(&[0.0], &[1.0]), &g(&[2.0], &[1.0]), Reduction::Sum) - 2.0).abs() < 1e-12);
        // Equal means, σ 1 vs 2: (1/16 + 4/4)/… = 1/(4·4) + 4/4 − ½ = 0.5625.
        assert!((symmetric_kl(&g(&[0.0], &[1.0]), &g(&[0.0], &[2.0]), Reduction::Sum) - 0.5625).abs() < 1e-12);
        // Symmetric, zero on itself, mean = sum / channels.
        let (a, b) = (g(&[0.0, 1.0], &[1.0, 0.5]), g(&[1.0, 0.0], &[2.0, 0.5]));
        assert_eq!(symmetric_kl(&a, &b, Reduction::Sum), symmetric_kl(&b, &a, Reduction::Sum));
        assert_eq!(symmetric_kl(&a, &a, Reduction::Sum), 0.0);
        assert!((symmetric_kl(&a, &b, Reduction::Mean) * 2.0 - symmetric_kl(&a, &b, Reduction::Sum)).abs() < 1e-12);
    }

    #[test]
    fn pooling_is_over_pixels_and_floors_sigma() {
        let a = NodeStats { mean: vec![0.0], std: vec![1.0], pixel_count: 1 };
        let b = NodeStats { mean: vec![2.0], std: vec![1.0], pixel_count: 3 };
        let pooled = Gaussian::pooled([(&a, 1), (&b, 3)], 1e-3).unwrap();
        // Mean 1.5; E[x²] = (1·1 + 3·5)/4 = 4; var = 4 − 2.25 = 1.75.
        assert!((pooled.mean[0] - 1.5).abs() < 1e-12 && (pooled.var[0] - 1.75).abs() < 1e-12);
        let constant = NodeStats { mean: vec![3.0], std: vec![0.0], pixel_count: 10 };
        let floored = Gaussian::of(&constant, 0.01);
        assert_eq!(floored.var[0], 1e-4);
        assert!(symmetric_kl(&floored, &floored, Reduction::Mean).is_finite());
    }
}
