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
use nrvlm_sim::rollout::{execute_policy, LiveEpisode};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{cloud_seed, episodes, observation_frame, InstructionSource};
use crate::error::{PolicyError, Result};
use crate::model::{BatchInput, Observation, Policy, TextTable};
use crate::observe::{observe_recorded, observe_scene};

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

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskResult {
    pub task: String,
    pub split: String,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: Option<f64>,
    pub selection_steps: usize,
    pub selection_correct: usize,
    pub instruction_following: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Average {
    pub tasks: usize,
    pub success_rate: Option<f64>,
    pub instruction_following: Option<f64>,
}

impl Average {
    fn none() -> Average {
        Average {
            tasks: 0,
            success_rate: None,
            instruction_following: None,
        }
    }
}

/// `eval --format json` / `--out`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalReport {
    pub format: String,
    pub label: String,
    pub method: Method,
    pub run: Option<String>,
    pub prompt_module: Option<bool>,
    pub instructions: String,
    pub data: String,
    pub split: String,
    pub episodes_per_task: usize,
    pub max_steps: usize,
    pub seed: u64,
    pub rollouts: bool,
    #[serde(default)]
    pub retry_ignoring_collisions: bool,
    #[serde(default)]
    pub generic_goal: bool,
    /// Episodes by how they ended ([`failure_kind`]).
    #[serde(default)]
    pub outcomes: std::collections::BTreeMap<String, usize>,
    /// Episodes that ended on an invalid action (unreachable, outside the workspace, no
    /// collision-free path).
    #[serde(default)]
    pub invalid_action_episodes: usize,
    /// Steps fed an empty instruction because the file had none (`--allow-missing`).
    #[serde(default)]
    pub missing_instructions: usize,
    pub tasks: Vec<TaskResult>,
    pub average: Average,
    pub train_tasks: Average,
    pub novel_tasks: Average,
    pub seconds: f64,
    /// `I/N` for a shard's partial report (`eval --shard`); absent for a whole run and
    /// for a merged one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<String>,
    /// What wrote this report: tool, version, commit, command line (absent in reports
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<nrvlm_core::Provenance>,
}

