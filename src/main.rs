//! `nrvlm`: the umbrella command. `nrvlm demo` runs the pipeline on embedded
//! defaults; `nrvlm metrics ...` is `nrvlm-metrics ...`, `nrvlm sim ...` is
//! `nrvlm-sim ...`, `nrvlm gen ...` is `nrvlm-gen ...`, `nrvlm policy ...` is
//! `nrvlm-policy ...`.

mod ablate;
mod demo;
mod figure;
mod plot;

// Scoring allocates many small per-segment buffers; mimalloc serves them faster.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::{Parser, Subcommand};
use nrvlm_core::cli::{exit_for_clap_error, finish};
use nrvlm_gen::cli::{GenCli, GenCommand};
use nrvlm_metrics::cli::{MetricsCli, MetricsCommand};
use nrvlm_policy::cli::{PolicyCli, PolicyCommand};
use nrvlm_sim::cli::{SimCli, SimCommand};

#[derive(Debug, Parser)]
#[command(
    name = "nrvlm",
    version,
    about = "Fine-grained robot instructions: generate, score, and measure how they change task success"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the whole pipeline on small embedded defaults and print the table.
    Demo(demo::DemoArgs),
    /// Swap instruction sources under one policy: quality, success, paired tests, the relation, figures.
    Ablate(ablate::AblateCli),
    /// Figures (PNG + SVG) from training logs, eval reports and metrics tables.
    Plot(plot::PlotArgs),
    /// Score instructions: BLEU, ROUGE, chrF, TER, significance (same as `nrvlm-metrics`).
    Metrics {
        #[command(subcommand)]
        command: MetricsCommand,
    },
    /// Simulate: tasks, expert demos, success checks, renders, replays (same as `nrvlm-sim`).
    Sim {
        #[command(subcommand)]
        command: SimCommand,
    },
    /// Generate instructions: templates, VLM backends, the nrvlm captioner (same as `nrvlm-gen`).
    Gen {
        #[command(subcommand)]
        command: GenCommand,
    },
    /// Train and evaluate the NaturalVLM policy by rollouts (same as `nrvlm-policy`).
    Policy {
        #[command(subcommand)]
        command: PolicyCommand,
    },
    /// Print a shell completion script, e.g. `nrvlm completions bash > ~/.local/share/bash-completion/completions/nrvlm`.
    Completions {
        /// The shell the script is for.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

/// The completion script of the whole command tree (the mounted tools' subcommands too).
fn completions(shell: clap_complete::Shell) -> anyhow::Result<String> {
    use clap::CommandFactory;
    let mut script = Vec::new();
    clap_complete::generate(
        shell,
        &mut nrvlm_core::log::with_flags(Cli::command()),
        "nrvlm",
        &mut script,
    );
    Ok(String::from_utf8(script)?)
}

fn main() {
    nrvlm_core::alloc::keep_freed_pages();
    nrvlm_core::provenance::set_build_commit(option_env!("NRVLM_BUILD_COMMIT"));
    use clap::{CommandFactory, FromArgMatches};
    let parsed = nrvlm_core::log::with_flags(Cli::command())
        .try_get_matches()
        .and_then(|m| Ok((Cli::from_arg_matches(&m)?, nrvlm_core::log::level_of(&m))));
    let code = match parsed {
        Ok((cli, level)) => {
            nrvlm_core::log::init(level);
            match cli.command {
                Command::Demo(a) => finish(demo::demo(&a)),
                // The policy's commands (and `ablate`, which evaluates it) parallelise
                // over shards and episodes themselves; the other tools keep candle's
                // kernel threads. No thread has started yet.
                Command::Ablate(a) => {
                    nrvlm_nn::device::ops_on_calling_thread();
                    finish(ablate::ablate(&a))
                }
                Command::Plot(a) => finish(plot::plot(&a)),
                Command::Metrics { command } => finish(nrvlm_metrics::cli::run(&MetricsCli { command })),
                Command::Sim { command } => finish(nrvlm_sim::cli::run(&SimCli { command })),
                Command::Gen { command } => finish(nrvlm_gen::cli::run(&GenCli { command })),
                Command::Policy { command } => {
                    nrvlm_nn::device::ops_on_calling_thread();
                    finish(nrvlm_policy::cli::run(&PolicyCli { command }))
                }
                Command::Completions { shell } => finish(completions(shell)),
            }
        }
        Err(e) => exit_for_clap_error(e),
    };
    std::process::exit(code);
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// Every option and positional of every subcommand (the mounted tools' too) says
    /// what it is in `--help`; clap's own help/version flags are the only exception.
    #[test]
    fn every_argument_has_help_text() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            let path = format!("{path} {}", cmd.get_name());
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if id == "help" || id == "version" {
                    continue;
                }
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} --{id}"));
                }
            }
            if cmd.get_about().is_none() && cmd.get_long_about().is_none() && path != " nrvlm" {
                missing.push(format!("{path} (no about)"));
            }
            for sub in cmd.get_subcommands() {
                walk(sub, &path, missing);
            }
        }
        let mut missing = Vec::new();
        walk(&nrvlm_core::log::with_flags(Cli::command()), "", &mut missing);
        assert!(
            missing.is_empty(),
            "{} without help text:\n{}",
            missing.len(),
            missing.join("\n")
        );
    }

    #[test]
    fn completion_scripts_reach_the_mounted_tools_options() {
        for shell in [
            clap_complete::Shell::Bash,
            clap_complete::Shell::Zsh,
            clap_complete::Shell::Fish,
        ] {
            let script = super::completions(shell).unwrap();
            for word in [
                "ablate",
                "episodes-per-task",
                "retry-ignoring-collisions",
                "max-new-tokens",
                "verbose",
            ] {
                assert!(script.contains(word), "{shell:?} completions lack {word}");
            }
        }
    }
}
