//! The policy's `config.json`: parsed and validated before any network is built.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(cfg) = serde_json::from_slice::<nrvlm_policy::config::PolicyConfig>(data) {
        let _ = cfg.validate();
    }
});
