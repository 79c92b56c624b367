//! N-gram counting shared by the BLEU flavours and chrF.

use std::hash::Hash;

use rustc_hash::FxHashMap;

/// Counts of n-grams, keyed by the token slice.
pub type NgramCounts<'a, T> = FxHashMap<&'a [T], u32>;

/// All n-grams of orders `min_order..=max_order` (sacrebleu's `extract_all_word_ngrams`).
pub fn count_ngrams<T: Eq + Hash>(tokens: &[T], min_order: usize, max_order: usize) -> NgramCounts<'_, T> {
    let mut counts = NgramCounts::default();
    for n in min_order..=max_order {
        if tokens.len() < n {
            break;
        }
        for gram in tokens.windows(n) {
            *counts.entry(gram).or_insert(0) += 1;
        }
    }
    counts
}

/// Merges `other` into `into` keeping the larger count (clipping against several references).
pub fn max_merge<'a, T: Eq + Hash>(into: &mut NgramCounts<'a, T>, other: NgramCounts<'a, T>) {
    for (gram, count) in other {
        let slot = into.entry(gram).or_insert(0);
        if *slot < count {
            *slot = count;
        }
    }
}

/// The reference length closest to `hyp_len`, ties going to the shorter one.
pub fn closest_ref_len(hyp_len: usize, ref_lens: &[usize]) -> usize {
    let mut best: Option<(usize, usize)> = None;
    for &len in ref_lens {
        let diff = hyp_len.abs_diff(len);
        best = match best {
            None => Some((diff, len)),
            Some((d, l)) if diff < d || (diff == d && len < l) => Some((diff, len)),
            keep => keep,
        };
    }
    best.map_or(0, |(_, len)| len)
}

/// Bits per token id in a packed n-gram key (4 ids x 15 bits + the order in the top bits).
pub const PACKED_ID_BITS: u32 = 15;

/// Calls `f(key, n)` for every n-gram of orders 1..=`max_order` (<= 4) of `ids`
/// (each id < 2^15), packed into one `u64` whose top bits hold the order n.
pub fn for_each_packed_ngram(ids: &[u32], max_order: usize, mut f: impl FnMut(u64, usize)) {
    debug_assert!(max_order <= 4);
    for n in 1..=max_order.min(ids.len()) {
        for gram in ids.windows(n) {
            let packed = gram
                .iter()
                .fold(0u64, |acc, &id| acc << PACKED_ID_BITS | u64::from(id));
            f((n as u64) << 60 | packed, n);
        }
    }
}

/// An integer n-gram key for [`PackedCounts`]; the zero key marks an empty slot.
pub trait PackedKey: Copy + Eq + Default {
    /// A well-mixed 64-bit hash.
    fn mix(self) -> u64;
}

impl PackedKey for u64 {
    fn mix(self) -> u64 {
        self.wrapping_mul(0x9e37_79b9_7f4a_7c15)
    }
}

impl PackedKey for u128 {
    fn mix(self) -> u64 {
        ((self as u64) ^ ((self >> 64) as u64).rotate_left(29)).wrapping_mul(0x9e37_79b9_7f4a_7c15)
    }
}

/// A small open-addressing map from packed n-gram keys (never 0) to counts, sized
/// once per segment: cheaper than a general hash map for a few hundred entries.
#[derive(Clone, Debug)]
pub struct PackedCounts<K = u64> {
    slots: Vec<(K, u32)>,
    shift: u32,
}

impl<K: PackedKey> PackedCounts<K> {
    /// A table for up to `entries` distinct keys (load factor <= 1/2).
    pub fn with_capacity(entries: usize) -> Self {
        let size = (entries * 2).next_power_of_two().max(16);
        PackedCounts {
            slots: vec![(K::default(), 0); size],
            shift: 64 - size.trailing_zeros(),
        }
    }

    fn index(&self, key: K) -> usize {
        debug_assert!(key != K::default());
        let mask = self.slots.len() - 1;
        let mut i = (key.mix() >> self.shift) as usize;
        while self.slots[i].0 != key && self.slots[i].0 != K::default() {
            i = (i + 1) & mask;
        }
        i
    }

    /// The count of `key`, inserted as 0 if absent.
    pub fn entry(&mut self, key: K) -> &mut u32 {
        let i = self.index(key);
        self.slots[i].0 = key;
        &mut self.slots[i].1
    }

    /// The count of `key` if present.
    pub fn get_mut(&mut self, key: K) -> Option<&mut u32> {
        let i = self.index(key);
        (self.slots[i].0 == key).then(|| &mut self.slots[i].1)
    }

    /// Every (key, count) present.
    pub fn iter(&self) -> impl Iterator<Item = (K, u32)> + '_ {
        self.slots.iter().copied().filter(|&(k, _)| k != K::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_all_orders() {
        let toks = ["a", "b", "a", "b"];
        let c = count_ngrams(&toks, 1, 4);
        assert_eq!(c[&["a"][..]], 2);
        assert_eq!(c[&["a", "b"][..]], 2);
        assert_eq!(c[&["a", "b", "a", "b"][..]], 1);
        assert_eq!(c.len(), 2 + 2 + 2 + 1);
    }

    #[test]
    fn closest_length_ties_to_shorter() {
        assert_eq!(closest_ref_len(5, &[7, 3]), 3);
        assert_eq!(closest_ref_len(5, &[6, 4, 9]), 4);
        assert_eq!(closest_ref_len(0, &[]), 0);
    }
}
