//! Loading hypotheses and references from plain text or instruction JSONL.
//!
//! Plain text: one segment per line (an empty line is an empty segment), every
//! file the same number of lines, `-` reads standard input. JSONL (by the
//! `.jsonl` extension): records joined on (episode, step); a reference file may
//! hold several records per step, and several reference files add up.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{MetricsError, Result};
use crate::metric::Corpus;
use nrvlm_core::error::io;
use nrvlm_core::records::{read_records, InstructionRecord};
use nrvlm_core::CoreError;

fn is_jsonl(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("jsonl"))
}

/// Reads a plain-text file (or stdin for `-`) as lines, rejecting invalid UTF-8 by line.
pub fn read_lines(path: &Path) -> Result<Vec<String>> {
    let bytes = if path == Path::new("-") {
        let mut buf = Vec::new();
        std::io::stdin().read_to_end(&mut buf).map_err(io(path))?;
        buf
    } else {
        std::fs::read(path).map_err(io(path))?
    };
    // One UTF-8 check of the whole file (SIMD: std's is several times slower on non-ASCII
    // text; on failure std's finds the first bad byte, whose line is the error's), then
    // lines as `split_lines` cuts them.
    let text = simdutf8::basic::from_utf8(&bytes).or_else(|_| {
        std::str::from_utf8(&bytes).map_err(|e| CoreError::InvalidUtf8 {
            path: path.to_path_buf(),
            line: bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1,
        })
    })?;
    if text.is_empty() {
        return Ok(Vec::new());
    }
    let body = text.strip_suffix('\n').unwrap_or(text);
    Ok(body
        .split('\n')
        .map(|l| l.strip_suffix('\r').unwrap_or(l).to_string())
        .collect())
}

/// Segment keys of a JSONL corpus, in hypothesis order.
pub type SegmentKeys = Vec<(String, u32)>;

/// Hypotheses and references, and the (episode, step) keys when read from JSONL.
#[derive(Clone, Debug, Default)]
pub struct LoadedCorpus {
    pub corpus: Corpus,
    pub keys: Option<SegmentKeys>,
}

/// Segments longer than this many whitespace-separated words are refused by default:
/// TER's shift search and ROUGE-L's LCS take time and memory that grow with the square
/// of a segment's length (a 5 MB line needs tens of GB).
pub const DEFAULT_MAX_SEGMENT_WORDS: usize = 1000;

/// Standard input can be read once: at most one of the files may be `-`.
pub fn check_stdin_once<'a>(paths: impl IntoIterator<Item = &'a Path>) -> Result<()> {
    if paths.into_iter().filter(|p| *p == Path::new("-")).count() > 1 {
        return Err(MetricsError::Input {
            message: "standard input can be read once: give `-` for at most one of the hypothesis and \
                      reference files"
                .to_string(),
        });
    }
    Ok(())
}

/// Loads a hypothesis file against one or more reference files.
pub fn load_corpus(hyp: &Path, refs: &[PathBuf]) -> Result<LoadedCorpus> {
    if refs.is_empty() {
        return Err(MetricsError::Input {
            message: "at least one --ref is required".to_string(),
        });
    }
    check_stdin_once(std::iter::once(hyp).chain(refs.iter().map(PathBuf::as_path)))?;
    let jsonl_refs = refs.iter().filter(|r| is_jsonl(r)).count();
    match (is_jsonl(hyp), jsonl_refs) {
        (false, 0) => load_plain(hyp, refs),
        (true, n) if n == refs.len() => load_jsonl(hyp, refs),
        _ => Err(MetricsError::Input {
            message: format!(
                "{}: hypotheses and references must all be plain text or all be .jsonl",
                hyp.display()
            ),
        }),
    }
}

fn load_plain(hyp: &Path, refs: &[PathBuf]) -> Result<LoadedCorpus> {
    let hypotheses = read_lines(hyp)?;
    if hypotheses.is_empty() {
        return Err(MetricsError::Input {
            message: format!("{}: no segments", hyp.display()),
        });
    }
    let mut streams = Vec::with_capacity(refs.len());
    for r in refs {
        let lines = read_lines(r)?;
        if lines.len() != hypotheses.len() {
            return Err(MetricsError::LineCountMismatch {
                path: r.clone(),
                found: lines.len(),
                reference: hyp.to_path_buf(),
                expected: hypotheses.len(),
            });
        }
        streams.push(lines);
    }
    Ok(LoadedCorpus {
        corpus: Corpus::from_streams(hypotheses, streams),
        keys: None,
    })
}

fn load_jsonl(hyp: &Path, refs: &[PathBuf]) -> Result<LoadedCorpus> {
    let hyp_records = read_records(hyp)?;
    let ref_records = refs
        .iter()
        .map(|r| Ok((r.clone(), read_records(r)?)))
        .collect::<Result<Vec<_>>>()?;
    join_records(hyp, hyp_records, ref_records)
}

