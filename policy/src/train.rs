//! Training: step samples of the train split, batches drawn from `(seed, step)` (so a
//! resumed run sees the same batches), AdamW with saveable moments, a JSONL loss log,
//! safetensors checkpoints and resume that continues exactly where the run stopped.

use std::path::PathBuf;
use std::time::Instant;

use candle_core::Device;
use candle_nn::VarMap;
use nrvlm_core::Rng;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::{AdamW, RunFolder};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use serde::{Deserialize, Serialize};

use crate::config::PolicyConfig;
use crate::data::{episodes, load_samples, InstructionSource, StepSample};
use crate::error::{read_json, PolicyError, Result};
use crate::model::{BatchInput, Policy, Teacher, TextTable};
use crate::prompt::Lexicon;

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub config: PolicyConfig,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub learning_rate: f64,
    pub text_encoder: PathBuf,
    pub tasks: Vec<String>,
    pub checkpoint_every: u64,
    pub log_every: u64,
}

/// `checkpoint/state.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub steps_done: u64,
    pub seed: u64,
    pub batch: usize,
    pub learning_rate: f64,
    pub data: String,
    pub tasks: Vec<String>,
}

/// One line of `train-log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogLine {
    pub step: u64,
    pub loss: f64,
    pub selection: f64,
    pub affordance: f64,
    pub offset: f64,
    pub rotation: f64,
    pub gripper: f64,
    pub collision: f64,
    pub alignment: f64,
    pub consistency: f64,
    pub selection_accuracy: f64,
    pub samples_per_s: f64,
}

/// `train.json`, written when training ends.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    pub data: String,
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub samples: usize,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub prompt_module: bool,
    pub text_encoder: String,
    pub trainable_parameters: usize,
    pub load_seconds: f64,
    pub train_seconds: f64,
    pub samples_per_s: f64,
}

/// The training tasks: `--tasks` or every task of the registry's train split.
pub fn train_tasks(tasks: &[String]) -> Vec<String> {
    if !tasks.is_empty() {
        return tasks.to_vec();
    }
    nrvlm_sim::tasks::ALL
        .iter()
        .filter(|t| t.group() == nrvlm_sim::task::TaskGroup::Train)
        .map(|t| t.name().to_string())
        .collect()
}

/// A batch's texts: each sample's episode instructions (one reference per step, drawn
/// from `rng`, the same for every sample of the episode) and its high-level instruction.
pub fn batch_texts(
    samples: &[&StepSample],
    episodes: &[RecordedEpisode],
    refs: &InstructionSource,
    rng: &mut Rng,
) -> Result<(TextTable, Vec<usize>, Vec<Vec<usize>>)> {
    let mut table = TextTable::default();
    let mut per_episode: std::collections::HashMap<usize, Vec<usize>> = Default::default();
    let mut goal = Vec::with_capacity(samples.len());
    let mut instructions = Vec::with_capacity(samples.len());
    for s in samples {
        let ep = &episodes[s.episode];
        if let std::collections::hash_map::Entry::Vacant(slot) = per_episode.entry(s.episode) {
            let mut ids = Vec::with_capacity(ep.steps());
            for k in 0..ep.steps() {
                let all = refs.all(ep, k)?;
                ids.push(table.add(&all[rng.below(all.len())]));
            }
            slot.insert(ids);
        }
        goal.push(table.add(&ep.meta.description));
        instructions.push(per_episode[&s.episode].clone());
    }
    Ok((table, goal, instructions))
}

/// The batch of optimizer step `step`: whole episodes drawn from `(seed, step)` until
/// `batch` samples (the last episode cut to fit).
pub fn draw_batch(by_episode: &[Vec<usize>], batch: usize, seed: u64, step: u64) -> (Vec<usize>, Rng) {
    let mut rng = Rng::named(seed, &format!("batch{step}"));
    let mut chosen = Vec::with_capacity(batch);
    while chosen.len() < batch {
        let e = rng.below(by_episode.len());
        for &i in &by_episode[e] {
            if chosen.len() < batch {
                chosen.push(i);
            }
        }
    }
    (chosen, rng)
}

