//! The command-line plumbing every nrvlm binary shares: parse with clap (a clap
//! error becomes one line, help and version print as clap prints them), run, print the
//! output or one `error: ...` line, exit 0 or 2; the `--format text|json` option; pretty
//! JSON with a final newline; a progress bar that shows on a terminal only.

use std::io::IsTerminal;

use clap::{Args, Parser, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

/// Output format of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Human-readable aligned tables.
    Text,
    /// One JSON object or array (schemas in ARCHITECTURE.md).
    Json,
}

#[derive(Debug, Clone, Args)]
pub struct FormatArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// Parses `args` as `C`, runs it with `run` and prints; returns the exit code. Every
/// binary's `main_with_args` is this.
pub fn main_with<C, I, T>(args: I, run: impl FnOnce(&C) -> anyhow::Result<String>) -> i32
where
    C: Parser,
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(Into::into).collect();
    let words = args.iter().map(|a| a.to_string_lossy().into_owned()).collect();
    // Every command gets `-q` / `-v` (crate::log); the command's own parser ignores them.
    let parsed = crate::log::with_flags(C::command())
        .try_get_matches_from(args)
        .and_then(|m| Ok((C::from_arg_matches(&m)?, crate::log::level_of(&m))));
    match parsed {
        Ok((cli, level)) => {
            crate::log::init(level);
            crate::provenance::with_command(words, || finish(run(&cli)))
        }
        Err(e) => exit_for_clap_error(e),
    }
}

/// Prints help/version as clap does, or any other clap error as one line; returns the exit code.
pub fn exit_for_clap_error(e: clap::Error) -> i32 {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp
        | ErrorKind::DisplayVersion
        | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                2
            } else {
                0
            }
        }
        _ => {
            // clap spreads one message over several lines (the message, the missing
            // arguments, a tip, the usage); keep the part before the usage, on one line.
            let rendered = e.render().to_string();
            let message: Vec<&str> = rendered
                .lines()
                .take_while(|l| !l.starts_with("Usage:"))
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            let message = message.join(" ");
            let message = message.strip_prefix("error: ").unwrap_or(&message);
            eprintln!("error: {message} (see --help)");
            2
        }
    }
}

/// Prints a command's output, or its error as one line; returns the exit code.
pub fn finish(result: anyhow::Result<String>) -> i32 {
    match result {
        Ok(out) => {
            use std::io::Write;
            let mut stdout = std::io::stdout().lock();
            // A closed pipe (e.g. `| head`) is not an error worth a message.
            let _ = stdout.write_all(out.as_bytes()).and_then(|()| stdout.flush());
            0
        }
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            2
        }
    }
}

/// An error and its causes on one line, leaving out causes the message already says
/// (errors that print their source would otherwise repeat it).
fn one_line(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain().map(|c| c.to_string()) {
        if !message.contains(&cause) {
            if !message.is_empty() {
                message.push_str(": ");
            }
            message.push_str(&cause);
        }
    }
    message.replace('\n', " ")
}

/// Pretty JSON with a final newline, as every command prints it.
pub fn json_pretty(v: &impl serde::Serialize) -> String {
    let mut s = serde_json::to_string_pretty(v).expect("JSON values serialise");
    s.push('\n');
    s
}

/// A progress bar on a TTY, hidden in pipes.
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    if std::io::stderr().is_terminal() && !crate::log::quiet() {
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{bar:40}} {{pos}}/{{len}} {what} [{{elapsed_precise}} < {{eta_precise}}]"
            ))
            .expect("a valid template"),
        );
        bar
    } else {
        ProgressBar::hidden()
    }
}

/// `--shard I/N` (0 <= I < N): a run that takes every N-th item starting at the I-th, so
/// N such runs (a Slurm array) split the work and a `merge` puts it back together.
pub fn parse_shard(text: &str) -> anyhow::Result<(usize, usize)> {
    let parsed = text
        .split_once('/')
        .and_then(|(i, n)| Some((i.parse::<usize>().ok()?, n.parse::<usize>().ok()?)));
    match parsed {
        Some((i, n)) if n > 0 && i < n => Ok((i, n)),
        _ => anyhow::bail!("--shard '{text}': expected I/N with 0 <= I < N"),
    }
}

/// Refuses a count a user passed outside `1..=max`, in one line naming the flag, the
/// limit and why it is there (so the user can judge whether a larger value makes sense).
pub fn check_count(flag: &str, value: u64, max: u64, why: &str) -> anyhow::Result<()> {
    if value == 0 {
        anyhow::bail!("{flag} must be at least 1");
    }
    if value > max {
        anyhow::bail!("{flag} {value} is over the limit of {max} ({why})");
    }
    Ok(())
}

#[cfg(test)]
mod count_tests {
    use super::check_count;

    #[test]
    fn counts_outside_the_range_name_the_flag_and_the_limit() {
        assert!(check_count("--n", 5, 5, "why").is_ok());
        let zero = check_count("--n", 0, 5, "why").unwrap_err().to_string();
        assert_eq!(zero, "--n must be at least 1");
        let big = check_count("--n", 6, 5, "each costs a second")
            .unwrap_err()
            .to_string();
        assert_eq!(big, "--n 6 is over the limit of 5 (each costs a second)");
    }
}
