//! Question templates (`prompts/*.txt`): plain text with `{placeholder}`s filled from the episode.
//!
//! `{{` and `}}` are literal braces. A placeholder not in [`PLACEHOLDERS`] is an error when the
//! template loads; one whose value the run does not have (e.g. `{step_index}` in image mode) is an
//! error when it is filled. Both name the template file and the placeholder.

use std::path::{Path, PathBuf};

use crate::error::{io, GenError, Result};

/// Every placeholder a template may use, with what it is filled with.
pub const PLACEHOLDERS: &[(&str, &str)] = &[
    (
        "high_level_sentence",
        "the episode's task description, e.g. \"open the top drawer\"",
    ),
    (
        "steps_length",
        "the number of steps (keyframe slices) in the episode",
    ),
    (
        "step_index",
        "video mode: the 1-based index of the step whose frames are shown",
    ),
    (
        "previous_instructions",
        "video mode: the instructions generated so far, numbered, or \"none\"",
    ),
    ("task", "the task name, e.g. open_drawer"),
    ("frames", "the number of frames shown"),
];

/// A loaded template.
#[derive(Clone, Debug)]
pub struct Template {
    pub path: PathBuf,
    pub text: String,
    /// Placeholders in order of first use.
    pub placeholders: Vec<String>,
    pieces: Vec<Piece>,
}

/// The values a template is filled with; `None` where the mode has none.
#[derive(Clone, Debug, Default)]
pub struct PromptValues {
    pub high_level_sentence: String,
    pub steps_length: usize,
    pub step_index: Option<usize>,
    pub previous_instructions: Option<Vec<String>>,
    pub task: String,
    pub frames: usize,
}

#[derive(Clone, Debug)]
enum Piece {
    Text(String),
    Placeholder(String),
}

fn parse(text: &str, path: &Path) -> Result<Vec<Piece>> {
    let err = |message: String| GenError::Template {
        path: path.to_path_buf(),
        message,
    };
    let mut pieces = Vec::new();
    let mut literal = String::new();
    let mut chars = text.char_indices().peekable();
    while let Some((at, c)) = chars.next() {
        match c {
            '{' if chars.peek().map(|p| p.1) == Some('{') => {
                chars.next();
                literal.push('{');
            }
            '}' if chars.peek().map(|p| p.1) == Some('}') => {
                chars.next();
                literal.push('}');
            }
            '{' => {
                let mut name = String::new();
                let mut closed = false;
                for (_, c) in chars.by_ref() {
                    if c == '}' {
                        closed = true;
                        break;
                    }
                    name.push(c);
                }
                if !closed {
                    return Err(err(format!("unclosed '{{' at byte {at}")));
                }
                if !PLACEHOLDERS.iter().any(|(p, _)| *p == name) {
                    let known: Vec<&str> = PLACEHOLDERS.iter().map(|(p, _)| *p).collect();
                    return Err(err(format!(
                        "unknown placeholder {{{name}}} (known: {})",
                        known.join(", ")
                    )));
                }
                pieces.push(Piece::Text(std::mem::take(&mut literal)));
                pieces.push(Piece::Placeholder(name));
            }
            '}' => {
                return Err(err(format!(
                    "unmatched '}}' at byte {at} (write '}}}}' for a brace)"
                )))
            }
            c => literal.push(c),
        }
    }
    pieces.push(Piece::Text(literal));
    Ok(pieces)
}