/// How an episode ended, in a few kinds: "success", the invalid actions (RLBench's
/// `InvalidActionError`: "unreachable", "outside workspace", "no collision-free path"),
/// "not solved" (out of actions or the policy stopped) and "physics".
pub fn failure_kind(failure: Option<&str>) -> &'static str {
    match failure {
        None => "success",
        Some(f) if f.starts_with("action ") => {
            if f.contains("not reachable") {
                "unreachable"
            } else if f.contains("outside the workspace") {
                "outside workspace"
            } else if f.contains("collision-free") {
                "no collision-free path"
            } else {
                "invalid action"
            }
        }
        Some(f) if f.starts_with("physics") => "physics",
        Some(f) if f.starts_with("not solved") => "not solved",
        Some(_) => "other",
    }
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
    let bins = fwd.actor.rotation.argmax(2)?.to_vec2::<u32>()?;
    let euler = policy.config.euler_bins();
    let gripper = fwd.actor.gripper.argmax(1)?.to_vec1::<u32>()?;
    let collision = fwd.actor.collision.argmax(1)?.to_vec1::<u32>()?;
    Ok((0..b)
        .map(|i| {
            let c = fwd.contact_xyz[i];
            let p = [
                f64::from(c[0] + offset[i][0]),
                f64::from(c[1] + offset[i][1]),
                f64::from(c[2] + offset[i][2]),
            ];
            let b = &bins[i];
            let rot = euler.decode([b[0] as usize, b[1] as usize, b[2] as usize]);
            Decision {
                action: Action {
                    pose: Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot),
                    gripper_open: gripper[i] == 1,
                    ignore_collisions: collision[i] == 1,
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
    policy: Option<&Policy>,
    source: &InstructionSource,
    source_file: &str,
    ep: &RecordedEpisode,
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
            Some(encode_episode(p, &goal, &instructions)?)
        }
        None => None,
    };
    if let (Some(p), Some(t)) = (policy, &texts) {
        let (n, c) = selection_accuracy(p, ep, t, opts.seed)?;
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
    let outcome = match (policy, &texts) {
        (Some(p), Some(t)) => execute_policy(&mut sim, opts.max_steps, &executor, &mut |i, scene, frame| {
            let seed = cloud_seed(opts.seed, &format!("{}#rollout", ep.id), i);
            let obs = match observe_scene(
                scene,
                frame.gripper_open,
                p.config.pointnet.points,
                p.config.min_height,
                seed,
            ) {
                Ok(o) => o,
                Err(e) => {
                    error = Some(e);
                    return None;
                }
            };
            match decide(p, t, &[&obs], &[i]) {
                Ok(mut d) => {
                    let d = d.remove(0);
                    logs.push(log_action(&d.action, Some(d.selected), Some(d.contact)));
                    Some(d.action)
                }
                Err(e) => {
                    error = Some(e);
                    None
                }
            }
        }),
        _ => {
            let recorded: Vec<Action> = meta.steps.iter().map(|s| Action::from(&s.action)).collect();
            execute_policy(&mut sim, opts.max_steps, &executor, &mut |i, _, _| {
                let a = recorded.get(i)?.clone();
                logs.push(log_action(&a, None, None));
                Some(a)
            })
        }
    };
    if let Some(e) = error {
        return Err(e);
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
            Some(Policy::load(run, opts.text_encoder.as_deref())?)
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
    let Some((i, n)) = shard else {
        return evaluate_episodes(opts, policy.as_ref(), &chosen, progress);
    };
    let mine: Vec<RecordedEpisode> = chosen.into_iter().skip(i).step_by(n).collect();
    let (mut report, results) = evaluate_episodes(opts, policy.as_ref(), &mine, progress)?;
    report.shard = Some(format!("{i}/{n}"));
    Ok((report, results))
}

/// Joins the shards of one evaluation (each a report and its per-episode results, in any
/// order) into the report the whole run gives, every count and average recomputed
/// (`seconds` is the shards' sum), and the whole run's episode order as (shard as given,
/// index in its results): a caller copies each shard's episode lines in that order, so
/// the merged file holds their bytes unchanged.
pub fn merge(shards: Vec<(EvalReport, Vec<EpisodeResult>)>) -> Result<(EvalReport, Vec<(usize, usize)>)> {
    let parse = |r: &EvalReport| -> Result<(usize, usize)> {
        let text = r.shard.as_deref().ok_or_else(|| {
            PolicyError::Invalid(format!("report '{}' is not a shard (no 'shard' field)", r.label))
        })?;
        nrvlm_core::cli::parse_shard(text).map_err(|e| PolicyError::Invalid(e.to_string()))
    };
    let mut by_index: Vec<Option<(usize, EvalReport, Vec<EpisodeResult>)>> = Vec::new();
    let mut count = None;
    for (given, (report, results)) in shards.into_iter().enumerate() {
        let (i, n) = parse(&report)?;
        if *count.get_or_insert(n) != n {
            return Err(PolicyError::Invalid(format!(
                "shard {i}/{n} is of another split of the work than the others (/{})",
                count.unwrap_or(0)
            )));
        }
        by_index.resize_with(n, || None);
        if by_index[i].is_some() {
            return Err(PolicyError::Invalid(format!("shard {i}/{n} is given twice")));
        }
        by_index[i] = Some((given, report, results));
    }
    let missing: Vec<String> = by_index
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_none())
        .map(|(i, _)| format!("{i}/{}", by_index.len()))
        .collect();
    if !missing.is_empty() || by_index.is_empty() {
        return Err(PolicyError::Invalid(format!(
            "shards missing: {}",
            missing.join(", ")
        )));
    }
    let shards: Vec<(usize, EvalReport, Vec<EpisodeResult>)> = by_index.into_iter().flatten().collect();
    let template = &shards[0].1;
    for (_, r, _) in &shards[1..] {
        let same = |a: &EvalReport| {
            (
                a.label.clone(),
                a.method,
                a.run.clone(),
                a.prompt_module,
                a.instructions.clone(),
                a.data.clone(),
                a.split.clone(),
                a.max_steps,
                a.seed,
                a.rollouts,
                a.retry_ignoring_collisions,
                a.generic_goal,
            )
        };
        if same(r) != same(template) {
            return Err(PolicyError::Invalid(format!(
                "shard {} was run with other settings than shard {} (run, data, split, instructions, \
                 seed, protocol and label must agree)",
                r.shard.as_deref().unwrap_or("?"),
                template.shard.as_deref().unwrap_or("?")
            )));
        }
    }
    // The whole run's k-th episode is shard (k mod n)'s (k div n)-th.
    let n = shards.len();
    let total: usize = shards.iter().map(|(_, _, rs)| rs.len()).sum();
    let mut merged = Vec::with_capacity(total);
    let mut order = Vec::with_capacity(total);
    for k in 0..total {
        let (given, _, results) = &shards[k % n];
        let Some(r) = results.get(k / n) else {
            return Err(PolicyError::Invalid(format!(
                "shard {}/{n} holds fewer episodes than the split of the work gives it",
                k % n
            )));
        };
        merged.push(r.clone());
        order.push((*given, k / n));
    }
    let seconds = shards.iter().map(|(_, r, _)| r.seconds).sum();
    let report = EvalReport {
        shard: None,
        seconds,
        provenance: Some(nrvlm_core::Provenance::current(
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
        )),
        ..with_summary(template.clone(), &merged)
    };
    Ok((report, order))
}

/// `report` with every figure taken from `results` (tasks, averages, outcomes, counts).
fn with_summary(report: EvalReport, results: &[EpisodeResult]) -> EvalReport {
    let rollouts = report.rollouts;
    let mut tasks = Vec::new();
    for task in nrvlm_sim::tasks::ALL {
        let rs: Vec<&EpisodeResult> = results.iter().filter(|r| r.task == task.name()).collect();
        if rs.is_empty() {
            continue;
        }
        let successes = rs.iter().filter(|r| r.success).count();
        let steps: usize = rs.iter().map(|r| r.selection_steps).sum();
        let correct: usize = rs.iter().map(|r| r.selection_correct).sum();
        tasks.push(TaskResult {
            task: task.name().to_string(),
            split: if task.group() == nrvlm_sim::task::TaskGroup::Train {
                "train"
            } else {
                "novel"
            }
            .into(),
            episodes: rs.len(),
            successes,
            success_rate: rollouts.then(|| successes as f64 / rs.len() as f64),
            selection_steps: steps,
            selection_correct: correct,
            instruction_following: (steps > 0).then(|| correct as f64 / steps as f64),
        });
    }
    let avg = |filter: &dyn Fn(&TaskResult) -> bool| {
        let ts: Vec<&TaskResult> = tasks.iter().filter(|t| filter(t)).collect();
        let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        Average {
            tasks: ts.len(),
            success_rate: mean(ts.iter().filter_map(|t| t.success_rate).collect()),
            instruction_following: mean(ts.iter().filter_map(|t| t.instruction_following).collect()),
        }
    };
    let mut outcomes = std::collections::BTreeMap::new();
    if rollouts {
        for r in results {
            *outcomes
                .entry(failure_kind(r.failure.as_deref()).to_string())
                .or_insert(0) += 1;
        }
    }
    EvalReport {
        outcomes,
        invalid_action_episodes: results
            .iter()
            .filter(|r| r.failure.as_deref().is_some_and(|f| f.starts_with("action ")))
            .count(),
        missing_instructions: results.iter().map(|r| r.missing_instructions).sum(),
        average: avg(&|_| true),
        train_tasks: avg(&|t| t.split == "train"),
        novel_tasks: avg(&|t| t.split == "novel"),
        // What ran, not what was asked: a task may hold fewer episodes.
        episodes_per_task: tasks.iter().map(|t| t.episodes).max().unwrap_or(0),
        tasks,
        ..report
    }
}

/// Evaluates `policy` (None: the expert replay) on the given episodes.
pub fn evaluate_episodes(
    opts: &EvalOptions,
    policy: Option<&Policy>,
    chosen: &[RecordedEpisode],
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
            let r = evaluate_episode(opts, policy, &source, &source_file, ep);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d, total);
            r
        })
        .collect();
    let results: Vec<EpisodeResult> = results.into_iter().collect::<Result<_>>()?;
    let report = report_from_results(
        opts,
        policy.map(|p| p.config.prompt_module),
        &source.name,
        &results,
        start.elapsed().as_secs_f64(),
    );
    Ok((report, results))
}

