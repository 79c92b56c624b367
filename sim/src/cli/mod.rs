//! The `nrvlm-sim` command line, in the library so the umbrella `nrvlm` binary can
//! mount the same subcommands. Every command computes its output before printing it;
//! errors are one line on stderr with exit code 2 (printed by the same
//! `finish` / `exit_for_clap_error` as `nrvlm-metrics`).

mod bench;
mod commands;
mod dataset;
mod gif_writer;
mod interchange;

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
pub use nrvlm_core::cli::{exit_for_clap_error, finish, Format, FormatArgs};

#[derive(Debug, Parser)]
#[command(
    name = "nrvlm-sim",
    version,
    about = "Tabletop simulator (rapier3d) with a Franka Panda, four RGB-D cameras and keyframe demos",
    long_about = "Tabletop simulator (rapier3d) with a Franka Panda, four 128x128 RGB-D cameras (front, \
                  left_shoulder, right_shoulder, wrist) and scripted expert demos split into steps at \
                  PerAct's keyframes. Episodes are written in nrvlm's RLBench-like layout \
                  <out>/<task>/variation<k>/<split>/episode<nnnn>/ (see ARCHITECTURE.md); \
                  `export` writes LeRobot v3.0 or RLBench / PerAct folders."
)]
pub struct SimCli {
    #[command(subcommand)]
    pub command: SimCommand,
}

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// List the tasks, their split, variations and descriptions.
    Tasks(FormatArgs),
    /// Record one expert episode.
    Demo(commands::DemoArgs),
    /// Expert success rate over many seeds (success read from the physics).
    Check(commands::CheckArgs),
    /// Write the four camera views of a spawned episode as PNGs.
    Render(commands::RenderArgs),
    /// Re-execute a recorded episode's keyframe actions and compare with the recording.
    Replay(commands::ReplayArgs),
    /// Animated GIF of an episode's front-camera video.
    Gif(commands::GifArgs),
    /// Random episodes with perturbed expert actions: NaN, escaped objects, interpenetration.
    Sanity(commands::SanityArgs),
    /// Physics steps/s, render time per four-camera frame, expert episodes/s.
    Bench(FormatArgs),
    /// Build (or resume) the NrVLM-style dataset: episodes, references, manifest.
    Dataset(dataset::DatasetArgs),
    /// Figures of a built dataset (counts, steps, instruction length, diversity).
    Stats(dataset::StatsArgs),
    /// Each step's facts (verb, object, part, gripper change) as `nrvlm-step-facts/1` JSONL,
    /// for `nrvlm-metrics grounded` and `table --facts`.
    Facts(dataset::FactsArgs),
    /// Write a dataset in another toolkit's format: LeRobot v3.0 or RLBench / PerAct folders.
    Export(interchange::ExportArgs),
    /// Real step annotations (CSV / TSV / JSONL by step or time span, or a LeRobot dataset's
    /// subtasks) into an instruction JSONL, checked against the dataset.
    Import(interchange::ImportArgs),
}

/// The task, variation and seed of an episode.
#[derive(Debug, Clone, Args)]
pub struct EpisodeArgs {
    /// Task name (`nrvlm-sim tasks` lists them).
    #[arg(long)]
    pub task: String,
    /// Variation index.
    #[arg(long, default_value_t = 0)]
    pub variation: usize,
    /// Seed of every random choice (placement, planner samples).
    #[arg(long)]
    pub seed: u64,
}

/// Output folder.
#[derive(Debug, Clone, Args)]
pub struct OutArgs {
    /// Folder to write to (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

pub use gif_writer::{write_rgb_gif, RgbFrame};

/// Writes the animated GIF of a recorded episode's front video to `out`.
pub fn write_front_gif(episode_dir: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    commands::gif_of(episode_dir, out)
}

/// Runs a parsed command and returns what it prints on stdout.
pub fn run(cli: &SimCli) -> anyhow::Result<String> {
    match &cli.command {
        SimCommand::Tasks(a) => commands::tasks(a),
        SimCommand::Demo(a) => commands::demo(a),
        SimCommand::Check(a) => commands::check(a),
        SimCommand::Render(a) => commands::render(a),
        SimCommand::Replay(a) => commands::replay(a),
        SimCommand::Gif(a) => commands::gif(a),
        SimCommand::Sanity(a) => commands::sanity(a),
        SimCommand::Bench(a) => bench::bench(a),
        SimCommand::Dataset(a) => dataset::dataset(a),
        SimCommand::Stats(a) => dataset::stats_command(a),
        SimCommand::Facts(a) => dataset::facts_command(a),
        SimCommand::Export(a) => interchange::export_command(a),
        SimCommand::Import(a) => interchange::import_command(a),
    }
}

/// Parses `args`, runs, prints; returns the exit code.
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    nrvlm_core::cli::main_with(args, run)
}

/// The simulator's tables: every column but the first right-aligned, no rule.
pub(crate) fn render_table(header: &[&str], rows: &[Vec<String>]) -> String {
    nrvlm_core::Table::new(header.iter().copied())
        .right_aligned()
        .without_rule()
        .with_rows(rows.iter().cloned())
        .render()
}
