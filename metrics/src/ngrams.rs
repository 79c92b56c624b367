//! N-gram counting shared by the BLEU flavours and chrF.

use std::hash::Hash;

use rustc_hash::FxHashMap;

use crate::tokenize::Tokens;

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
/// (each id < 2^15), packed into one `u64` whose top bits hold the order n: position
/// by position, each order's key the last one's shifted by one more id.
#[inline(always)]
pub fn for_each_packed_ngram(ids: &[u32], max_order: usize, mut f: impl FnMut(u64, usize)) {
    debug_assert!(max_order <= 4);
    for (i, &first) in ids.iter().enumerate() {
        let mut packed = u64::from(first);
        f(1 << 60 | packed, 1);
        for (n, &id) in (2..=max_order).zip(&ids[i + 1..]) {
            packed = packed << PACKED_ID_BITS | u64::from(id);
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
    keys: Vec<K>,
    counts: Vec<u32>,
    shift: u32,
}

impl<K: PackedKey> PackedCounts<K> {
    /// A table for up to `entries` distinct keys (load factor <= 2/3).
    pub fn with_capacity(entries: usize) -> Self {
        let size = (entries + entries / 2 + 1).next_power_of_two().max(16);
        PackedCounts {
            keys: vec![K::default(); size],
            counts: vec![0; size],
            shift: 64 - size.trailing_zeros(),
        }
    }

    fn index(&self, key: K) -> usize {
        debug_assert!(key != K::default());
        let mask = self.keys.len() - 1;
        let mut i = (key.mix() >> self.shift) as usize;
        while self.keys[i] != key && self.keys[i] != K::default() {
            i = (i + 1) & mask;
        }
        i
    }

    /// The count of `key`, inserted as 0 if absent.
    pub fn entry(&mut self, key: K) -> &mut u32 {
        let i = self.index(key);
        self.keys[i] = key;
        &mut self.counts[i]
    }

    /// The count of `key` if present.
    pub fn get_mut(&mut self, key: K) -> Option<&mut u32> {
        let i = self.index(key);
        (self.keys[i] == key).then(|| &mut self.counts[i])
    }

    /// Every (key, count) present.
    pub fn iter(&self) -> impl Iterator<Item = (K, u32)> + '_ {
        self.keys
            .iter()
            .zip(&self.counts)
            .filter(|(k, _)| **k != K::default())
            .map(|(&k, &c)| (k, c))
    }
}

/// Highest n-gram order of the BLEU flavours.
const MAX_ORDER: usize = 4;

/// BLEU's sufficient statistics of whitespace tokens, in sacrebleu's layout:
/// `[hyp_len, closest_ref_len, matches_1..4, totals_1..4]`, where matches are clipped
/// by each n-gram's largest count over the references. nltk's `modified_precision`
/// clips the same way, so both flavours share this.
pub fn word_ngram_statistics(hyp: &str, refs: &[&str]) -> Vec<f64> {
    let refs: Vec<Tokens> = refs.iter().map(|r| Tokens::split(*r)).collect();
    token_ngram_statistics(&Tokens::split(hyp), &refs)
}

/// [`word_ngram_statistics`] of tokens already split (a tokenizer's [`Tokens`]).
pub fn token_ngram_statistics(hyp: &Tokens, refs: &[Tokens]) -> Vec<f64> {
    let mut stats = vec![0.0; 2 + 2 * MAX_ORDER];
    // Tokens become per-segment integer ids.
    let mut vocab = Vocabulary::with_capacity(hyp.len() + refs.iter().map(Tokens::len).sum::<usize>());
    let hyp_ids = vocab.ids(hyp);
    let ref_ids: Vec<Vec<u32>> = refs.iter().map(|r| vocab.ids(r)).collect();
    let ref_lens: Vec<usize> = ref_ids.iter().map(Vec::len).collect();
    stats[0] = hyp_ids.len() as f64;
    stats[1] = closest_ref_len(hyp_ids.len(), &ref_lens) as f64;
    if vocab.len() < 1 << PACKED_ID_BITS {
        packed_ngram_stats(&hyp_ids, &ref_ids, vocab.len(), &mut stats);
    } else {
        let hyp_tokens: Vec<&str> = hyp.iter().collect();
        let ref_tokens: Vec<Vec<&str>> = refs.iter().map(|r| r.iter().collect()).collect();
        sliced_ngram_stats(&hyp_tokens, &ref_tokens, &mut stats);
    }
    stats
}

/// A segment's whitespace tokens to ids (the first distinct token 0, then 1, ...): an
/// open-addressing table sized for the segment, a quarter fewer instructions than a
/// general hash map's entry API for a few dozen tokens (callgrind, the bench's
/// non-ASCII corpus).
struct Vocabulary<'a> {
    /// (hash, id + 1) per slot; id 0: empty.
    slots: Vec<(u64, u32)>,
    words: Vec<&'a [u8]>,
    shift: u32,
}