pub fn train(opts: &TrainOptions, progress: &(dyn Fn(&str, u64, u64) + Sync)) -> Result<TrainReport> {
    let start = Instant::now();
    let device = Device::Cpu;
    let tasks = train_tasks(&opts.tasks);
    let eps = episodes(&opts.data, "train", &tasks)?;
    let refs = InstructionSource::references(&eps)?;
    let cfg = &opts.config;
    let total_eps = eps.len() as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let samples = load_samples(&eps, cfg.pointnet.points, cfg.min_height, opts.seed, &|| {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress("loading", d, total_eps);
    })?;
    let load_seconds = start.elapsed().as_secs_f64();
    let mut by_episode: Vec<Vec<usize>> = vec![Vec::new(); eps.len()];
    for (i, s) in samples.iter().enumerate() {
        by_episode[s.episode].push(i);
    }

    // The lexicon: every training reference with its step's verb and object.
    let mut examples = Vec::new();
    for s in &samples {
        for t in refs.all(&eps[s.episode], s.step)? {
            examples.push((t.clone(), s.verb.clone(), s.noun.clone()));
        }
    }
    let lexicon = Lexicon::learn(&examples);

    let run = RunFolder::open(&opts.out)?;
    let mut varmap = VarMap::new();
    let mut policy = Policy::build(cfg, &opts.text_encoder, lexicon.clone(), &varmap, &device)?;
    init_varmap(&varmap, opts.seed)?;
    // The soft prompt starts small (init_varmap treats it as a weight matrix).
    {
        let data = varmap.data().lock().expect("varmap lock");
        if let Some(p) = data.get("text.soft_prompt") {
            p.set(&(p.as_tensor() * 0.02)?)?;
        }
    }
    policy.refresh_label_features()?;
    let mut optim = AdamW::new(&varmap, opts.learning_rate)?;
    let state = TrainState {
        steps_done: 0,
        seed: opts.seed,
        batch: opts.batch,
        learning_rate: opts.learning_rate,
        data: opts.data.display().to_string(),
        tasks: tasks.clone(),
    };
    let mut steps_done = 0;
    if let Some(saved) = run.saved_state::<TrainState>()? {
        let mut cmp = saved.clone();
        cmp.steps_done = 0;
        if cmp != state {
            return Err(PolicyError::Invalid(format!(
                "{}: the checkpoint was made with other options (seed, batch, learning rate, data or \
                 tasks); use another --out or the same options",
                run.state_path().display()
            )));
        }
        let saved_cfg: PolicyConfig = read_json(&opts.out.join("config.json"))?;
        if &saved_cfg != cfg {
            return Err(PolicyError::Invalid(format!(
                "{}: the run was made with another model configuration",
                opts.out.join("config.json").display()
            )));
        }
        run.load_checkpoint(&mut varmap, &mut optim, saved.steps_done)?;
        policy.refresh_label_features()?;
        steps_done = saved.steps_done;
        // Log lines past the checkpoint are dropped: they will be made again.
        run.keep_log_lines(|l| serde_json::from_str::<LogLine>(l).is_ok_and(|x| x.step <= steps_done))?;
    } else {
        run.write_log::<LogLine>(&[])?;
    }
    policy.save_config(&run)?;

    let train_start = Instant::now();
    let mut trained = 0usize;
    let mut window = (Instant::now(), 0usize);
    let mut sums: Option<LogLine> = None;
    let mut in_window = 0u64;
    for step in steps_done..opts.steps {
        let (chosen, mut rng) = draw_batch(&by_episode, opts.batch, opts.seed, step);
        let batch: Vec<&StepSample> = chosen.iter().map(|&i| &samples[i]).collect();
        let (table, goal, instructions) = batch_texts(&batch, &eps, &refs, &mut rng)?;
        let observations: Vec<&crate::model::Observation> = batch.iter().map(|s| &s.observation).collect();
        let steps: Vec<usize> = batch.iter().map(|s| s.step).collect();
        let contacts: Vec<[f32; 3]> = batch.iter().map(|s| s.contact).collect();
        let fwd = policy.forward(&BatchInput {
            observations: &observations,
            texts: &table.texts,
            goal: &goal,
            instructions: &instructions,
            encoded: None,
            teacher: Some(Teacher {
                step: &steps,
                contact: &contacts,
            }),
        })?;
        let l = policy.loss(&fwd, &batch)?;
        if !l.line.loss.is_finite() {
            return Err(PolicyError::Invalid(format!(
                "step {step}: the loss is not finite"
            )));
        }
        optim.backward_step(&l.total)?;
        trained += batch.len();
        window.1 += batch.len();
        in_window += 1;
        sums = Some(match sums {
            None => l.line,
            Some(s) => add_lines(&s, &l.line),
        });
        let now = step + 1;
        if now % opts.log_every == 0 || now == opts.steps {
            let mut line = scale_line(sums.take().expect("summed"), in_window);
            line.step = now;
            line.samples_per_s = window.1 as f64 / window.0.elapsed().as_secs_f64().max(1e-9);
            run.append_log(&line)?;
            window = (Instant::now(), 0);
            in_window = 0;
        }
        if now % opts.checkpoint_every == 0 || now == opts.steps {
            let mut st = state.clone();
            st.steps_done = now;
            run.save_checkpoint(&varmap, &optim, &st)?;
        }
        progress("training", now, opts.steps);
    }
    let train_seconds = train_start.elapsed().as_secs_f64();
    let trainable_parameters = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
    let report = TrainReport {
        data: opts.data.display().to_string(),
        tasks,
        episodes: eps.len(),
        samples: samples.len(),
        steps: opts.steps,
        batch: opts.batch,
        seed: opts.seed,
        prompt_module: cfg.prompt_module,
        text_encoder: opts.text_encoder.display().to_string(),
        trainable_parameters,
        load_seconds,
        train_seconds,
        samples_per_s: trained as f64 / train_seconds.max(1e-9),
    };
    run.write_json("train.json", &report)?;
    Ok(report)
}

fn add_lines(a: &LogLine, b: &LogLine) -> LogLine {
    LogLine {
        step: 0,
        loss: a.loss + b.loss,
        selection: a.selection + b.selection,
        affordance: a.affordance + b.affordance,
        offset: a.offset + b.offset,
        rotation: a.rotation + b.rotation,
        gripper: a.gripper + b.gripper,
        collision: a.collision + b.collision,
        alignment: a.alignment + b.alignment,
        consistency: a.consistency + b.consistency,
        selection_accuracy: a.selection_accuracy + b.selection_accuracy,
        samples_per_s: 0.0,
    }
}

fn scale_line(a: LogLine, n: u64) -> LogLine {
    let k = 1.0 / n.max(1) as f64;
    LogLine {
        step: 0,
        loss: a.loss * k,
        selection: a.selection * k,
        affordance: a.affordance * k,
        offset: a.offset * k,
        rotation: a.rotation * k,
        gripper: a.gripper * k,
        collision: a.collision * k,
        alignment: a.alignment * k,
        consistency: a.consistency * k,
        selection_accuracy: a.selection_accuracy * k,
        samples_per_s: 0.0,
    }
}

pub fn to_json<T: Serialize>(v: &T) -> Result<Vec<u8>> {
    let mut s = serde_json::to_string_pretty(v).map_err(|e| PolicyError::Invalid(e.to_string()))?;
    s.push('\n');
    Ok(s.into_bytes())
}