/// The report of finished episodes (`prompt_module` None for the expert; `source_name`
/// the instruction file's `source` values).
pub fn report_from_results(
    opts: &EvalOptions,
    prompt_module: Option<bool>,
    source_name: &str,
    results: &[EpisodeResult],
    seconds: f64,
) -> EvalReport {
    let label = opts
        .label
        .clone()
        .unwrap_or_else(|| match (&opts.method, &opts.run) {
            (Method::Expert, _) => "expert".to_string(),
            (_, Some(r)) => r
                .file_name()
                .map_or("policy".into(), |n| n.to_string_lossy().into_owned()),
            _ => "policy".into(),
        });
    let settings = EvalReport {
        provenance: Some(nrvlm_core::Provenance::current(
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
        )),
        format: FORMAT.into(),
        label,
        method: opts.method,
        run: opts.run.as_deref().map(nrvlm_core::fs::portable_path),
        prompt_module,
        instructions: match &opts.instructions {
            Some(f) => format!("{} ({source_name})", nrvlm_core::fs::portable_path(f)),
            None => "reference (one annotator per episode)".into(),
        },
        data: nrvlm_core::fs::portable_path(&opts.data),
        split: opts.split.clone(),
        episodes_per_task: 0,
        max_steps: opts.max_steps,
        seed: opts.seed,
        rollouts: !opts.no_rollouts,
        retry_ignoring_collisions: opts.retry_ignoring_collisions,
        generic_goal: opts.generic_goal,
        outcomes: Default::default(),
        invalid_action_episodes: 0,
        missing_instructions: 0,
        tasks: Vec::new(),
        average: Average::none(),
        train_tasks: Average::none(),
        novel_tasks: Average::none(),
        seconds,
        shard: None,
    };
    with_summary(settings, results)
}
