//! nrvlm-metrics: BLEU, ROUGE, chrF, TER, CIDEr-D and significance tests that
//! reproduce sacrebleu 2.6.0, nltk 3.10, rouge-score 0.1.2 and pycocoevalcap 1.2
//! exactly, with signatures that say which one produced a number; plus two that see
//! meaning rather than wording: sentence-embedding similarity (all-MiniLM-L6-v2) and
//! grounded step accuracy (against the step's facts).
//!
//! ```
//! use nrvlm_metrics::{corpus_score, Bleu, Corpus};
//! let corpus = Corpus::from_streams(
//!     vec!["open the top drawer".into()],
//!     vec![vec!["open the top drawer".into()]],
//! );
//! assert!((corpus_score(&Bleu::default(), &corpus) - 100.0).abs() < 1e-9);
//! ```

pub mod bleu;
pub mod chrf;
pub mod cli;
pub mod coco;
pub mod correlation;
pub mod embedding;
pub mod error;
pub mod grounded;
pub mod input;
pub mod metric;
pub mod ngrams;
pub mod nltk_bleu;
pub mod numpy_rng;
pub mod pystr;
pub mod rates;
pub mod rouge;
pub mod signature;
pub mod significance;
pub mod ter;
pub mod tokenize;

pub use bleu::{Bleu, BleuScore, Smoothing};
pub use chrf::Chrf;
pub use embedding::EmbeddingSimilarity;
pub use error::{MetricsError, Result};
pub use grounded::{GroundedCounts, Grounding, StepFacts, StepGrounding};
pub use metric::{corpus_score, corpus_statistics, segment_scores, sum_statistics, Corpus, Metric};
pub use nltk_bleu::{NltkBleu, NltkCorpusBleu};
pub use nrvlm_core::records::InstructionRecord;
pub use rouge::{Prf, Rouge, RougeF};
pub use signature::{RefCount, Signature};
pub use ter::Ter;
pub use tokenize::BleuTokenizer;

/// The sacrebleu release whose behaviour BLEU, chrF and TER reproduce.
pub const SACREBLEU_VERSION: &str = "2.6.0";