impl<'a> Vocabulary<'a> {
    /// A table for up to `tokens` distinct tokens (load factor <= 1/2); it grows past.
    fn with_capacity(tokens: usize) -> Self {
        let size = (2 * tokens + 1).next_power_of_two().max(16);
        Vocabulary {
            slots: vec![(0, 0); size],
            words: Vec::with_capacity(tokens),
            shift: 64 - size.trailing_zeros(),
        }
    }

    fn len(&self) -> usize {
        self.words.len()
    }

    /// The tokens as ids (new tokens get the next id).
    fn ids(&mut self, tokens: &'a Tokens) -> Vec<u32> {
        tokens.byte_iter().map(|t| self.id(t)).collect()
    }

    fn id(&mut self, word: &'a [u8]) -> u32 {
        if 2 * (self.words.len() + 1) > self.slots.len() {
            self.grow();
        }
        // Odd, so a filled slot's hash is never the empty slot's 0.
        let hash = word_hash(word) | 1;
        let mask = self.slots.len() - 1;
        let mut i = self.home(hash);
        loop {
            let (h, id) = self.slots[i];
            if id == 0 {
                let new = self.words.len() as u32;
                self.words.push(word);
                self.slots[i] = (hash, new + 1);
                return new;
            }
            if h == hash && self.words[(id - 1) as usize] == word {
                return id - 1;
            }
            i = (i + 1) & mask;
        }
    }

    fn home(&self, hash: u64) -> usize {
        (hash.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> self.shift) as usize
    }

    fn grow(&mut self) {
        let size = self.slots.len() * 2;
        let old = std::mem::replace(&mut self.slots, vec![(0, 0); size]);
        self.shift = 64 - size.trailing_zeros();
        let mask = size - 1;
        for (hash, id) in old.into_iter().filter(|&(_, id)| id != 0) {
            let mut i = self.home(hash);
            while self.slots[i].1 != 0 {
                i = (i + 1) & mask;
            }
            self.slots[i] = (hash, id);
        }
    }
}

/// A fast hash of a short byte string (a token): its length and its bytes eight at a
/// time, the last partial word read as wyhash reads short inputs (first, middle and last
/// byte under 4; first and last four bytes under 8). Equal hashes are checked against
/// the bytes, so a collision costs a comparison, never a wrong id.
#[inline(always)]
fn word_hash(word: &[u8]) -> u64 {
    const K: u64 = 0xf135_7aea_2e62_a9c5;
    let mix = |h: u64, x: u64| (h ^ x).wrapping_mul(K).rotate_left(26);
    let mut h = word.len() as u64;
    let mut words = word.chunks_exact(8);
    for w in &mut words {
        h = mix(h, u64::from_le_bytes(w.try_into().expect("eight bytes")));
    }
    let rest = words.remainder();
    let n = rest.len();
    let last = match n {
        0 => return h,
        1..=3 => u64::from(rest[0]) | u64::from(rest[n / 2]) << 8 | u64::from(rest[n - 1]) << 16,
        _ => {
            let first = u32::from_le_bytes(rest[..4].try_into().expect("four bytes"));
            let end = u32::from_le_bytes(rest[n - 4..].try_into().expect("four bytes"));
            u64::from(first) | u64::from(end) << 32
        }
    };
    mix(h, last)
}

