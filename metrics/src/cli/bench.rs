//! `bench`: our metrics against the Python reference libraries, timed in the same
//! run on the same generated corpus (single thread and all cores), plus a check
//! that time grows linearly with corpus size.

use nrvlm_core::Rng;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::ProgressBar;
use serde_json::{json, Value};

use super::{to_json, Format, FormatArgs};
use crate::chrf::Chrf;
use crate::metric::{corpus_score, Corpus};
use crate::rouge::Rouge;
use crate::{Bleu, NltkBleu, Ter};
use nrvlm_core::Table;

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Segments in the generated corpus.
    #[arg(long, default_value_t = 20_000)]
    pub segments: usize,
    /// Seed of the generated corpus.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// Python interpreter with sacrebleu, rouge-score and nltk installed.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Skip the Python side (Rust timings only).
    #[arg(long)]
    pub no_python: bool,
    /// Repetitions of each Rust timing (the fastest is kept, as `timeit` does).
    #[arg(long, default_value_t = 10)]
    pub repeat: usize,
    /// Also write the two generated corpora here, as `hyp.txt` / `ref.txt` and
    /// `non-ascii-hyp.txt` / `non-ascii-ref.txt`, one segment per line (to time or
    /// check other tools on them).
    #[arg(long, value_name = "DIR")]
    pub write_corpus: Option<PathBuf>,
    #[command(flatten)]
    pub format: FormatArgs,
}

fn pick<'a>(rng: &mut Rng, words: &[&'a str]) -> &'a str {
    words[rng.below(words.len())]
}

const VERBS: &[&str] = &[
    "Open", "Close", "Push", "Pull", "Grasp", "Lift", "Rotate", "Turn", "Place", "Move", "Slide",
];
const OBJECTS: &[&str] = &[
    "drawer", "handle", "button", "tap", "lid", "box", "cup", "block", "plate", "door",
];
const ADJECTIVES: &[&str] = &[
    "top", "middle", "bottom", "red", "green", "blue", "left", "right", "small",
];
const FILLERS: &[&str] = &[
    "the", "a", "of", "to", "on", "then", "and", "slowly", "until", "it", "is", "fully",
];

/// A generated instruction corpus: references and perturbed hypotheses.
pub fn generate_corpus(segments: usize, seed: u64) -> Corpus {
    let mut rng = Rng::new(seed);
    let mut hyps = Vec::with_capacity(segments);
    let mut refs = Vec::with_capacity(segments);
    for _ in 0..segments {
        let mut words: Vec<&str> = vec![
            pick(&mut rng, VERBS),
            "the",
            pick(&mut rng, ADJECTIVES),
            pick(&mut rng, OBJECTS),
        ];
        for _ in 0..4 + rng.below(12) {
            let pool = [FILLERS, OBJECTS, ADJECTIVES][rng.below(3)];
            words.push(pick(&mut rng, pool));
        }
        let reference = format!("{}.", words.join(" "));
        for _ in 0..rng.below(5) {
            let i = rng.below(words.len());
            match rng.below(3) {
                0 if words.len() > 2 => {
                    words.remove(i);
                }
                1 => words.insert(i, pick(&mut rng, FILLERS)),
                _ => words[i] = pick(&mut rng, OBJECTS),
            }
        }
        hyps.push(format!(
            "{}{}",
            words.join(" "),
            if rng.below(2) == 0 { "." } else { "" }
        ));
        refs.push(vec![reference]);
    }
    Corpus {
        hypotheses: hyps,
        references: refs,
    }
}

