//! Question templates (`prompts/`): loading and filling.
#![no_main]
use libfuzzer_sys::fuzz_target;
use nrvlm_gen::template::{PromptValues, Template};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(t) = Template::from_text(std::path::Path::new("fuzz.txt"), text.to_string()) {
        for step in [None, Some(0), Some(7)] {
            let _ = t.fill(&PromptValues {
                high_level_sentence: "open the drawer".into(),
                steps_length: 3,
                step_index: step,
                previous_instructions: step.map(|_| vec!["grasp the handle".into()]),
                task: "open_drawer".into(),
                frames: 8,
            });
        }
    }
});
