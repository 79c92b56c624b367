//! numpy's `default_rng(seed)`: SeedSequence + PCG64, and the bounded integer
//! draws that `Generator.choice` and `Generator.integers(..., dtype=bool)` make.
//!
//! sacrebleu draws its bootstrap indices and randomisation swaps this way; with
//! the same generator our resamples are the same segments as sacrebleu's.

const MULT_A: u32 = 0x931e_8875;
const INIT_A: u32 = 0x43b0_d7e5;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;
const POOL_SIZE: usize = 4;
const PCG_MULTIPLIER: u128 = (2_549_297_995_355_413_924u128 << 64) + 4_865_540_595_714_422_341u128;

/// numpy.random.SeedSequence's entropy pool for an integer seed.
fn seed_sequence_pool(seed: u64) -> [u32; POOL_SIZE] {
    let mut entropy = vec![seed as u32];
    if seed >> 32 != 0 {
        entropy.push((seed >> 32) as u32);
    }
    let mut hash_const = INIT_A;
    let mut hashmix = |value: u32| -> u32 {
        let mut v = value ^ hash_const;
        hash_const = hash_const.wrapping_mul(MULT_A);
        v = v.wrapping_mul(hash_const);
        v ^ (v >> XSHIFT)
    };
    let mix = |x: u32, y: u32| -> u32 {
        let r = MIX_MULT_L
            .wrapping_mul(x)
            .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
        r ^ (r >> XSHIFT)
    };
    let mut pool = [0u32; POOL_SIZE];
    for (i, slot) in pool.iter_mut().enumerate() {
        *slot = hashmix(entropy.get(i).copied().unwrap_or(0));
    }
    for src in 0..POOL_SIZE {
        for dst in 0..POOL_SIZE {
            if src != dst {
                let h = hashmix(pool[src]);
                pool[dst] = mix(pool[dst], h);
            }
        }
    }
    for &e in entropy.iter().skip(POOL_SIZE) {
        for slot in pool.iter_mut() {
            let h = hashmix(e);
            *slot = mix(*slot, h);
        }
    }
    pool
}

/// `SeedSequence.generate_state(n_words, np.uint64)`.
fn generate_state_u64(pool: &[u32; POOL_SIZE], n_words: usize) -> Vec<u64> {
    let mut hash_const = INIT_B;
    let words: Vec<u32> = (0..n_words * 2)
        .map(|i| {
            let mut v = pool[i % POOL_SIZE] ^ hash_const;
            hash_const = hash_const.wrapping_mul(MULT_B);
            v = v.wrapping_mul(hash_const);
            v ^ (v >> XSHIFT)
        })
        .collect();
    words
        .chunks(2)
        .map(|w| u64::from(w[0]) | (u64::from(w[1]) << 32))
        .collect()
}

/// numpy's PCG64 bit generator (PCG XSL-RR 128/64) with its 32-bit buffering.
#[derive(Clone, Debug)]
pub struct NumpyRng {
    state: u128,
    inc: u128,
    buffered_u32: Option<u32>,
}

impl NumpyRng {
    /// `numpy.random.default_rng(seed)`.
    pub fn new(seed: u64) -> Self {
        let pool = seed_sequence_pool(seed);
        let s = generate_state_u64(&pool, 4);
        let initstate = (u128::from(s[0]) << 64) | u128::from(s[1]);
        let initseq = (u128::from(s[2]) << 64) | u128::from(s[3]);
        let mut rng = NumpyRng {
            state: 0,
            inc: (initseq << 1) | 1,
            buffered_u32: None,
        };
        rng.step();
        rng.state = rng.state.wrapping_add(initstate);
        rng.step();
        rng
    }

    fn step(&mut self) {
        self.state = self.state.wrapping_mul(PCG_MULTIPLIER).wrapping_add(self.inc);
    }

    pub fn next_u64(&mut self) -> u64 {
        self.step();
        let hi = (self.state >> 64) as u64;
        let lo = self.state as u64;
        (hi ^ lo).rotate_right((self.state >> 122) as u32)
    }

