//! The toolkit's one source of randomness: SplitMix64 (Steele, Lea and Flood 2014),
//! seeded explicitly, so every sampled placement, planner sample, batch, dropout mask
//! and initial weight follows from a `--seed` alone and is the same on every platform.
//! FNV-1a of a name derives independent per-name streams.

/// SplitMix64: small, fast and well mixed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    state: u64,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng { state: seed }
    }

    /// An independent stream for a numbered `purpose` (so adding draws to one stage does
    /// not shift another's).
    pub fn derive(seed: u64, purpose: u64) -> Self {
        let mut r = Rng::new(seed ^ purpose.wrapping_mul(0xA24B_AED4_963E_E407));
        r.next_u64();
        r
    }

    /// The stream for a named purpose: seeded with [`derive_seed`]`(seed, name)`.
    pub fn named(seed: u64, name: &str) -> Self {
        Rng::new(derive_seed(seed, name))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), from the top 53 bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// An index below `n` (n > 0) by the remainder of one draw.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// An index below `n` by scaling a [`Self::unit`] draw: the simulator's placements
    /// and annotators use this form, so its streams (and the dataset's bytes) stay as
    /// they were when it had a generator of its own.
    pub fn below_scaled(&mut self, n: usize) -> usize {
        (self.unit() * n as f64) as usize % n.max(1)
    }

    /// Standard normal (Box-Muller, one of the pair).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Fisher-Yates with [`Self::below`].
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            items.swap(i, self.below(i + 1));
        }
    }

    /// `k` indices below `n` (n > 0): distinct when `n >= k` (the first `k` places of a
    /// forward Fisher-Yates), else `k` independent draws.
    pub fn sample_indices(&mut self, n: usize, k: usize) -> Vec<usize> {
        if n >= k {
            let mut idx: Vec<usize> = (0..n).collect();
            for i in 0..k {
                let j = i + self.below(n - i);
                idx.swap(i, j);
            }
            idx.truncate(k);
            idx
        } else {
            (0..k).map(|_| self.below(n)).collect()
        }
    }
}

/// FNV-1a (64-bit) of a string.
pub fn fnv1a(s: &str) -> u64 {
    fnv1a_bytes(s.as_bytes())
}

/// FNV-1a (64-bit) of bytes (a file's contents).
pub fn fnv1a_bytes(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01B3);
    }
    h
}

/// Mixes a seed with a name: the seed of the name's own stream.
pub fn derive_seed(seed: u64, name: &str) -> u64 {
    Rng::new(seed ^ fnv1a(name)).next_u64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_indices_are_distinct_when_they_can_be() {
        let a = Rng::new(4).sample_indices(10, 10);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
        assert_eq!(Rng::new(4).sample_indices(10, 3), a[..3].to_vec());
        let b = Rng::new(4).sample_indices(2, 5);
        assert!(b.len() == 5 && b.iter().all(|&i| i < 2));
    }

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // First outputs of SplitMix64 seeded with 0 (reference C implementation).
        let mut r = Rng::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn fnv1a_matches_the_reference() {
        // FNV-1a 64 test vectors (Fowler, Noll, Vo).
        assert_eq!(fnv1a(""), 0xCBF2_9CE4_8422_2325);
        assert_eq!(fnv1a("a"), 0xAF63_DC4C_8601_EC8C);
        assert_eq!(fnv1a("foobar"), 0x8594_4171_F739_67E8);
    }

    #[test]
    fn draws_stay_in_range_and_shuffles_permute() {
        let mut r = Rng::new(7);
        for _ in 0..1000 {
            let x = r.uniform(-0.5, 0.25);
            assert!((-0.5..0.25).contains(&x));
            assert!(r.below(3) < 3 && r.below_scaled(3) < 3);
        }
        let mut v: Vec<u32> = (0..20).collect();
        Rng::named(3, "shuffle").shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort();
        assert_eq!(sorted, (0..20).collect::<Vec<_>>());
        assert_ne!(v, sorted);
    }

    #[test]
    fn named_streams_differ_and_repeat() {
        let a = Rng::named(1, "a").next_u64();
        assert_eq!(a, Rng::named(1, "a").next_u64());
        assert_ne!(a, Rng::named(1, "b").next_u64());
        assert_ne!(a, Rng::named(2, "a").next_u64());
    }
}