/// Accented and non-Latin words of the non-ASCII corpus.
const FOREIGN_WORDS: &[&str] = &[
    "tiroir",
    "poignée",
    "ouvrez",
    "fermez",
    "à",
    "côté",
    "Schublade",
    "öffnen",
    "Griff",
    "grün",
    "weiß",
    "cajón",
    "abrir",
    "tapa",
    "niño",
    "låda",
    "rød",
    "ящик",
    "открой",
    "ручку",
    "引き出し",
    "開ける",
    "把手",
    "蓋",
    "Ωμέγα",
    "naïve",
    "façade",
];
/// Unicode punctuation and signs (13a leaves them in their words; sacrebleu's `intl` would not).
const UNICODE_MARKS: &[&str] = &[
    "“", "”", "‘", "’", "—", "–", "…", "«", "»", "¿", "¡", "•", "°", "€", "±", "×", "→", "½",
];
/// Numbers and ASCII symbols, which 13a's rules split.
const NUMBERS_AND_SYMBOLS: &[&str] = &[
    "3.5", "12", "1,000", "10-15", "0.25m", "2x", "#3", "50%", "$4", "(", ")", "/", ":", ";", "&amp;",
    "&quot;", "<", ">", "-", "'", "!", "?", "e.g.", "it's",
];
/// Spacing between words: mostly one space; repeated spaces, a tab, and Unicode spaces
/// (no-break, thin, ideographic), which Python's `str.split` splits on.
const SPACERS: &[&str] = &[
    " ", " ", " ", " ", " ", " ", "  ", "   ", "\t", "\u{a0}", "\u{2009}", "\u{3000}",
];

/// A generated corpus of the same shape with non-ASCII text: accented and non-Latin
/// words, Unicode punctuation, digits, symbols, entities and odd spacing mixed into the
/// instructions (no line separators, so every segment stays one line).
pub fn generate_unicode_corpus(segments: usize, seed: u64) -> Corpus {
    let mut rng = Rng::new(seed);
    let word = |rng: &mut Rng| -> &'static str {
        match rng.below(6) {
            0 => pick(rng, FOREIGN_WORDS),
            1 => pick(rng, UNICODE_MARKS),
            2 => pick(rng, NUMBERS_AND_SYMBOLS),
            3 => pick(rng, OBJECTS),
            4 => pick(rng, ADJECTIVES),
            _ => pick(rng, FILLERS),
        }
    };
    let join = |rng: &mut Rng, words: &[&str]| -> String {
        let mut line = String::new();
        for (i, w) in words.iter().enumerate() {
            if i > 0 {
                line.push_str(pick(rng, SPACERS));
            }
            line.push_str(w);
        }
        line
    };
    let mut hyps = Vec::with_capacity(segments);
    let mut refs = Vec::with_capacity(segments);
    for _ in 0..segments {
        let mut words: Vec<&str> = vec![pick(&mut rng, VERBS), pick(&mut rng, FOREIGN_WORDS)];
        for _ in 0..4 + rng.below(12) {
            words.push(word(&mut rng));
        }
        let reference = format!("{}.", join(&mut rng, &words));
        for _ in 0..rng.below(5) {
            let i = rng.below(words.len());
            match rng.below(3) {
                0 if words.len() > 2 => {
                    words.remove(i);
                }
                1 => words.insert(i, word(&mut rng)),
                _ => words[i] = pick(&mut rng, FOREIGN_WORDS),
            }
        }
        let lead = if rng.below(8) == 0 { " " } else { "" };
        hyps.push(format!(
            "{lead}{}{}",
            join(&mut rng, &words),
            if rng.below(2) == 0 { "…" } else { "" }
        ));
        refs.push(vec![reference]);
    }
    Corpus {
        hypotheses: hyps,
        references: refs,
    }
}

const PYTHON_BENCH: &str = r#"
import json, sys, time
hyps = open(sys.argv[1], encoding="utf-8").read().split("\n")[:-1]
refs = open(sys.argv[2], encoding="utf-8").read().split("\n")[:-1]
out = {}
def timed(name, fn, repeat=1):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter(); fn(); best = min(best, time.perf_counter() - t)
    out[name] = best
from sacrebleu.metrics import BLEU, CHRF, TER
# BLEU, the ratio the targets are about: the fastest of 3, like our side's fastest of N.
timed("bleu", lambda: BLEU().corpus_score(hyps, [refs]), 3)
if sys.argv[3:] == ["bleu-only"]:
    print(json.dumps(out)); sys.exit()
timed("sentence_bleu", lambda: [BLEU(effective_order=True).sentence_score(h, [r]) for h, r in zip(hyps, refs)])
timed("chrf", lambda: CHRF().corpus_score(hyps, [refs]))
timed("ter", lambda: TER().corpus_score(hyps, [refs]))
from rouge_score import rouge_scorer
sc = rouge_scorer.RougeScorer(["rouge1", "rouge2", "rougeL", "rougeLsum"], use_stemmer=True)
timed("rouge", lambda: [sc.score(r, h) for h, r in zip(hyps, refs)])
from nltk.translate.bleu_score import corpus_bleu
timed("nltk_bleu", lambda: corpus_bleu([[r.split()] for r in refs], [h.split() for h in hyps]))
import sacrebleu, nltk
out["versions"] = {"sacrebleu": sacrebleu.__version__, "nltk": nltk.__version__, "python": sys.version.split()[0]}
print(json.dumps(out))
"#;

