//! Evaluation, the RLBench/PerAct protocol: each test episode's scene is rebuilt from
//! its seed, the policy acts from rendered observations until the task succeeds, an
//! action is invalid, or `max_steps` actions pass. Instruction-following accuracy is
//! Instruction Selection's accuracy over every recorded step of the same episodes (the
//! observation at the step's first frame, the fed instructions, the true step).
//! The `expert` method replays the recorded keyframe actions through the same harness.
//! Two protocols: RLBench's (an invalid action ends the episode; the default) and
//! PerAct's (`retry_ignoring_collisions`: an action with no collision-free path is tried
//! again ignoring collisions); every report says which.

use std::path::PathBuf;
use std::time::Instant;

use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::motion::{Action, Executor};
use nrvlm_sim::rollout::{execute_policy_watched, LiveEpisode};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{choose_episodes, episodes, InstructionSource, PerTask};
use crate::error::{PolicyError, Result};
use crate::models::Agent;

mod report;
pub use report::{failure_kind, merge, report_from_results, Average, EvalReport, TaskResult};

pub const FORMAT: &str = "nrvlm-policy-eval/1";

/// The most actions a rollout may be given (`--max-steps`).
pub const MAX_ACTIONS_LIMIT: usize = 1000;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Policy,
    Expert,
}

#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub method: Method,
    /// The trained run (policy method).
    pub run: Option<PathBuf>,
    pub data: PathBuf,
    pub split: String,
    pub tasks: Vec<String>,
    /// The first episodes of each task (registry order) the evaluation takes.
    pub episodes_per_task: PerTask,
    pub max_steps: usize,
    pub instructions: Option<PathBuf>,
    pub allow_missing: bool,
    pub seed: u64,
    pub text_encoder: Option<PathBuf>,
    /// Only the offline instruction-following accuracy (no rollouts).
    pub no_rollouts: bool,
    pub label: Option<String>,
    /// A collision-checked action with no collision-free path is retried ignoring
    /// collisions (what `nrvlm-sim replay` does, after PerAct's evaluation).
    pub retry_ignoring_collisions: bool,
    /// The task's generic name as the high-level instruction (a control).
    pub generic_goal: bool,
    /// Rollout videos of the first episodes of each task (`--videos N`).
    pub videos: Option<crate::video::Videos>,
    /// Where the policy runs (`--device`) and what it computes in (`--dtype`).
    pub device: candle_core::Device,
    pub dtype: candle_core::DType,
}

/// One executed action of an episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ActionLog {
    pub position: [f64; 3],
    pub quaternion: [f64; 4],
    pub gripper_open: bool,
    pub ignore_collisions: bool,
    /// The instruction Selection picked (policy).
    pub selected_step: Option<usize>,
    pub contact: Option<[f32; 3]>,
}

/// One line of the per-episode JSONL.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub episode: String,
    pub task: String,
    pub variation: usize,
    pub seed: u64,
    pub success: bool,
    pub failure: Option<String>,
    pub actions: Vec<ActionLog>,
    /// Offline Instruction Selection over the recorded steps.
    pub selection_steps: usize,
    pub selection_correct: usize,
    /// Steps the instruction file had no record for (fed as empty text; only with
    /// `--allow-missing`).
    #[serde(default)]
    pub missing_instructions: usize,
}

fn log_action(a: &Action, selected: Option<usize>, contact: Option<[f32; 3]>) -> ActionLog {
    let pose = nrvlm_sim::episode::Pose::from(&a.pose);
    ActionLog {
        position: pose.position,
        quaternion: pose.quaternion,
        gripper_open: a.gripper_open,
        ignore_collisions: a.ignore_collisions,
        selected_step: selected,
        contact,
    }
}

/// One episode's rollout and offline Instruction Selection (what `evaluate_episodes` runs
/// per episode; a result depends only on the options, the policy, the texts and the
/// episode, so callers may run episodes in any order or process).
pub fn evaluate_episode(
    opts: &EvalOptions,
    policy: Option<&dyn Agent>,
    source: &InstructionSource,
    source_file: &str,
    ep: &RecordedEpisode,
) -> Result<EpisodeResult> {
    let r = evaluate_episode_filmed(opts, policy, source, source_file, ep, None)?;
    tracing::debug!(
        episode = %r.episode,
        success = r.success,
        actions = r.actions.len(),
        failure = r.failure.as_deref().unwrap_or(""),
        "rolled out"
    );
    Ok(r)
}

