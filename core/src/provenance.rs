//! What produced a report: the tool and its version, the git commit of the build when
//! known, and the exact command line. Every report file the toolkit writes carries one
//! (`"provenance"`), so a number can be traced to the code and the invocation behind it.
//!
//! The commit comes from the binary: the umbrella `nrvlm` records the checkout it was
//! built from (its build script, `-dirty` when tracked files differed from the commit);
//! any binary built with `NRVLM_GIT_COMMIT` set records that; otherwise it is null.

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// The package that wrote the report (`nrvlm-policy`, `nrvlm-sim`, ...).
    pub tool: String,
    /// Its version (Cargo's package version).
    pub version: String,
    /// The git commit the running binary was built from, when known.
    pub commit: Option<String>,
    /// The command line as given, shell-quoted (`nrvlm policy eval --run ...`).
    pub command: String,
}

static BUILD_COMMIT: OnceLock<Option<String>> = OnceLock::new();

thread_local! {
    /// The command line a command runs under when it was parsed from given arguments
    /// (`cli::main_with`, also in-process from a test) rather than the process's own.
    static COMMAND: std::cell::RefCell<Option<Vec<String>>> = const { std::cell::RefCell::new(None) };
}

/// Runs `f` with `args` as the command line reports record (on this thread).
pub fn with_command<R>(args: Vec<String>, f: impl FnOnce() -> R) -> R {
    let before = COMMAND.with(|c| c.replace(Some(args)));
    let out = f();
    COMMAND.with(|c| *c.borrow_mut() = before);
    out
}

/// Records the commit the running binary was built from; a binary calls it first thing
/// in `main` (later calls are ignored).
pub fn set_build_commit(commit: Option<&str>) {
    let _ = BUILD_COMMIT.set(commit.filter(|c| !c.is_empty()).map(str::to_string));
}

/// The commit the running binary was built from, when known.
pub fn build_commit() -> Option<String> {
    BUILD_COMMIT.get().cloned().flatten().or_else(|| {
        option_env!("NRVLM_GIT_COMMIT")
            .filter(|c| !c.is_empty())
            .map(str::to_string)
    })
}

impl Provenance {
    /// The provenance of the running process for a report written by `tool` at `version`
    /// (pass `env!("CARGO_PKG_NAME")`, `env!("CARGO_PKG_VERSION")`).
    pub fn current(tool: &str, version: &str) -> Provenance {
        let args: Vec<String> = COMMAND.with(|c| c.borrow().clone()).unwrap_or_else(|| {
            std::env::args_os()
                .map(|a| a.to_string_lossy().into_owned())
                .collect()
        });
        Provenance {
            tool: tool.to_string(),
            version: version.to_string(),
            commit: build_commit(),
            command: command_line(&args),
        }
    }
}

/// The arguments as one line a POSIX shell reads back to the same arguments; the program
/// is named by its file name (where it was installed says nothing about the run).
pub fn command_line(args: &[String]) -> String {
    let mut words = Vec::with_capacity(args.len());
    for (i, a) in args.iter().enumerate() {
        let word = if i == 0 {
            std::path::Path::new(a)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| a.clone())
        } else {
            a.clone()
        };
        words.push(shell_quote(&word));
    }
    words.join(" ")
}

/// `word` as is when it holds only characters no shell treats specially, else in single
/// quotes (a single quote inside becomes `'\''`).
pub fn shell_quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', "'\\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_lines_read_back_to_the_same_words() {
        let args: Vec<String> = [
            "/opt/bin/nrvlm-policy",
            "eval",
            "--label",
            "it's mine",
            "--out",
            "a b/c.json",
            "",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let line = command_line(&args);
        assert_eq!(
            line,
            r#"nrvlm-policy eval --label 'it'\''s mine' --out 'a b/c.json' ''"#
        );
        // A POSIX shell splits it back into the same words (when one is here to ask).
        if let Ok(out) = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!(
                "for w in {}; do printf '%s\\n' \"$w\"; done",
                line.split_once(' ').unwrap().1
            ))
            .output()
        {
            let words: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
            assert_eq!(words, ["eval", "--label", "it's mine", "--out", "a b/c.json", ""]);
        }
    }

    #[test]
    fn the_current_process_is_described() {
        let p = Provenance::current("nrvlm-core", "9.9.9");
        assert_eq!((p.tool.as_str(), p.version.as_str()), ("nrvlm-core", "9.9.9"));
        assert!(!p.command.is_empty());
        let given = vec!["nrvlm-x".to_string(), "run".into(), "--out".into(), "a b".into()];
        let inside = with_command(given, || Provenance::current("t", "1").command);
        assert_eq!(inside, "nrvlm-x run --out 'a b'");
        assert_eq!(Provenance::current("t", "1").command, p.command);
    }
}
