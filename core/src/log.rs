//! Logging: every crate emits `tracing` events; the binaries print them on stderr at the
//! level `-q` / `-v` choose (flags every command has, added by [`with_flags`]), or as
//! `RUST_LOG` says when it is set (`RUST_LOG=nrvlm_policy=debug`, tracing's
//! `EnvFilter` syntax). Levels: `-q` errors only (and no progress bars), default
//! warnings, `-v` info (what each stage does), `-vv` debug (per episode / step), `-vvv`
//! trace. Machine output stays on stdout, untouched by any of it.

use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Arg, ArgAction, ArgMatches, Command};

static QUIET: AtomicBool = AtomicBool::new(false);

/// Whether `-q` was given (progress bars stay hidden).
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// `cmd` with the global `-q` / `-v` flags.
pub fn with_flags(cmd: Command) -> Command {
    cmd.arg(
        Arg::new("verbose")
            .short('v')
            .long("verbose")
            .action(ArgAction::Count)
            .global(true)
            .help("Log more on stderr: -v what each stage does, -vv each episode, -vvv everything (RUST_LOG overrides)"),
    )
    .arg(
        Arg::new("quiet")
            .short('q')
            .long("quiet")
            .action(ArgAction::SetTrue)
            .global(true)
            .conflicts_with("verbose")
            .help("Errors only on stderr: no warnings, no progress bars"),
    )
}

/// The level the flags of `m` ask for: -1 quiet, 0 default, 1.. verbose.
pub fn level_of(m: &ArgMatches) -> i8 {
    if m.get_flag("quiet") {
        -1
    } else {
        m.get_count("verbose").min(3) as i8
    }
}

/// The filter directive of a level.
pub fn directive(level: i8) -> &'static str {
    match level {
        i8::MIN..=-1 => "error",
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    }
}

/// Installs the stderr logger once per process (later calls only update `-q`).
pub fn init(level: i8) {
    QUIET.store(level < 0, Ordering::Relaxed);
    let filter = match std::env::var("RUST_LOG") {
        Ok(spec) if !spec.trim().is_empty() => tracing_subscriber::EnvFilter::new(spec),
        _ => tracing_subscriber::EnvFilter::new(directive(level)),
    };
    use std::io::IsTerminal;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_timer(tracing_subscriber::fmt::time::uptime())
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_map_to_levels() {
        let cmd = || with_flags(Command::new("t").subcommand(Command::new("sub")));
        let level = |args: &[&str]| level_of(&cmd().try_get_matches_from(args).unwrap());
        assert_eq!(level(&["t"]), 0);
        assert_eq!(level(&["t", "-q"]), -1);
        assert_eq!(level(&["t", "-v"]), 1);
        assert_eq!(level(&["t", "sub", "-vv"]), 2);
        assert_eq!(level(&["t", "-vvvvv"]), 3);
        assert!(cmd().try_get_matches_from(["t", "-q", "-v"]).is_err());
        assert_eq!(directive(-1), "error");
        assert_eq!(directive(2), "debug");
    }
}
