//! TER exactly as sacrebleu 2.6.0 computes it (`sacrebleu.metrics.ter.TER` and
//! `lib_ter.translation_edit_rate`): tercom tokenisation, greedy block shifts
//! (size <= 10, distance <= 50, 1000 candidates) and a beam-limited edit distance.

use crate::metric::Metric;
use crate::signature::{yes_no, RefCount, Signature};
use crate::tokenize::tercom::{tokenize_tercom, TercomOptions};
use crate::SACREBLEU_VERSION;

const MAX_SHIFT_SIZE: usize = 10;
const MAX_SHIFT_DIST: usize = 50;
const BEAM_WIDTH: usize = 25;
const MAX_SHIFT_CANDIDATES: usize = 1000;
const INFINITY: i64 = 10_000_000_000_000_000;

/// TER settings; `Default` is sacrebleu's `TER()` (case-insensitive, no normalisation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Ter {
    pub tokenizer: TercomOptions,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    Ins,
    Del,
    Nop,
    Sub,
    Undef,
}

/// Edit distance with sacrebleu's beam (`BeamEditDistance` without its prefix cache,
/// which only saves time: every hypothesis it sees has the same length).
fn beam_edit_distance(hyp: &[u32], reference: &[u32]) -> (i64, Vec<Op>) {
    let n_h = hyp.len();
    let n_r = reference.len();
    let mut dist = vec![vec![(INFINITY, Op::Undef); n_r + 1]; n_h + 1];
    for (j, cell) in dist[0].iter_mut().enumerate() {
        *cell = (j as i64, Op::Ins);
    }
    let length_ratio = if n_h > 0 { n_r as f64 / n_h as f64 } else { 1.0 };
    let beam_width = if (BEAM_WIDTH as f64) < length_ratio / 2.0 {
        (length_ratio / 2.0 + BEAM_WIDTH as f64).ceil() as i64
    } else {
        BEAM_WIDTH as i64
    };
    for i in 1..=n_h {
        let pseudo_diag = (i as f64 * length_ratio).floor() as i64;
        let min_j = (pseudo_diag - beam_width).max(0) as usize;
        let mut max_j = ((n_r + 1) as i64).min(pseudo_diag + beam_width).max(0) as usize;
        if i == n_h {
            max_j = n_r + 1;
        }
        for j in min_j..max_j {
            if j == 0 {
                dist[i][j] = (dist[i - 1][j].0 + 1, Op::Del);
                continue;
            }
            let (cost_sub, op_sub) = if hyp[i - 1] == reference[j - 1] {
                (0, Op::Nop)
            } else {
                (1, Op::Sub)
            };
            let candidates = [
                (dist[i - 1][j - 1].0 + cost_sub, op_sub),
                (dist[i - 1][j].0 + 1, Op::Del),
                (dist[i][j - 1].0 + 1, Op::Ins),
            ];
            for (cost, op) in candidates {
                if dist[i][j].0 > cost {
                    dist[i][j] = (cost, op);
                }
            }
        }
    }
    let mut trace = Vec::with_capacity(n_h + n_r);
    let (mut i, mut j) = (n_h, n_r);
    while i > 0 || j > 0 {
        let op = dist[i][j].1;
        trace.push(op);
        match op {
            Op::Sub | Op::Nop => {
                i -= 1;
                j -= 1;
            }
            Op::Ins => j -= 1,
            Op::Del => i -= 1,
            // Unreachable for a finite beam: every cell on the back-trace was visited.
            Op::Undef => break,
        }
    }
    trace.reverse();
    (dist[n_h][n_r].0, trace)
}