/// [`evaluate_episode`], writing the rollout's video to `video` when given (the result
/// is the same: rendering reads the scene, it does not change it).
pub fn evaluate_episode_filmed(
    opts: &EvalOptions,
    policy: Option<&dyn Agent>,
    source: &InstructionSource,
    source_file: &str,
    ep: &RecordedEpisode,
    video: Option<&std::path::Path>,
) -> Result<EpisodeResult> {
    let meta = &ep.meta;
    let mut result = EpisodeResult {
        episode: ep.id.clone(),
        task: meta.task.clone(),
        variation: meta.variation,
        seed: meta.seed,
        success: false,
        failure: None,
        actions: Vec::new(),
        selection_steps: 0,
        selection_correct: 0,
        missing_instructions: 0,
    };
    let texts = match policy {
        Some(p) => {
            let instructions = source.for_episode(ep, opts.seed, opts.allow_missing, source_file)?;
            result.missing_instructions = source.missing(ep);
            let goal = if opts.generic_goal {
                crate::data::generic_goal(&meta.task)
            } else {
                meta.description.clone()
            };
            Some(p.episode(&goal, &instructions)?)
        }
        None => None,
    };
    if let Some(agent) = &texts {
        let (n, c) = agent.selection_accuracy(ep, opts.seed)?;
        result.selection_steps = n;
        result.selection_correct = c;
    }
    if opts.no_rollouts {
        return Ok(result);
    }
    let mut sim = LiveEpisode::spawn(&meta.task, meta.variation, meta.seed)
        .map_err(|e| PolicyError::Invalid(format!("{}: {e}", ep.id)))?;
    let executor = Executor {
        retry_ignoring_collisions: opts.retry_ignoring_collisions,
        ..Executor::default()
    };
    let mut logs = Vec::new();
    let mut error = None;
    let mut recorder = crate::video::Recorder::default();
    let mut on_tick = |scene: &nrvlm_sim::scene::Scene, _: &nrvlm_sim::motion::Frame| {
        if video.is_some() {
            recorder.tick(scene);
        }
    };
    let outcome = match &texts {
        Some(agent) => execute_policy_watched(
            &mut sim,
            opts.max_steps,
            &executor,
            &mut |i, scene, frame| match agent.decide(scene, frame, i, (opts.seed, &ep.id)) {
                Ok(d) => {
                    logs.push(log_action(&d.action, d.selected, d.contact));
                    Some(d.action)
                }
                Err(e) => {
                    error = Some(e);
                    None
                }
            },
            &mut on_tick,
        ),
        None => {
            let recorded: Vec<Action> = meta.steps.iter().map(|s| Action::from(&s.action)).collect();
            execute_policy_watched(
                &mut sim,
                opts.max_steps,
                &executor,
                &mut |i, _, _| {
                    let a = recorded.get(i)?.clone();
                    logs.push(log_action(&a, None, None));
                    Some(a)
                },
                &mut on_tick,
            )
        }
    };
    if let Some(e) = error {
        return Err(e);
    }
    if let Some(path) = video {
        recorder.write(path)?;
    }
    result.success = outcome.success;
    result.failure = outcome.failure;
    result.actions = logs;
    Ok(result)
}

/// Runs the evaluation; `progress(done, total)` after each episode.
pub fn evaluate(
    opts: &EvalOptions,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>)> {
    evaluate_shard(opts, None, progress)
}