impl Template {
    pub fn load(path: &Path) -> Result<Template> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        Template::from_text(path, text)
    }

    /// A template from text; `path` names it in errors.
    pub fn from_text(path: &Path, text: String) -> Result<Template> {
        let text = text.trim_end().to_string();
        if text.trim().is_empty() {
            return Err(GenError::Template {
                path: path.to_path_buf(),
                message: "the template is empty".into(),
            });
        }
        let pieces = parse(&text, path)?;
        let mut placeholders = Vec::new();
        for piece in &pieces {
            if let Piece::Placeholder(name) = piece {
                if !placeholders.contains(name) {
                    placeholders.push(name.clone());
                }
            }
        }
        Ok(Template {
            path: path.to_path_buf(),
            text,
            placeholders,
            pieces,
        })
    }

    /// Whether the template asks about one step (video mode) rather than the whole episode.
    pub fn is_per_step(&self) -> bool {
        self.placeholders.iter().any(|p| p == "step_index")
    }

    /// Fills every placeholder; one without a value is an error naming the file.
    pub fn fill(&self, v: &PromptValues) -> Result<String> {
        let mut out = String::new();
        for piece in &self.pieces {
            match piece {
                Piece::Text(t) => out.push_str(t),
                Piece::Placeholder(name) => {
                    let value = match name.as_str() {
                        "high_level_sentence" => Some(v.high_level_sentence.clone()),
                        "steps_length" => Some(v.steps_length.to_string()),
                        "step_index" => v.step_index.map(|i| (i + 1).to_string()),
                        "previous_instructions" => v.previous_instructions.as_ref().map(|p| numbered(p)),
                        "task" => Some(v.task.clone()),
                        "frames" => Some(v.frames.to_string()),
                        _ => None,
                    };
                    match value {
                        Some(value) => out.push_str(&value),
                        None => {
                            return Err(GenError::Template {
                                path: self.path.clone(),
                                message: format!(
                                    "placeholder {{{name}}} has no value here (image mode asks about the \
                                     whole episode; use a per-step template with --mode video)"
                                ),
                            })
                        }
                    }
                }
            }
        }
        Ok(out)
    }
}

/// `1. first\n2. second`, or `none` for an empty list.
pub fn numbered(items: &[String]) -> String {
    if items.is_empty() {
        return "none".to_string();
    }
    items
        .iter()
        .enumerate()
        .map(|(i, s)| format!("{}. {s}", i + 1))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `*.txt` template in a folder, sorted by name.
pub fn list_templates(dir: &Path) -> Result<Vec<Template>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "txt"))
        .collect();
    paths.sort();
    paths.iter().map(|p| Template::load(p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(text: &str) -> Result<Template> {
        Template::from_text(Path::new("prompts/x.txt"), text.to_string())
    }

    #[test]
    fn fills_placeholders_and_literal_braces() {
        let tpl = t("Do {high_level_sentence} in {steps_length} steps {{json}}").unwrap();
        let v = PromptValues {
            high_level_sentence: "open drawer".into(),
            steps_length: 3,
            ..Default::default()
        };
        assert_eq!(tpl.fill(&v).unwrap(), "Do open drawer in 3 steps {json}");
        assert_eq!(tpl.placeholders, ["high_level_sentence", "steps_length"]);
        assert!(!tpl.is_per_step());
    }

    #[test]
    fn unknown_and_missing_placeholders_name_the_file() {
        let e = t("Do {colour}").unwrap_err().to_string();
        assert!(e.contains("prompts/x.txt") && e.contains("{colour}"), "{e}");
        let e = t("Do {task").unwrap_err().to_string();
        assert!(e.contains("unclosed"), "{e}");
        let tpl = t("Step {step_index} of {steps_length}").unwrap();
        assert!(tpl.is_per_step());
        let e = tpl.fill(&PromptValues::default()).unwrap_err().to_string();
        assert!(e.contains("prompts/x.txt") && e.contains("{step_index}"), "{e}");
    }

    #[test]
    fn step_index_is_one_based_and_history_numbered() {
        let tpl = t("{step_index}: {previous_instructions}").unwrap();
        let v = PromptValues {
            step_index: Some(1),
            previous_instructions: Some(vec!["a".into(), "b".into()]),
            ..Default::default()
        };
        assert_eq!(tpl.fill(&v).unwrap(), "2: 1. a\n2. b");
    }
}