fn run_python(python: &str, hyp: &Path, reference: &Path, bleu_only: bool) -> Result<Value> {
    let output = Command::new(python)
        .arg("-c")
        .arg(PYTHON_BENCH)
        .arg(hyp)
        .arg(reference)
        .args(bleu_only.then_some("bleu-only"))
        .output()
        .with_context(|| format!("could not run {python}"))?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        let last = err.lines().last().unwrap_or("failed").to_string();
        anyhow::bail!("{python}: {last}");
    }
    serde_json::from_slice(&output.stdout).context("python bench printed no JSON")
}

/// The benchmarked operations: name, description, and how Rust runs it.
type Task = (&'static str, &'static str, Box<dyn Fn(&Corpus) + Sync>);

fn tasks() -> Vec<Task> {
    vec![
        (
            "bleu",
            "corpus BLEU (sacrebleu)",
            Box::new(|c| {
                std::hint::black_box(corpus_score(&Bleu::default(), c));
            }),
        ),
        (
            "sentence_bleu",
            "sentence BLEU x N (sacrebleu)",
            Box::new(|c| {
                std::hint::black_box(crate::segment_scores(&Bleu::default().sentence(), c));
            }),
        ),
        (
            "chrf",
            "chrF2 (sacrebleu)",
            Box::new(|c| {
                std::hint::black_box(corpus_score(&Chrf::default(), c));
            }),
        ),
        (
            "ter",
            "TER (sacrebleu)",
            Box::new(|c| {
                std::hint::black_box(corpus_score(&Ter::default(), c));
            }),
        ),
        (
            "rouge",
            "ROUGE 1/2/L/Lsum + stemmer (rouge-score)",
            Box::new(|c| {
                let r = Rouge::new(true);
                let scores: Vec<_> = {
                    use rayon::prelude::*;
                    (0..c.len())
                        .into_par_iter()
                        .map(|i| {
                            let (h, refs) = c.segment(i);
                            r.score_segment(h, &refs)
                        })
                        .collect()
                };
                std::hint::black_box(scores);
            }),
        ),
        (
            "nltk_bleu",
            "corpus BLEU (nltk)",
            Box::new(|c| {
                std::hint::black_box(NltkBleu::default().corpus_bleu(&c.hypotheses, &c.references).ok());
            }),
        ),
    ]
}

fn time_with_threads(
    threads: usize,
    repeat: usize,
    f: &(dyn Fn(&Corpus) + Sync),
    corpus: &Corpus,
) -> Result<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        pool.install(|| f(corpus));
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

/// A generated corpus as two line files: hypotheses, and each segment's reference.
fn write_corpus(corpus: &Corpus, hyp: &Path, reference: &Path) -> Result<()> {
    write_lines(hyp, corpus.hypotheses.iter().cloned())?;
    write_lines(reference, corpus.references.iter().map(|r| r[0].clone()))
}