/// `trace_to_alignment` of a flipped trace (`Ins` consumes a hypothesis word, `Del` a
/// reference word): where each reference position aligns in the hypothesis.
fn trace_to_alignment(trace: &[Op]) -> (Vec<i64>, Vec<u8>, Vec<u8>) {
    let (mut pos_hyp, mut pos_ref) = (-1i64, -1i64);
    let mut hyp_err = Vec::new();
    let mut ref_err = Vec::new();
    let mut align = Vec::new();
    for &op in trace {
        match op {
            Op::Nop | Op::Sub => {
                pos_hyp += 1;
                pos_ref += 1;
                align.push(pos_hyp);
                let e = u8::from(op == Op::Sub);
                hyp_err.push(e);
                ref_err.push(e);
            }
            Op::Ins => {
                pos_hyp += 1;
                hyp_err.push(1);
            }
            Op::Del => {
                pos_ref += 1;
                align.push(pos_hyp);
                ref_err.push(1);
            }
            Op::Undef => {}
        }
    }
    debug_assert_eq!(align.len() as i64, pos_ref + 1);
    (align, ref_err, hyp_err)
}

fn perform_shift(words: &[u32], start: usize, length: usize, target: usize) -> Vec<u32> {
    // Python slices clamp out-of-range bounds; so does `py`.
    let n = words.len();
    let py = |a: usize, b: usize| &words[a.min(n)..b.clamp(a.min(n), n)];
    let mut out = Vec::with_capacity(n);
    let pieces: [&[u32]; 4] = if target < start {
        [
            py(0, target),
            py(start, start + length),
            py(target, start),
            py(start + length, n),
        ]
    } else if target > start + length {
        [
            py(0, start),
            py(start + length, target),
            py(start, start + length),
            py(target, n),
        ]
    } else {
        [
            py(0, start),
            py(start + length, length + target),
            py(start, start + length),
            py(length + target, n),
        ]
    };
    for p in pieces {
        out.extend_from_slice(p);
    }
    out
}

/// `_find_shifted_pairs`: every (start_h, start_r, length) of matching word runs.
fn shifted_pairs(hyp: &[u32], reference: &[u32]) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    for start_h in 0..hyp.len() {
        for start_r in 0..reference.len() {
            if start_r.abs_diff(start_h) > MAX_SHIFT_DIST {
                continue;
            }
            let mut length = 0;
            while hyp[start_h + length] == reference[start_r + length] && length < MAX_SHIFT_SIZE {
                length += 1;
                out.push((start_h, start_r, length));
                if hyp.len() == start_h + length || reference.len() == start_r + length {
                    break;
                }
            }
        }
    }
    out
}

/// One greedy shift step (`_shift`): the best shift, its gain, and the candidates checked so far.
fn best_shift(hyp: &[u32], reference: &[u32], mut checked: usize) -> (i64, Vec<u32>, usize) {
    let (pre_score, trace) = beam_edit_distance(hyp, reference);
    let flipped: Vec<Op> = trace
        .iter()
        .map(|&op| match op {
            Op::Ins => Op::Del,
            Op::Del => Op::Ins,
            other => other,
        })
        .collect();
    let (align, ref_err, hyp_err) = trace_to_alignment(&flipped);
    // (gain, length, -start_h, -idx, words), compared lexicographically as in Python.
    let mut best: Option<(i64, usize, i64, i64, Vec<u32>)> = None;
    let err_sum = |v: &[u8], start: usize, len: usize| -> u32 {
        v.iter().skip(start).take(len).map(|&e| u32::from(e)).sum()
    };
    for (start_h, start_r, length) in shifted_pairs(hyp, reference) {
        if err_sum(&hyp_err, start_h, length) == 0 || err_sum(&ref_err, start_r, length) == 0 {
            continue;
        }
        let a = align[start_r];
        if start_h as i64 <= a && a < (start_h + length) as i64 {
            continue;
        }
        let mut prev_idx = -1i64;
        for offset in -1i64..length as i64 {
            let pos = start_r as i64 + offset;
            let idx = if pos == -1 {
                0
            } else if (pos as usize) < align.len() {
                align[pos as usize] + 1
            } else {
                break;
            };
            if idx == prev_idx {
                continue;
            }
            prev_idx = idx;
            let shifted = perform_shift(hyp, start_h, length, idx as usize);
            let gain = pre_score - beam_edit_distance(&shifted, reference).0;
            let candidate = (gain, length, -(start_h as i64), -idx, shifted);
            checked += 1;
            if best.as_ref().is_none_or(|b| candidate > *b) {
                best = Some(candidate);
            }
        }
        if checked >= MAX_SHIFT_CANDIDATES {
            break;
        }
    }
    match best {
        None => (0, hyp.to_vec(), checked),
        Some((gain, _, _, _, words)) => (gain, words, checked),
    }
}

