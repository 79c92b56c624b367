//! The metrics' hypothesis/reference reader: the input split at its first NUL into a
//! hypothesis file and a reference file (plain text, or JSONL when the first byte is odd).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (ext, body) = match data.split_first() {
        Some((b, rest)) if b % 2 == 1 => ("jsonl", rest),
        Some((_, rest)) => ("txt", rest),
        None => return,
    };
    let at = body.iter().position(|&b| b == 0).unwrap_or(body.len());
    let dir = tempfile::tempdir().unwrap();
    let (h, r) = (dir.path().join(format!("h.{ext}")), dir.path().join(format!("r.{ext}")));
    std::fs::write(&h, &body[..at]).unwrap();
    std::fs::write(&r, body.get(at + 1..).unwrap_or_default()).unwrap();
    if let Ok(loaded) = nrvlm_metrics::input::load_corpus(&h, &[r.clone()]) {
        let _ = nrvlm_metrics::input::check_segment_words(&loaded, &h, &[r], 1000);
    }
});