fn write_lines(path: &Path, lines: impl Iterator<Item = String>) -> Result<()> {
    let mut s = String::new();
    for l in lines {
        s.push_str(&l);
        s.push('\n');
    }
    nrvlm_core::fs::write_atomic(path, s.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

pub fn bench(a: &BenchArgs) -> Result<String> {
    anyhow::ensure!(a.segments >= 4, "--segments must be at least 4");
    let corpus = generate_corpus(a.segments, a.seed);
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let tasks = tasks();
    let progress = if nrvlm_core::log::quiet() {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((tasks.len() * 2 + 9) as u64)
    };

    let mut rust = Vec::new();
    for (name, _, f) in &tasks {
        let one = time_with_threads(1, a.repeat, f.as_ref(), &corpus)?;
        progress.inc(1);
        let all = time_with_threads(cores, a.repeat, f.as_ref(), &corpus)?;
        progress.inc(1);
        rust.push((*name, one, all));
    }

    // Linear growth: single-thread time per segment at a quarter, half and all of the corpus.
    let mut growth = Vec::new();
    for (name, _, f) in tasks.iter().filter(|t| t.0 == "bleu" || t.0 == "rouge") {
        for frac in [4, 2, 1] {
            let n = a.segments / frac;
            let sub = Corpus {
                hypotheses: corpus.hypotheses[..n].to_vec(),
                references: corpus.references[..n].to_vec(),
            };
            let secs = time_with_threads(1, a.repeat, f.as_ref(), &sub)?;
            growth.push((*name, n, secs));
            progress.inc(1);
        }
    }

    // The corpus as files: for the whole command (a process reading, tokenizing, scoring
    // and printing, one thread) and for the Python side.
    let dir: PathBuf = std::env::temp_dir().join(format!("nrvlm-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let hyp = dir.join("hyp.txt");
    let reference = dir.join("ref.txt");
    let python_bleu = |bleu_only: bool| {
        if a.no_python {
            Err(anyhow::anyhow!("skipped (--no-python)"))
        } else {
            run_python(&a.python, &hyp, &reference, bleu_only)
        }
    };
    write_corpus(&corpus, &hyp, &reference)?;
    let process = time_bleu_process(&hyp, &reference, a.repeat);
    progress.inc(1);
    let python = python_bleu(false);
    // The same on the non-ASCII corpus: BLEU in process and as a command.
    let unicode = generate_unicode_corpus(a.segments, a.seed);
    let unicode_bleu = time_with_threads(1, a.repeat, tasks[0].2.as_ref(), &unicode)?;
    progress.inc(1);
    if let Some(out) = &a.write_corpus {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        write_corpus(&corpus, &out.join("hyp.txt"), &out.join("ref.txt"))?;
        write_corpus(
            &unicode,
            &out.join("non-ascii-hyp.txt"),
            &out.join("non-ascii-ref.txt"),
        )?;
    }
    write_corpus(&unicode, &hyp, &reference)?;
    let unicode_process = time_bleu_process(&hyp, &reference, a.repeat);
    progress.inc(1);
    let unicode_python = python_bleu(true);
    let _ = std::fs::remove_dir_all(&dir);
    progress.finish_and_clear();
    let process = process?;
    let unicode_process = unicode_process?;
    let unicode_py = unicode_python.as_ref().ok().and_then(|v| v["bleu"].as_f64());

    let targets = |name: &str| match name {
        "bleu" => Some(50.0),
        "rouge" => Some(30.0),
        _ => None,
    };
    let py_secs = |name: &str| python.as_ref().ok().and_then(|v| v[name].as_f64());
    Ok(match a.format.format {
        Format::Json => {
            let rows: Vec<Value> = rust
                .iter()
                .map(|(name, one, all)| {
                    let py = py_secs(name);
                    json!({
                        "metric": name, "rust_1_thread_s": one, "rust_all_threads_s": all, "threads": cores,
                        "python_s": py, "speedup_1_thread": py.map(|p| p / one), "target_speedup": targets(name),
                    })
                })
                .collect();
            let growth: Vec<Value> = growth
                .iter()
                .map(|(m, n, s)| json!({"metric": m, "segments": n, "seconds": s, "us_per_segment": s * 1e6 / *n as f64}))
                .collect();
            let py = py_secs("bleu");
            let whole = json!({
                "command": "nrvlm-metrics bleu --hyp FILE --ref FILE", "threads": 1, "seconds": process,
                "python_s": py, "speedup": py.map(|p| p / process), "target_speedup": 50.0,
            });
            let unicode = json!({
                "bleu_rust_1_thread_s": unicode_bleu, "whole_command_s": unicode_process, "python_bleu_s": unicode_py,
                "speedup_1_thread": unicode_py.map(|p| p / unicode_bleu),
                "whole_command_speedup": unicode_py.map(|p| p / unicode_process), "target_speedup": 50.0,
            });
            to_json(&json!({
                "segments": a.segments, "seed": a.seed, "rows": rows, "whole_command": whole,
                "non_ascii_corpus": unicode, "growth": growth,
                "python": python.as_ref().map_or_else(|e| json!({"error": e.to_string()}), |v| v["versions"].clone()),
            }))
        }
        Format::Text => {
            let mut t = Table::new([
                "metric".to_string(),
                "rust 1 thread ms".to_string(),
                format!("rust {cores} threads ms"),
                "python ms".to_string(),
                "speed-up (1 thread)".to_string(),
                "target".to_string(),
            ]);
            for ((name, desc, _), (_, one, all)) in tasks.iter().zip(&rust) {
                let py = py_secs(name);
                t.row([
                    desc.to_string(),
                    format!("{:.1}", one * 1e3),
                    format!("{:.1}", all * 1e3),
                    py.map_or("-".to_string(), |p| format!("{:.0}", p * 1e3)),
                    py.map_or("-".to_string(), |p| format!("{:.0}x", p / one)),
                    targets(name).map_or("-".to_string(), |x| format!(">= {x:.0}x")),
                ]);
            }
            let py = py_secs("bleu");
            t.row([
                "nrvlm-metrics bleu, whole process".to_string(),
                format!("{:.1}", process * 1e3),
                "-".to_string(),
                py.map_or("-".to_string(), |p| format!("{:.0}", p * 1e3)),
                py.map_or("-".to_string(), |p| format!("{:.0}x", p / process)),
                ">= 50x".to_string(),
            ]);
            for (desc, secs) in [
                ("corpus BLEU (sacrebleu), non-ASCII corpus", unicode_bleu),
                (
                    "nrvlm-metrics bleu, whole process, non-ASCII corpus",
                    unicode_process,
                ),
            ] {
                t.row([
                    desc.to_string(),
                    format!("{:.1}", secs * 1e3),
                    "-".to_string(),
                    unicode_py.map_or("-".to_string(), |p| format!("{:.0}", p * 1e3)),
                    unicode_py.map_or("-".to_string(), |p| format!("{:.0}x", p / secs)),
                    ">= 50x".to_string(),
                ]);
            }
            let mut out = format!(
                "{} generated segments (seed {}), best of {}\n\n",
                a.segments, a.seed, a.repeat
            );
            out.push_str(&t.render());
            out.push_str(
                "\n(whole process: `nrvlm-metrics bleu --hyp FILE --ref FILE` run as a command with \
                 RAYON_NUM_THREADS=1, reading, tokenizing, scoring and printing, against sacrebleu's \
                 in-process corpus BLEU; the non-ASCII corpus mixes accented and non-Latin words, \
                 Unicode punctuation, digits, symbols, entities, tabs and Unicode spaces into the same \
                 instructions)\n",
            );
            let mut g = Table::new(["metric", "segments", "ms (1 thread)", "µs / segment"]);
            for (m, n, s) in &growth {
                g.row([
                    m.to_string(),
                    n.to_string(),
                    format!("{:.1}", s * 1e3),
                    format!("{:.2}", s * 1e6 / *n as f64),
                ]);
            }
            out.push('\n');
            out.push_str(&g.render());
            match &python {
                Ok(v) => out.push_str(&format!("\npython side: {}\n", v["versions"])),
                Err(e) => out.push_str(&format!("\npython side: {e}\n")),
            }
            out
        }
    })
}

/// The fastest of `repeat` runs of the `bleu` command as its own process on one thread:
/// this binary (`nrvlm-metrics`, or `nrvlm metrics` when run from the umbrella).
fn time_bleu_process(hyp: &Path, reference: &Path, repeat: usize) -> Result<f64> {
    let exe = std::env::current_exe().context("finding this binary")?;
    let umbrella = exe.file_stem().is_some_and(|n| n.to_string_lossy() == "nrvlm");
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let mut cmd = Command::new(&exe);
        if umbrella {
            cmd.arg("metrics");
        }
        cmd.arg("bleu").arg("--hyp").arg(hyp).arg("--ref").arg(reference);
        cmd.env("RAYON_NUM_THREADS", "1");
        let t = Instant::now();
        let out = cmd
            .output()
            .with_context(|| format!("running {}", exe.display()))?;
        let secs = t.elapsed().as_secs_f64();
        anyhow::ensure!(
            out.status.success(),
            "the bleu command failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        best = best.min(secs);
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::generate_corpus;

    #[test]
    fn corpus_is_deterministic() {
        assert_eq!(generate_corpus(50, 3), generate_corpus(50, 3));
        assert_ne!(generate_corpus(50, 3), generate_corpus(50, 4));
    }
}
