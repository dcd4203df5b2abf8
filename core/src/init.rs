//! Seeded randomness: one named RNG stream per purpose, and weight initialisation done
//! once here so every backend starts from the same parameters.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The RNG every seeded choice uses: ChaCha8, portable and reproducible across platforms.
pub type SeededRng = ChaCha8Rng;

/// An RNG for one purpose (`"memory"`, `"learner.init"`, ...), derived from the config
/// seed, so adding a random draw in one component does not shift another's.
pub fn rng_for(seed: u64, stream: &str) -> SeededRng {
    // FNV-1a of the stream name, mixed with the seed.
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in stream.bytes() {
        hash ^= u64::from(byte);
        hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
    ChaCha8Rng::seed_from_u64(seed ^ hash.rotate_left(17))
}

/// Parameters of one linear layer, row-major `weight[out][in]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearInit {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// PyTorch's default `nn.Linear` initialisation: weight and bias uniform in
/// ±1/√fan_in (Kaiming-uniform with a = √5), drawn from `rng`.
pub fn linear(rng: &mut SeededRng, inputs: usize, outputs: usize) -> LinearInit {
    let bound = 1.0 / (inputs.max(1) as f32).sqrt();
    let weight = (0..inputs * outputs).map(|_| rng.random_range(-bound..bound)).collect();
    let bias = (0..outputs).map(|_| rng.random_range(-bound..bound)).collect();
    LinearInit { inputs, outputs, weight, bias }
}

/// A stack of linear layers with the given widths (`[d, 256, 32, 1 + d]` gives three).
pub fn mlp(seed: u64, stream: &str, widths: &[usize]) -> Vec<LinearInit> {
    let mut rng = rng_for(seed, stream);
    widths.windows(2).map(|w| linear(&mut rng, w[0], w[1])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn streams_are_reproducible_and_independent() {
        assert_eq!(rng_for(7, "memory").next_u64(), rng_for(7, "memory").next_u64());
        assert_ne!(rng_for(7, "memory").next_u64(), rng_for(7, "learner").next_u64());
        assert_ne!(rng_for(7, "memory").next_u64(), rng_for(8, "memory").next_u64());
    }

    #[test]
    fn mlp_init_has_the_right_shapes_and_bounds() {
        let layers = mlp(1, "init", &[4, 8, 2]);
        assert_eq!(layers.len(), 2);
        assert_eq!((layers[0].weight.len(), layers[0].bias.len()), (32, 8));
        assert_eq!((layers[1].inputs, layers[1].outputs), (8, 2));
        assert!(layers[0].weight.iter().all(|w| w.abs() <= 0.5));
        assert!(layers[1].weight.iter().all(|w| w.abs() <= 1.0 / 8f32.sqrt()));
        assert_eq!(layers, mlp(1, "init", &[4, 8, 2]));
    }
}
