//! The counter-based hash behind all randomness that must agree between the CPU backend and
//! the GPU kernels (DESIGN section 5): epsilon draws, random actions, start/goal draws, map
//! draws, dropout masks. `shaders/hash.wgsl` is the same function in WGSL, line for line; both
//! use only u32 arithmetic with wrap-around, so they give identical bits.

/// What a random number is for; part of the hash input so that streams never collide.
pub mod purpose {
    pub const EPSILON: u32 = 1;
    pub const RANDOM_ACTION: u32 = 2;
    pub const START_GOAL: u32 = 3;
    pub const DROPOUT: u32 = 4;
    /// The map of an episode ([`crate::env::EnvConfig::draw_maps`]).
    pub const MAP: u32 = 5;
}

/// PCG-style 32-bit permutation (O'Neill's RXS-M-XS output on one LCG step).
pub fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747796405).wrapping_add(2891336453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277803737);
    (word >> 22) ^ word
}

/// Hash of (seed, iteration, slot, purpose).
pub fn hash4(seed: u32, iteration: u32, slot: u32, purpose: u32) -> u32 {
    pcg(seed ^ pcg(iteration ^ pcg(slot ^ pcg(purpose))))
}

/// A uniform f32 in [0, 1) from the top 24 bits of a hash (exact on CPU and GPU).
pub fn unit_f32(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16777216.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn hash_is_fixed_and_roughly_uniform() {
        // pinned values: changing the hash changes every seeded run
        assert_eq!(pcg(0), 129708002);
        let mut buckets = [0u32; 10];
        for i in 0..100_000 {
            let u = unit_f32(hash4(7, i, 3, purpose::EPSILON));
            assert!((0.0..1.0).contains(&u));
            buckets[(u * 10.0) as usize] += 1;
        }
        for b in buckets {
            assert!((9_500..10_500).contains(&b), "{buckets:?}");
        }
        assert_ne!(hash4(1, 2, 3, 4), hash4(1, 2, 4, 3));
    }
}
