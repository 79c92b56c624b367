//! Instruction JSONL (`nrvlm_core::records`): every tool reads its records through it.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = nrvlm_core::records::parse_records(data, std::path::Path::new("fuzz.jsonl"));
});