/// The evaluation's episodes `i, i + n, ...` (of the order the whole run takes them in)
/// for `shard` `(i, n)`; the report is marked `I/N` and [`merge`] joins the shards.
pub fn evaluate_shard(
    opts: &EvalOptions,
    shard: Option<(usize, usize)>,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>)> {
    let policy = match opts.method {
        Method::Policy => {
            let run = opts
                .run
                .as_ref()
                .ok_or_else(|| PolicyError::Invalid("--run is required for the policy method".into()))?;
            Some(crate::models::open(
                run,
                opts.text_encoder.as_deref(),
                &opts.device,
                opts.dtype,
            )?)
        }
        Method::Expert => None,
    };
    let all = episodes(&opts.data, &opts.split, &opts.tasks)?;
    // The first episodes of each task, in id order.
    let chosen = choose_episodes(&all, &[], opts.episodes_per_task, &opts.split)?;
    let filmed = filmed_episodes(opts, &chosen);
    let Some((i, n)) = shard else {
        return evaluate_chosen(opts, policy.as_deref(), &chosen, &filmed, progress);
    };
    let mine: Vec<RecordedEpisode> = chosen.into_iter().skip(i).step_by(n).collect();
    let (mut report, results) = evaluate_chosen(opts, policy.as_deref(), &mine, &filmed, progress)?;
    report.shard = Some(format!("{i}/{n}"));
    Ok((report, results))
}

/// The ids of the episodes `--videos N` films: the first N of each task in `chosen`.
fn filmed_episodes(opts: &EvalOptions, chosen: &[RecordedEpisode]) -> std::collections::BTreeSet<String> {
    let Some(v) = &opts.videos else {
        return Default::default();
    };
    let mut per_task: std::collections::BTreeMap<&str, usize> = Default::default();
    let mut ids = std::collections::BTreeSet::new();
    for ep in chosen {
        let n = per_task.entry(ep.meta.task.as_str()).or_insert(0);
        if *n < v.per_task {
            ids.insert(ep.id.clone());
        }
        *n += 1;
    }
    ids
}

/// Evaluates `policy` (None: the expert replay) on the given episodes.
pub fn evaluate_episodes(
    opts: &EvalOptions,
    policy: Option<&dyn Agent>,
    chosen: &[RecordedEpisode],
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>)> {
    evaluate_chosen(opts, policy, chosen, &filmed_episodes(opts, chosen), progress)
}

fn evaluate_chosen(
    opts: &EvalOptions,
    policy: Option<&dyn Agent>,
    chosen: &[RecordedEpisode],
    filmed: &std::collections::BTreeSet<String>,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>)> {
    if opts.max_steps == 0 || opts.max_steps > MAX_ACTIONS_LIMIT {
        return Err(PolicyError::Invalid(format!(
            "--max-steps must be in 1..={MAX_ACTIONS_LIMIT} (RLBench and the paper allow 25 actions)"
        )));
    }
    let start = Instant::now();
    let (source, source_file) = match &opts.instructions {
        Some(f) => (InstructionSource::from_file(f)?, f.display().to_string()),
        None => (
            InstructionSource::references(chosen)?,
            format!("{}/{}/*/references.jsonl", opts.data.display(), opts.split),
        ),
    };
    // Every instruction must be there before any rollout starts; with --allow-missing
    // a file that covers none of the chosen steps (another split's) is still an error.
    if policy.is_some() {
        let (mut steps, mut missing) = (0, 0);
        for ep in chosen {
            source.for_episode(ep, opts.seed, opts.allow_missing, &source_file)?;
            steps += ep.steps();
            missing += source.missing(ep);
        }
        if steps > 0 && missing == steps {
            return Err(PolicyError::Invalid(format!(
                "{source_file}: no instruction for any of the {steps} steps of the chosen {} episodes (is it \
                 for another split?)",
                opts.split
            )));
        }
    }
    let total = chosen.len() as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let results: Vec<Result<EpisodeResult>> = chosen
        .par_iter()
        .map(|ep| {
            let video = opts
                .videos
                .as_ref()
                .filter(|_| filmed.contains(&ep.id))
                .map(|v| v.path(&ep.id));
            let r = evaluate_episode_filmed(opts, policy, &source, &source_file, ep, video.as_deref());
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d, total);
            r
        })
        .collect();
    let results: Vec<EpisodeResult> = results.into_iter().collect::<Result<_>>()?;
    let mut report = report_from_results(
        opts,
        policy.map(|p| p.prompt_module()),
        &source.name,
        &results,
        start.elapsed().as_secs_f64(),
    );
    report.model = policy
        .map(|p| p.method())
        .filter(|m| *m != "naturalvlm")
        .map(String::from);
    Ok((report, results))
}
