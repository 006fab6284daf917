//! Deterministic counter-based random numbers: every random decision is a hash of the pixel sample's
//! seed and the decision's position on the lattice, so results never depend on thread scheduling or
//! on which samples empty-space skipping visits.

/// SplitMix64 finaliser: a bijective 64-bit mix.
#[inline]
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a sequence of words.
#[inline]
pub(crate) fn hash(words: &[u64]) -> u64 {
    let mut h = 0x243F_6A88_85A3_08D3u64;
    for &w in words {
        h = mix64(h ^ w);
    }
    h
}

/// Uniform number in `[0, 1)` from a hash (53 random bits).
#[inline]
pub(crate) fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Deterministic uniform numbers in `[0, 1)` for unit tests (a 64-bit LCG, the top 53 bits).
#[cfg(test)]
pub(crate) fn test_uniform(s: &mut u64) -> f64 {
    *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*s >> 11) as f64 / (1u64 << 53) as f64
}