/// `translation_edit_rate(words_hyp, words_ref)`: (number of edits, reference length).
pub fn translation_edit_rate(hyp: &[&str], reference: &[&str]) -> (i64, usize) {
    if reference.is_empty() {
        return (hyp.len() as i64, 0);
    }
    // Ids in sorted word order, so comparing id sequences compares the words as Python does.
    let mut vocab: Vec<&str> = hyp.iter().chain(reference).copied().collect();
    vocab.sort_unstable();
    vocab.dedup();
    let id = |w: &&str| vocab.binary_search(w).expect("word in vocabulary") as u32;
    let reference: Vec<u32> = reference.iter().map(id).collect();
    let mut words: Vec<u32> = hyp.iter().map(id).collect();
    let mut shifts = 0;
    let mut checked = 0;
    loop {
        let (delta, shifted, now_checked) = best_shift(&words, &reference, checked);
        checked = now_checked;
        if checked >= MAX_SHIFT_CANDIDATES || delta <= 0 {
            break;
        }
        shifts += 1;
        words = shifted;
    }
    let (edit_distance, _) = beam_edit_distance(&words, &reference);
    (shifts + edit_distance, reference.len())
}

impl Metric for Ter {
    fn name(&self) -> String {
        "TER".to_string()
    }

    /// `[best number of edits, average reference length]`.
    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64> {
        let prep = |s: &str| tokenize_tercom(crate::pystr::py_rstrip(s), self.tokenizer);
        let hyp = prep(hypothesis);
        let hyp_words: Vec<&str> = hyp.split(' ').filter(|w| !w.is_empty()).collect();
        let mut best = INFINITY;
        let mut ref_lengths = 0usize;
        for reference in references {
            let r = prep(reference);
            let ref_words: Vec<&str> = r.split(' ').filter(|w| !w.is_empty()).collect();
            let (edits, len) = translation_edit_rate(&hyp_words, &ref_words);
            ref_lengths += len;
            best = best.min(edits);
        }
        let avg_ref_len = if references.is_empty() {
            0.0
        } else {
            ref_lengths as f64 / references.len() as f64
        };
        vec![best as f64, avg_ref_len]
    }

    fn score_from_statistics(&self, statistics: &[f64]) -> f64 {
        let (edits, ref_len) = (statistics[0], statistics[1]);
        let score = if ref_len > 0.0 {
            edits / ref_len
        } else if edits > 0.0 {
            1.0
        } else {
            0.0
        };
        100.0 * score
    }

    fn signature(&self, nrefs: RefCount) -> Signature {
        let t = self.tokenizer;
        Signature::new(nrefs, SACREBLEU_VERSION)
            .with("case", "c", if t.case_sensitive { "mixed" } else { "lc" })
            .with("tok", "t", "tercom")
            .with("norm", "nr", yes_no(t.normalized))
            .with("punct", "pn", yes_no(!t.no_punct))
            .with("asian", "as", "no")
    }

    fn lower_is_better(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ter(h: &str, r: &str) -> (i64, usize) {
        let h: Vec<&str> = h.split(' ').filter(|w| !w.is_empty()).collect();
        let r: Vec<&str> = r.split(' ').filter(|w| !w.is_empty()).collect();
        translation_edit_rate(&h, &r)
    }

    #[test]
    fn counts_a_block_shift_as_one_edit() {
        assert_eq!(ter("b c a", "a b c"), (1, 3));
        assert_eq!(ter("", "a b"), (2, 2));
        assert_eq!(ter("a b", ""), (2, 0));
    }
}