    /// Low half first, then the high half of the same 64-bit draw.
    pub fn next_u32(&mut self) -> u32 {
        if let Some(v) = self.buffered_u32.take() {
            return v;
        }
        let next = self.next_u64();
        self.buffered_u32 = Some((next >> 32) as u32);
        next as u32
    }

    /// Lemire's bounded draw in [0, rng] (`buffered_bounded_lemire_uint32`).
    fn bounded_u32(&mut self, rng: u32) -> u32 {
        let rng_excl = u64::from(rng) + 1;
        let mut m = u64::from(self.next_u32()) * rng_excl;
        let mut leftover = m as u32;
        if u64::from(leftover) < rng_excl {
            let threshold = ((u64::from(u32::MAX) - u64::from(rng)) % rng_excl) as u32;
            while leftover < threshold {
                m = u64::from(self.next_u32()) * rng_excl;
                leftover = m as u32;
            }
        }
        (m >> 32) as u32
    }

    /// Lemire's bounded draw in [0, rng] for 64-bit ranges (`bounded_lemire_uint64`).
    fn bounded_u64(&mut self, rng: u64) -> u64 {
        let rng_excl = u128::from(rng) + 1;
        let mut m = u128::from(self.next_u64()) * rng_excl;
        let mut leftover = m as u64;
        if u128::from(leftover) < rng_excl {
            let threshold = ((u128::from(u64::MAX) - u128::from(rng)) % rng_excl) as u64;
            while leftover < threshold {
                m = u128::from(self.next_u64()) * rng_excl;
                leftover = m as u64;
            }
        }
        (m >> 64) as u64
    }

    /// `Generator.choice(n, size=count, replace=True)`: `count` draws from [0, n).
    pub fn choice(&mut self, n: usize, count: usize) -> Vec<usize> {
        let rng = (n as u64).saturating_sub(1);
        (0..count)
            .map(|_| {
                if rng == 0 {
                    0
                } else if rng == u64::from(u32::MAX) {
                    self.next_u32() as usize
                } else if rng < u64::from(u32::MAX) {
                    self.bounded_u32(rng as u32) as usize
                } else if rng == u64::MAX {
                    self.next_u64() as usize
                } else {
                    self.bounded_u64(rng) as usize
                }
            })
            .collect()
    }

    /// `Generator.integers(2, size=count, dtype=bool)`: one bit per draw from a 32-bit buffer.
    pub fn bools(&mut self, count: usize) -> Vec<bool> {
        let mut out = vec![false; count];
        BoolFill::default().fill(self, &mut out);
        out
    }
}

/// The state of one numpy bool fill (`random_bounded_bool_fill`), so a long fill can be
/// produced piece by piece with the same draws as in one call.
#[derive(Clone, Copy, Debug, Default)]
pub struct BoolFill {
    buf: u32,
    bits_left: u32,
}

impl BoolFill {
    /// The next `out.len()` bools of the fill.
    pub fn fill(&mut self, rng: &mut NumpyRng, out: &mut [bool]) {
        for b in out {
            if self.bits_left == 0 {
                self.buf = rng.next_u32();
                self.bits_left = 31;
            } else {
                self.buf >>= 1;
                self.bits_left -= 1;
            }
            *b = self.buf & 1 != 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{BoolFill, NumpyRng};

    /// `np.random.default_rng(12345).integers(0, 2**64, dtype=np.uint64, endpoint=False)`
    /// draws come straight from `next_u64`; the parity fixtures check more.
    #[test]
    fn is_deterministic() {
        let mut a = NumpyRng::new(12345);
        let mut b = NumpyRng::new(12345);
        assert_eq!(a.choice(10, 100), b.choice(10, 100));
        assert!(a.choice(7, 1000).iter().all(|&i| i < 7));
    }

    #[test]
    fn a_fill_in_pieces_equals_one_fill() {
        let whole = NumpyRng::new(7).bools(1000);
        let mut rng = NumpyRng::new(7);
        let mut fill = BoolFill::default();
        let mut pieces = vec![false; 1000];
        for chunk in pieces.chunks_mut(37) {
            fill.fill(&mut rng, chunk);
        }
        assert_eq!(whole, pieces);
    }
}