/// Adds matches and totals per order into `stats[2..]` from token ids (< `vocabulary`
/// <= 2^15): unigrams counted in an array indexed by id, longer n-grams as packed
/// integer keys in a table.
fn packed_ngram_stats(hyp_ids: &[u32], ref_ids: &[Vec<u32>], vocabulary: usize, stats: &mut [f64]) {
    // Clipped matches as a budget: each reference n-gram may be matched as often as
    // its largest count over the references, so summing over hypothesis occurrences
    // gives sum(min(hyp_count, max_ref_count)) without counting the hypothesis.
    let id_of = |key: u64| (key & ((1 << PACKED_ID_BITS) - 1)) as usize;
    let max_ref = ref_ids.iter().map(Vec::len).max().unwrap_or(0);
    let mut unigrams = vec![0u32; vocabulary];
    let mut budget = PackedCounts::with_capacity(ref_ids.iter().map(|r| r.len() * (MAX_ORDER - 1)).sum());
    for (k, r) in ref_ids.iter().enumerate() {
        if k == 0 {
            for_each_packed_ngram(r, MAX_ORDER, |key, n| match n {
                1 => unigrams[id_of(key)] += 1,
                _ => *budget.entry(key) += 1,
            });
        } else {
            let mut these_unigrams = vec![0u32; vocabulary];
            let mut this_ref = PackedCounts::with_capacity(max_ref * (MAX_ORDER - 1));
            for_each_packed_ngram(r, MAX_ORDER, |key, n| match n {
                1 => these_unigrams[id_of(key)] += 1,
                _ => *this_ref.entry(key) += 1,
            });
            for (slot, c) in unigrams.iter_mut().zip(these_unigrams) {
                *slot = (*slot).max(c);
            }
            for (key, c) in this_ref.iter() {
                let slot = budget.entry(key);
                *slot = (*slot).max(c);
            }
        }
    }
    let mut matches = [0u32; MAX_ORDER];
    for_each_packed_ngram(hyp_ids, MAX_ORDER, |key, n| {
        let left = match n {
            1 => Some(&mut unigrams[id_of(key)]),
            _ => budget.get_mut(key),
        };
        if let Some(left) = left {
            if *left > 0 {
                *left -= 1;
                matches[n - 1] += 1;
            }
        }
    });
    for n in 1..=MAX_ORDER {
        stats[2 + n - 1] += f64::from(matches[n - 1]);
        stats[2 + MAX_ORDER + n - 1] += (hyp_ids.len() + 1).saturating_sub(n) as f64;
    }
}

/// The same statistics with token-slice keys, for any number of distinct tokens.
fn sliced_ngram_stats(hyp: &[&str], refs: &[Vec<&str>], stats: &mut [f64]) {
    let mut ref_counts = Default::default();
    for toks in refs {
        max_merge(&mut ref_counts, count_ngrams(toks, 1, MAX_ORDER));
    }
    for (gram, count) in count_ngrams(hyp, 1, MAX_ORDER) {
        let n = gram.len() - 1;
        stats[2 + MAX_ORDER + n] += f64::from(count);
        if let Some(&r) = ref_counts.get(gram) {
            stats[2 + n] += f64::from(count.min(r));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_and_sliced_statistics_agree() {
        let hyp: Vec<&str> = "a b a b c a b a".split(' ').collect();
        let refs: Vec<Vec<&str>> = vec!["a b a c".split(' ').collect(), "b a b a b".split(' ').collect()];
        let id = |w: &&str| u32::from(w.as_bytes()[0] - b'a');
        let hyp_ids: Vec<u32> = hyp.iter().map(id).collect();
        let ref_ids: Vec<Vec<u32>> = refs.iter().map(|r| r.iter().map(id).collect()).collect();
        let mut packed = vec![0.0; 10];
        let mut sliced = vec![0.0; 10];
        packed_ngram_stats(&hyp_ids, &ref_ids, 3, &mut packed);
        sliced_ngram_stats(&hyp, &refs, &mut sliced);
        assert_eq!(packed, sliced);
        // Unigram matches a2 + b3 + c1, bigram matches ab2 + ba2 (clipped by the best reference).
        assert_eq!(&packed[2..4], &[6.0, 4.0][..]);
    }

    #[test]
    fn vocabulary_gives_first_seen_ids_and_grows() {
        let words: Vec<String> = (0..100).map(|i| format!("w{}", i % 37)).collect();
        let text = words.join(" ");
        let mut vocab = Vocabulary::with_capacity(2);
        let tokens = Tokens::split(text.as_str());
        let ids = vocab.ids(&tokens);
        assert_eq!(vocab.len(), 37);
        let expected: Vec<u32> = (0..100).map(|i| i % 37).collect();
        assert_eq!(ids, expected);
    }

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