/// Joins hypothesis records with reference records on (episode, step).
/// `hyp_path` and each reference path name the sources in errors.
pub fn join_records(
    hyp_path: &Path,
    hyp_records: Vec<(usize, InstructionRecord)>,
    ref_records: Vec<(PathBuf, Vec<(usize, InstructionRecord)>)>,
) -> Result<LoadedCorpus> {
    if hyp_records.is_empty() {
        return Err(MetricsError::Input {
            message: format!("{}: no records", hyp_path.display()),
        });
    }
    let mut index: HashMap<(String, u32), usize> = HashMap::new();
    let mut keys = Vec::with_capacity(hyp_records.len());
    let mut hypotheses = Vec::with_capacity(hyp_records.len());
    let mut hyp_lines = Vec::with_capacity(hyp_records.len());
    for (line, rec) in hyp_records {
        let key = (rec.episode.clone(), rec.step);
        if index.insert(key.clone(), keys.len()).is_some() {
            return Err(MetricsError::DuplicateRecord {
                path: hyp_path.to_path_buf(),
                line,
                episode: rec.episode,
                step: rec.step,
            });
        }
        keys.push(key);
        hypotheses.push(rec.text);
        hyp_lines.push(line);
    }
    let mut references: Vec<Vec<String>> = vec![Vec::new(); keys.len()];
    for (path, records) in ref_records {
        for (line, rec) in records {
            match index.get(&(rec.episode.clone(), rec.step)) {
                Some(&i) => references[i].push(rec.text),
                None => {
                    return Err(MetricsError::UnmatchedReference {
                        path,
                        line,
                        episode: rec.episode,
                        step: rec.step,
                    })
                }
            }
        }
    }
    if let Some(i) = references.iter().position(Vec::is_empty) {
        return Err(MetricsError::MissingReference {
            path: hyp_path.to_path_buf(),
            line: hyp_lines[i],
            episode: keys[i].0.clone(),
            step: keys[i].1,
        });
    }
    Ok(LoadedCorpus {
        corpus: Corpus {
            hypotheses,
            references,
        },
        keys: Some(keys),
    })
}

/// Loads a second system against the same references, aligned to `base`'s segments.
pub fn load_system(base: &LoadedCorpus, hyp: &Path, refs: &[PathBuf]) -> Result<Corpus> {
    let other = load_corpus(hyp, refs)?;
    match (&base.keys, &other.keys) {
        (Some(base_keys), Some(other_keys)) => {
            let map: HashMap<&(String, u32), &String> =
                other_keys.iter().zip(&other.corpus.hypotheses).collect();
            let mut hyps = Vec::with_capacity(base_keys.len());
            for k in base_keys {
                let text = map.get(k).ok_or_else(|| MetricsError::Input {
                    message: format!("{}: no record for episode '{}' step {}", hyp.display(), k.0, k.1),
                })?;
                hyps.push((*text).clone());
            }
            Ok(base.corpus.with_hypotheses(hyps))
        }
        _ => Ok(other.corpus),
    }
}

/// Refuses a segment (hypothesis or reference) of more than `limit` words, naming its
/// file and line (plain text) or its episode and step (JSONL).
pub fn check_segment_words(loaded: &LoadedCorpus, hyp: &Path, refs: &[PathBuf], limit: usize) -> Result<()> {
    // A text of at most `limit` bytes cannot hold more than `limit` words: only longer
    // ones are counted (the check then costs next to nothing on ordinary corpora).
    let too_long = |text: &str| {
        if text.len() <= limit {
            return None;
        }
        let n = text.split_whitespace().count();
        (n > limit).then_some(n)
    };
    let refuse = |place: String, words: usize| MetricsError::Input {
        message: format!(
            "{place}: {words} words, over the limit of {limit} words per segment (TER and ROUGE-L take \
             time and memory quadratic in a segment's length; --max-segment-words raises it)"
        ),
    };
    let corpus = &loaded.corpus;
    for (i, h) in corpus.hypotheses.iter().enumerate() {
        let place = |path: &Path| match &loaded.keys {
            Some(keys) => format!("{}: episode '{}' step {}", path.display(), keys[i].0, keys[i].1),
            None => format!("{} line {}", path.display(), i + 1),
        };
        if let Some(n) = too_long(h) {
            return Err(refuse(place(hyp), n));
        }
        for (r, text) in corpus.references[i].iter().enumerate() {
            if let Some(n) = too_long(text) {
                // Plain text: stream r is file r; JSONL merges the files by key.
                let path = match &loaded.keys {
                    None => refs.get(r).map_or(hyp, PathBuf::as_path),
                    Some(_) if refs.len() == 1 => refs[0].as_path(),
                    Some(_) => return Err(refuse(format!("{} (a reference of)", place(hyp)), n)),
                };
                return Err(refuse(place(path), n));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::read_lines;

    #[test]
    fn lines_are_cut_as_split_lines_and_bad_utf8_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&[u8], Vec<&str>); 4] = [
            (b"a\nb\n", vec!["a", "b"]),
            (b"a\r\n\nb", vec!["a", "", "b"]),
            (b"", vec![]),
            (b"\n", vec![""]),
        ];
        for (bytes, want) in cases {
            let p = dir.path().join("t.txt");
            std::fs::write(&p, bytes).unwrap();
            assert_eq!(read_lines(&p).unwrap(), want);
            let split: Vec<String> = nrvlm_core::records::split_lines(bytes)
                .into_iter()
                .map(|l| String::from_utf8(l.to_vec()).unwrap())
                .collect();
            assert_eq!(read_lines(&p).unwrap(), split);
        }
        let p = dir.path().join("bad.txt");
        std::fs::write(&p, b"ok\nfine\nbad \xff here\nok\n").unwrap();
        let e = read_lines(&p).unwrap_err().to_string();
        assert!(e.contains(":3"), "{e}");
    }
}
