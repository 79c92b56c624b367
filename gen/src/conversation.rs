//! Conversation wrappers, one per model family, kept apart from the question so that one
//! question template works with every backend. Each wrapper marks where the image (or video)
//! goes with [`IMAGE_SLOT`]; the backend replaces it by what its model expects.

/// Where a backend puts the visual tokens.
pub const IMAGE_SLOT: &str = "<image>";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// MiniGPT-4 (Vicuna v0): `###Human: <Img><image></Img> question###Assistant:`.
    MiniGpt4,
    /// LLaVA v1.5/1.6 Vicuna conversation template (`USER: <image>\n... ASSISTANT:`).
    Llava,
    /// Moondream: the image embeddings first, then `\n\nQuestion: ...\n\nAnswer:`.
    Moondream,
    /// Qwen3-VL's chat template with `<|vision_start|>...<|vision_end|>`.
    Qwen,
}

pub const FAMILIES: &[Family] = &[Family::MiniGpt4, Family::Llava, Family::Moondream, Family::Qwen];

impl Family {
    pub fn name(self) -> &'static str {
        match self {
            Family::MiniGpt4 => "minigpt4",
            Family::Llava => "llava",
            Family::Moondream => "moondream",
            Family::Qwen => "qwen",
        }
    }

    /// The full prompt around `question`; `video` says the visual input is a clip.
    pub fn wrap(self, question: &str, video: bool) -> String {
        match self {
            Family::MiniGpt4 => {
                let (open, close) = if video { ("<Video>", "</Video>") } else { ("<Img>", "</Img>") };
                format!(
                    "Give the following image: <Img>ImageContent</Img>. You will be able to see the image once I \
                     provide it to you. Please answer my questions.###Human: {open}{IMAGE_SLOT}{close} \
                     {question}###Assistant:"
                )
            }
            Family::Llava => format!(
                "A chat between a curious human and an artificial intelligence assistant. The assistant gives \
                 helpful, detailed, and polite answers to the human's questions. USER: {IMAGE_SLOT}\n{question} \
                 ASSISTANT:"
            ),
            Family::Moondream => format!("{IMAGE_SLOT}\n\nQuestion: {question}\n\nAnswer:"),
            // Qwen3-VL's template adds no system turn unless one is given.
            Family::Qwen => format!(
                "<|im_start|>user\n<|vision_start|>{IMAGE_SLOT}<|vision_end|>{question}<|im_end|>\n\
                 <|im_start|>assistant\n"
            ),
        }
    }

    /// Text that ends the answer (generation stops when it appears).
    pub fn stop_strings(self) -> &'static [&'static str] {
        match self {
            Family::MiniGpt4 => &["###"],
            Family::Llava => &["</s>", "USER:"],
            Family::Moondream => &["<END>", "Question:"],
            Family::Qwen => &["<|im_end|>", "<|endoftext|>"],
        }
    }

    /// Special tokens the family's prompts use (a tiny tokenizer must know them).
    pub fn special_tokens(self) -> &'static [&'static str] {
        match self {
            Family::MiniGpt4 => &["###", "<Img>", "</Img>", "<Video>", "</Video>"],
            Family::Llava => &["<image>", "</s>", "<s>"],
            Family::Moondream => &["<image>", "<|endoftext|>", "<END>"],
            Family::Qwen => &[
                "<|im_start|>",
                "<|im_end|>",
                "<|vision_start|>",
                "<|vision_end|>",
                "<|image_pad|>",
                "<|video_pad|>",
                "<|endoftext|>",
            ],
        }
    }
}

/// Cuts `answer` at the first stop string.
pub fn truncate_at_stop(answer: &str, stops: &[&str]) -> String {
    let mut end = answer.len();
    for s in stops {
        if let Some(i) = answer.find(s) {
            end = end.min(i);
        }
    }
    answer[..end].trim().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_has_one_image_slot_and_the_question() {
        for f in FAMILIES {
            for video in [false, true] {
                let p = f.wrap("Q?", video);
                assert_eq!(p.matches(IMAGE_SLOT).count(), 1, "{p}");
                assert!(p.contains("Q?"));
            }
        }
        assert!(Family::Moondream
            .wrap("Q?", false)
            .ends_with("Question: Q?\n\nAnswer:"));
        assert!(Family::MiniGpt4
            .wrap("Q?", true)
            .contains("###Human: <Video><image></Video> Q?###Assistant:"));
    }

    #[test]
    fn truncates_at_the_first_stop() {
        assert_eq!(truncate_at_stop(" 1. a\n###Human: x", &["###"]), "1. a");
        assert_eq!(truncate_at_stop("abc", &["###"]), "abc");
    }
}
