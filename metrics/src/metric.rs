//! The common interface of corpus metrics and the helpers that drive it.
//!
//! As in sacrebleu, a metric turns each segment into a vector of sufficient
//! statistics; the corpus score is a function of their element-wise sum. This
//! is what makes bootstrap resampling and paired tests generic over metrics.

use rayon::prelude::*;

use crate::signature::{RefCount, Signature};

/// A corpus-level metric with additive per-segment statistics.
pub trait Metric: Send + Sync {
    /// The metric's name as the reference library prints it (`BLEU`, `chrF2++`, `TER`, ...).
    fn name(&self) -> String;

    /// Sufficient statistics of one segment against its references.
    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64>;

    /// The score (0-100) from statistics summed over segments.
    fn score_from_statistics(&self, statistics: &[f64]) -> f64;

    /// The signature for a corpus with `nrefs` references per segment.
    fn signature(&self, nrefs: RefCount) -> Signature;

    /// Whether a lower score is better (TER).
    fn lower_is_better(&self) -> bool {
        false
    }

    /// Work done once for a corpus before its segments are scored, where batching pays
    /// (the embedding metric encodes every text in a few batches); errors surface here.
    /// The default does nothing.
    fn prepare(&self, _corpus: &Corpus) -> crate::Result<()> {
        Ok(())
    }
}

/// Hypotheses with their references: `references[i]` holds every reference of segment `i`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Corpus {
    pub hypotheses: Vec<String>,
    pub references: Vec<Vec<String>>,
}

impl Corpus {
    /// A corpus from one hypothesis stream and parallel reference streams.
    ///
    /// # Panics
    /// If a reference stream is shorter than the hypotheses (`input::load_corpus`
    /// checks this for files and reports it as an error).
    pub fn from_streams(hypotheses: Vec<String>, reference_streams: Vec<Vec<String>>) -> Self {
        // Moved, not cloned: stream r's line i becomes reference r of segment i.
        let n = hypotheses.len();
        let mut references: Vec<Vec<String>> = (0..n)
            .map(|_| Vec::with_capacity(reference_streams.len()))
            .collect();
        for stream in reference_streams {
            assert!(
                stream.len() >= n,
                "a reference stream shorter than the hypotheses"
            );
            for (segment, r) in references.iter_mut().zip(stream) {
                segment.push(r);
            }
        }
        Corpus {
            hypotheses,
            references,
        }
    }

    pub fn len(&self) -> usize {
        self.hypotheses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hypotheses.is_empty()
    }

    /// The same references with other hypotheses (for comparing systems).
    pub fn with_hypotheses(&self, hypotheses: Vec<String>) -> Self {
        Corpus {
            hypotheses,
            references: self.references.clone(),
        }
    }

    pub fn ref_count(&self) -> RefCount {
        RefCount::from_counts(self.references.iter().map(Vec::len))
    }

    /// Segment `i` as borrowed strings.
    pub fn segment(&self, i: usize) -> (&str, Vec<&str>) {
        (
            &self.hypotheses[i],
            self.references[i].iter().map(String::as_str).collect(),
        )
    }
}

/// Per-segment statistics for the whole corpus, in segment order (parallel over segments).
pub fn corpus_statistics(metric: &dyn Metric, corpus: &Corpus) -> Vec<Vec<f64>> {
    (0..corpus.len())
        .into_par_iter()
        .map(|i| {
            let (hyp, refs) = corpus.segment(i);
            metric.segment_statistics(hyp, &refs)
        })
        .collect()
}

/// Element-wise sum of segment statistics, in segment order (so results do not
/// depend on the number of threads).
pub fn sum_statistics(stats: &[Vec<f64>]) -> Vec<f64> {
    let width = stats.first().map_or(0, Vec::len);
    let mut total = vec![0.0; width];
    for row in stats {
        for (t, v) in total.iter_mut().zip(row) {
            *t += v;
        }
    }
    total
}

/// The corpus score of a metric.
pub fn corpus_score(metric: &dyn Metric, corpus: &Corpus) -> f64 {
    metric.score_from_statistics(&sum_statistics(&corpus_statistics(metric, corpus)))
}

/// One score per segment, each computed from that segment's statistics alone.
pub fn segment_scores(metric: &dyn Metric, corpus: &Corpus) -> Vec<f64> {
    corpus_statistics(metric, corpus)
        .iter()
        .map(|s| metric.score_from_statistics(s))
        .collect()
}
