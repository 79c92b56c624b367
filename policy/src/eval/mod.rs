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

use candle_core::Tensor;
use nalgebra::{Isometry3, Translation3};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::episode::read_episode;
use nrvlm_sim::motion::{Action, Executor};
use nrvlm_sim::rollout::{execute_policy_watched, LiveEpisode};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{cloud_seed, episodes, observation_frame, InstructionSource};
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::{PolicyError, Result};
use crate::model::{BatchInput, Observation, Policy, TextTable};
use crate::observe::observe_recorded;

mod agent;
mod report;
pub use agent::{Agent, AgentDecision, AgentTexts};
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
    pub episodes_per_task: usize,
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

/// An episode's texts encoded once: the goal and the step instructions.
pub struct EpisodeTexts {
    pub table: TextTable,
    pub goal: usize,
    pub instructions: Vec<usize>,
    pub encoded: Tensor,
}

pub fn encode_episode(policy: &Policy, goal: &str, instructions: &[String]) -> Result<EpisodeTexts> {
    let mut table = TextTable::default();
    let goal = table.add(goal);
    let instructions: Vec<usize> = instructions.iter().map(|t| table.add(t)).collect();
    let encoded = policy.text.encode(&table.texts)?.detach();
    Ok(EpisodeTexts {
        table,
        goal,
        instructions,
        encoded,
    })
}

/// The policy's decision for each observation (one episode's texts).
pub struct Decision {
    pub action: Action,
    pub selected: usize,
    pub contact: [f32; 3],
}

/// `progress`: per observation, the actions taken before it.
pub fn decide(
    policy: &Policy,
    texts: &EpisodeTexts,
    observations: &[&Observation],
    progress: &[usize],
) -> Result<Vec<Decision>> {
    let b = observations.len();
    let goal = vec![texts.goal; b];
    let instructions = vec![texts.instructions.clone(); b];
    let fwd = policy.forward(&BatchInput {
        observations,
        texts: &texts.table.texts,
        goal: &goal,
        instructions: &instructions,
        progress,
        encoded: Some(&texts.encoded),
        teacher: None,
    })?;
    let offset = fwd.actor.offset.to_vec2::<f32>()?;
    let bins = arg_max_bins(&fwd.actor.rotation)?;
    let euler = policy.config.euler_bins();
    let gripper = arg_max_flags(&fwd.actor.gripper)?;
    let collision = arg_max_flags(&fwd.actor.collision)?;
    Ok((0..b)
        .map(|i| {
            let c = fwd.contact_xyz[i];
            let p = [
                f64::from(c[0] + offset[i][0]),
                f64::from(c[1] + offset[i][1]),
                f64::from(c[2] + offset[i][2]),
            ];
            let rot = euler.decode(bins[i]);
            Decision {
                action: Action {
                    pose: Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot),
                    gripper_open: gripper[i],
                    ignore_collisions: collision[i],
                },
                selected: fwd.labelled_instruction[i],
                contact: c,
            }
        })
        .collect())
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

/// Offline Instruction Selection over an episode's recorded steps: (steps, correct).
pub fn selection_accuracy(
    policy: &Policy,
    ep: &RecordedEpisode,
    texts: &EpisodeTexts,
    seed: u64,
) -> Result<(usize, usize)> {
    let (_, low_dim) = read_episode(&ep.dir).map_err(|e| PolicyError::File {
        path: ep.dir.clone(),
        message: e.to_string(),
    })?;
    let cfg = &policy.config;
    let steps = &ep.meta.steps;
    let obs: Vec<Observation> = (0..steps.len())
        .map(|k| {
            observe_recorded(
                ep,
                &low_dim,
                observation_frame(steps, k),
                cfg.pointnet.points,
                cfg.min_height,
                cloud_seed(seed, &ep.id, k),
            )
        })
        .collect::<Result<_>>()?;
    let refs: Vec<&Observation> = obs.iter().collect();
    let progress: Vec<usize> = (0..steps.len()).collect();
    let decisions = decide(policy, texts, &refs, &progress)?;
    let correct = decisions
        .iter()
        .enumerate()
        .filter(|(k, d)| d.selected == *k)
        .count();
    Ok((steps.len(), correct))
}

/// One episode's rollout and offline Instruction Selection (what `evaluate_episodes` runs
/// per episode; a result depends only on the options, the policy, the texts and the
/// episode, so callers may run episodes in any order or process).
pub fn evaluate_episode(
    opts: &EvalOptions,
    policy: Option<&Agent>,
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
    policy: Option<&Agent>,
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
            Some(p.encode(&goal, &instructions)?)
        }
        None => None,
    };
    if let (Some(p), Some(t)) = (policy, &texts) {
        let (n, c) = p.selection_accuracy(ep, t, opts.seed)?;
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
    let outcome = match (policy, &texts) {
        (Some(p), Some(t)) => execute_policy_watched(
            &mut sim,
            opts.max_steps,
            &executor,
            &mut |i, scene, frame| match p.decide_live(t, scene, frame, i, (opts.seed, &ep.id)) {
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
        _ => {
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
            Some(Agent::load(
                run,
                opts.text_encoder.as_deref(),
                &opts.device,
                opts.dtype,
            )?)
        }
        Method::Expert => None,
    };
    if opts.episodes_per_task == 0 {
        return Err(PolicyError::Invalid(
            "--episodes-per-task must be at least 1".into(),
        ));
    }
    let all = episodes(&opts.data, &opts.split, &opts.tasks)?;
    // The first `episodes_per_task` episodes of each task, in id order.
    let mut chosen: Vec<RecordedEpisode> = Vec::new();
    for task in nrvlm_sim::tasks::ALL {
        chosen.extend(
            all.iter()
                .filter(|e| e.meta.task == task.name())
                .take(opts.episodes_per_task)
                .cloned(),
        );
    }
    let filmed = filmed_episodes(opts, &chosen);
    let Some((i, n)) = shard else {
        return evaluate_chosen(opts, policy.as_ref(), &chosen, &filmed, progress);
    };
    let mine: Vec<RecordedEpisode> = chosen.into_iter().skip(i).step_by(n).collect();
    let (mut report, results) = evaluate_chosen(opts, policy.as_ref(), &mine, &filmed, progress)?;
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
    policy: Option<&Agent>,
    chosen: &[RecordedEpisode],
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(EvalReport, Vec<EpisodeResult>)> {
    evaluate_chosen(opts, policy, chosen, &filmed_episodes(opts, chosen), progress)
}

fn evaluate_chosen(
    opts: &EvalOptions,
    policy: Option<&Agent>,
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
        .map(Agent::model_name)
        .filter(|m| *m != "naturalvlm")
        .map(String::from);
    Ok((report, results))
}
