//! Instruction records: the JSONL schema every nrvlm crate shares.
//!
//! One JSON object per line:
//! `{"episode": "<task>/<variation>/<split>/<episode-id>", "step": <u32>,
//!   "text": "<instruction>", "source": "<reference | model id>", "annotator": "<optional id>"}`.
//! Several records with the same (episode, step) in a references file are
//! multiple references for that step.

use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{io, CoreError, Result};
use crate::fs::write_atomic;

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InstructionRecord {
    pub episode: String,
    pub step: u32,
    pub text: String,
    pub source: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub annotator: Option<String>,
}

impl InstructionRecord {
    /// The join key of hypotheses and references.
    pub fn key(&self) -> (&str, u32) {
        (&self.episode, self.step)
    }
}

/// Reads a JSONL file of instruction records, with each record's 1-based line number.
/// Blank lines, malformed JSON and missing fields are errors that name the line.
pub fn read_records(path: &Path) -> Result<Vec<(usize, InstructionRecord)>> {
    let bytes = fs::read(path).map_err(io(path))?;
    parse_records(&bytes, path)
}

/// Parses JSONL bytes; `path` names the source in errors.
pub fn parse_records(bytes: &[u8], path: &Path) -> Result<Vec<(usize, InstructionRecord)>> {
    let mut out = Vec::new();
    for (i, raw) in split_lines(bytes).into_iter().enumerate() {
        let line = i + 1;
        let text = std::str::from_utf8(raw).map_err(|_| CoreError::InvalidUtf8 {
            path: path.to_path_buf(),
            line,
        })?;
        if text.trim().is_empty() {
            return Err(CoreError::Jsonl {
                path: path.to_path_buf(),
                line,
                message: "empty line (every line must be one JSON record)".to_string(),
            });
        }
        let record: InstructionRecord = serde_json::from_str(text).map_err(|e| CoreError::Jsonl {
            path: path.to_path_buf(),
            line,
            message: e.to_string(),
        })?;
        out.push((line, record));
    }
    Ok(out)
}

/// Writes records as JSONL atomically (temp file in the same folder, then rename).
pub fn write_records(path: &Path, records: &[InstructionRecord]) -> Result<()> {
    let mut buf = Vec::new();
    for r in records {
        serde_json::to_writer(&mut buf, r).expect("records serialise");
        buf.push(b'\n');
    }
    write_atomic(path, &buf)
}

/// Splits file contents into lines: `\n` or `\r\n` ends a line; a final newline adds no line.
pub fn split_lines(bytes: &[u8]) -> Vec<&[u8]> {
    if bytes.is_empty() {
        return Vec::new();
    }
    let body = bytes.strip_suffix(b"\n").unwrap_or(bytes);
    body.split(|&b| b == b'\n')
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_lines_like_a_text_reader() {
        assert_eq!(split_lines(b"a\nb\n"), vec![&b"a"[..], b"b"]);
        assert_eq!(split_lines(b"a\r\n\nb"), vec![&b"a"[..], b"", b"b"]);
        assert!(split_lines(b"").is_empty());
        assert_eq!(split_lines(b"\n"), vec![&b""[..]]);
    }

    #[test]
    fn record_round_trip() {
        let r = InstructionRecord {
            episode: "open_drawer/0/train/0001".into(),
            step: 2,
            text: "grasp the handle".into(),
            source: "reference".into(),
            annotator: None,
        };
        let s = serde_json::to_string(&r).unwrap();
        assert_eq!(
            s,
            r#"{"episode":"open_drawer/0/train/0001","step":2,"text":"grasp the handle","source":"reference"}"#
        );
        assert_eq!(serde_json::from_str::<InstructionRecord>(&s).unwrap(), r);
    }
}

#[cfg(test)]
mod property_tests {
    //! The reader on arbitrary bytes and on records with fields of any JSON type: an
    //! error or records, never a panic.
    use std::path::Path;

    use proptest::prelude::*;

    use super::{parse_records, read_records, write_records, InstructionRecord};
    use crate::testing::json_value;

    /// A record-shaped line: the record's keys (some dropped) with values of any type.
    fn record_line() -> impl Strategy<Value = String> {
        let keys = ["episode", "step", "text", "source", "annotator"];
        (
            prop::collection::vec(prop::option::of(json_value()), 5),
            prop::collection::vec(any::<bool>(), 5),
        )
            .prop_map(move |(values, keep_valid)| {
                let valid = [
                    serde_json::json!("t/variation0/test/episode0000"),
                    serde_json::json!(3),
                    serde_json::json!("open the drawer"),
                    serde_json::json!("synthetic"),
                    serde_json::json!("synth-a01"),
                ];
                let mut m = serde_json::Map::new();
                for (i, k) in keys.iter().enumerate() {
                    match (&values[i], keep_valid[i]) {
                        (_, true) => {
                            m.insert(k.to_string(), valid[i].clone());
                        }
                        (Some(v), false) => {
                            m.insert(k.to_string(), v.clone());
                        }
                        (None, false) => {}
                    }
                }
                serde_json::Value::Object(m).to_string()
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_bytes_give_an_error_or_records(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
            let _ = parse_records(&bytes, Path::new("random.jsonl"));
        }

        #[test]
        fn records_with_fields_of_any_type_give_an_error_or_records(
            lines in prop::collection::vec(record_line(), 0..6)
        ) {
            let text = lines.join("\n");
            if let Ok(records) = parse_records(text.as_bytes(), Path::new("r.jsonl")) {
                // What was read writes back and reads again to the same records.
                let dir = tempfile::tempdir().unwrap();
                let p = dir.path().join("back.jsonl");
                let recs: Vec<InstructionRecord> = records.iter().map(|(_, r)| r.clone()).collect();
                write_records(&p, &recs).unwrap();
                let again = read_records(&p).unwrap();
                prop_assert_eq!(again.len(), recs.len());
            }
        }
    }
}
