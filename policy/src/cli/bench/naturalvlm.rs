//! `nrvlm-policy bench --method naturalvlm`: inference latency per step (policy only, and the rendering and
//! fusion of an observation separately), text encoding per episode, training samples per
//! second end to end (batches drawn as training draws them, data-parallel shards), the
//! phases of one training step timed apart, and peak memory. Threads: candle and rayon
//! follow `RAYON_NUM_THREADS`.

use std::time::Instant;

use anyhow::Result;
use candle_core::Device;
use candle_nn::VarMap;
use nrvlm_core::cli::json_pretty;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::AdamW;
use serde::Serialize;

use super::{peak_rss_mb, BenchArgs, WARMUP_STEPS};
use crate::batch::TextCache;
use crate::data::{episodes, InstructionSource};
use crate::models::naturalvlm::config::PolicyConfig;
use crate::models::naturalvlm::prompt::Lexicon;
use crate::models::naturalvlm::run::{decide, encode_episode};
use crate::models::naturalvlm::train::{
    batch_gradients, load_data, make_batch, LoadSpec, Schedule, TrainData,
};
use crate::models::naturalvlm::{BatchInput, Policy, Teacher};
use crate::observe::observe_scene;
use crate::pointnet::Cloud;
use nrvlm_core::time::ms_since;

#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub threads: usize,
    pub points: usize,
    pub prompt_module: bool,
    pub soft_prompt: usize,
    pub inference_ms_per_step: Stats,
    pub observation_ms_per_step: Stats,
    pub text_encoding_ms_per_episode: Stats,
    pub train_samples_per_s: f64,
    pub train_ms_per_step: f64,
    pub batch: usize,
    pub shards: usize,
    /// One training step of the whole batch on one shard, phase by phase (medians, ms).
    pub phases_ms: Phases,
    pub peak_rss_mb: Option<f64>,
}

#[derive(Debug, Serialize)]
pub struct Phases {
    /// Drawing samples, point subsets, augmentation, texts, cached text features.
    pub batch: f64,
    /// Farthest-point sampling, ball query, 3-NN.
    pub sampling_and_grouping: f64,
    /// The text encoder inside the step (0 with the frozen cache).
    pub text_encoder_forward: f64,
    pub text_encoder_backward: f64,
    pub pointnet_forward: f64,
    pub pointnet_backward: f64,
    /// Selection, affordance, actor and prompt module: the step's forward and backward
    /// less the parts above.
    pub heads_forward: f64,
    pub heads_backward: f64,
    pub losses: f64,
    pub optimizer: f64,
}

#[derive(Debug, Serialize)]
pub struct Stats {
    pub median: f64,
    pub mean: f64,
    pub min: f64,
    pub runs: usize,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Stats {
        median: if n == 0 { f64::NAN } else { v[n / 2] },
        mean: v.iter().sum::<f64>() / n.max(1) as f64,
        min: v.first().copied().unwrap_or(f64::NAN),
        runs: n,
    }
}

fn median(v: &[f64]) -> f64 {
    stats(v.to_vec()).median
}

/// `bench --method naturalvlm`.
pub fn run(a: &BenchArgs) -> Result<String> {
    let test = episodes(&a.data, "test", &[])?;
    // The configuration first (the run's, or the default), so the samples load once.
    let config: PolicyConfig = match &a.run {
        Some(run) => crate::error::read_json(&run.join("config.json"))?,
        None => PolicyConfig {
            prompt_module: !a.no_prompt,
            ..PolicyConfig::default()
        },
    };
    let schedule = Schedule::default();
    let tasks = crate::training::train_tasks(&[]);
    let (train_eps, refs, samples) = load_data(
        &LoadSpec {
            data: &a.data,
            split: "train",
            tasks: &tasks,
            episodes_per_task: Some(a.episodes_per_task),
            points: schedule.stored_points,
            min_height: config.min_height,
            seed: 0,
        },
        &|_, _, _| {},
    )?;
    let encoder = nrvlm_nn::text::locate(a.text_encoder.as_deref())?;
    let (policy, varmap) = match &a.run {
        Some(run) => (Policy::load(run, a.text_encoder.as_deref(), &Device::Cpu)?, None),
        None => {
            let mut examples = Vec::new();
            for s in &samples {
                for t in refs.all(&train_eps[s.episode], s.step)? {
                    examples.push((t.clone(), s.verb.clone(), s.noun.clone()));
                }
            }
            let varmap = VarMap::new();
            let p = Policy::build(
                &config,
                &encoder,
                Lexicon::learn(&examples),
                &varmap,
                &Device::Cpu,
            )?;
            init_varmap(&varmap, 0)?;
            (p, Some(varmap))
        }
    };
    let cfg = policy.config.clone();
    let ep = &test[0];
    let test_refs = InstructionSource::references(std::slice::from_ref(ep))?;
    let instructions = test_refs.for_episode(ep, 0, false, "references")?;
    let mut text_ms = Vec::new();
    let mut texts = encode_episode(&policy, &ep.meta.description, &instructions)?;
    for _ in 0..a.repeats.min(10) {
        let t = Instant::now();
        texts = encode_episode(&policy, &ep.meta.description, &instructions)?;
        text_ms.push(ms_since(t));
    }
    let sim = nrvlm_sim::rollout::LiveEpisode::spawn(&ep.meta.task, ep.meta.variation, ep.meta.seed)?;
    let mut obs_ms = Vec::new();
    let mut obs = observe_scene(&sim.scene, true, cfg.pointnet.points, cfg.min_height, 0)?;
    for i in 0..a.repeats.min(10) {
        let t = Instant::now();
        obs = observe_scene(&sim.scene, true, cfg.pointnet.points, cfg.min_height, i as u64)?;
        obs_ms.push(ms_since(t));
    }
    decide(&policy, &texts, &[&obs], &[0])?;
    let mut infer_ms = Vec::new();
    for _ in 0..a.repeats {
        let t = Instant::now();
        decide(&policy, &texts, &[&obs], &[0])?;
        infer_ms.push(ms_since(t));
    }

    // Training steps on a fresh copy (a loaded run is not modified).
    let train_varmap = varmap.unwrap_or_else(VarMap::new);
    let train_policy = if a.run.is_some() {
        let p = Policy::build(
            &cfg,
            &encoder,
            policy.lexicon.clone(),
            &train_varmap,
            &Device::Cpu,
        )?;
        init_varmap(&train_varmap, 0)?;
        p
    } else {
        policy
    };
    let cache = if cfg.soft_prompt == 0 {
        let mut all: Vec<String> = refs.texts.values().flatten().cloned().collect();
        for e in &train_eps {
            all.push(e.meta.description.clone());
            all.push(crate::data::generic_goal(&e.meta.task));
        }
        Some(TextCache::build(&train_policy.text, all, &|_, _| {})?)
    } else {
        None
    };
    let data = TrainData::new(train_eps, refs, samples, cache)?;
    let mut optim = AdamW::new(&train_varmap, 5e-4)?;
    let total_steps = (a.train_steps * 2 + WARMUP_STEPS) as u64;

    // End to end, as `train` runs a step (the first steps warm caches and are not timed).
    let mut seconds = 0.0;
    let mut trained = 0usize;
    for step in 0..(a.train_steps + WARMUP_STEPS) as u64 {
        let t = Instant::now();
        let batch = make_batch(&data, &cfg, &schedule, a.batch, 0, step, total_steps)?;
        let (grads, _) = batch_gradients(&train_policy, &batch, a.shards)?;
        optim.step_sum(&grads)?;
        if step >= WARMUP_STEPS as u64 {
            seconds += t.elapsed().as_secs_f64();
            trained += batch.samples.len();
        }
    }

    // Phase by phase, the whole batch on one shard.
    let mut ph: Vec<[f64; 10]> = Vec::new();
    for step in 0..a.train_steps.min(5) as u64 {
        let mut p = [0f64; 10];
        let t = Instant::now();
        let batch = make_batch(&data, &cfg, &schedule, a.batch, 1, step, total_steps)?;
        p[0] = ms_since(t);
        let observations: Vec<&crate::observe::Observation> =
            batch.samples.iter().map(|s| &s.observation).collect();
        let t = Instant::now();
        let geometry = train_policy.geometry(&observations);
        p[1] = ms_since(t);
        if batch.encoded.is_none() {
            let t = Instant::now();
            let enc = train_policy.text.encode(&batch.texts.texts)?;
            p[2] = ms_since(t);
            let t = Instant::now();
            enc.sum_all()?.backward()?;
            p[3] = ms_since(t);
        }
        let clouds: Vec<&[[f32; 6]]> = observations.iter().map(|o| o.cloud.as_slice()).collect();
        let cloud = Cloud::new(&clouds, &|x| cfg.normalise(x), &Device::Cpu)?;
        let t = Instant::now();
        let pf = train_policy
            .pointnet
            .forward(&cloud, &geometry, train_policy.compute_dtype())?;
        p[4] = ms_since(t);
        let t = Instant::now();
        (pf.per_point.sum_all()? + pf.global.sum_all()?)?.backward()?;
        p[5] = ms_since(t);
        let steps: Vec<usize> = batch.samples.iter().map(|s| s.step).collect();
        let contacts: Vec<[f32; 3]> = batch.samples.iter().map(|s| s.contact).collect();
        let t = Instant::now();
        let fwd = train_policy.forward_with(
            &BatchInput {
                observations: &observations,
                texts: &batch.texts.texts,
                goal: &batch.goal,
                instructions: &batch.instructions,
                progress: &steps,
                encoded: batch.encoded.as_ref(),
                teacher: Some(Teacher {
                    step: &steps,
                    contact: &contacts,
                    true_prompt: &batch.true_prompt,
                }),
            },
            &geometry,
        )?;
        p[6] = (ms_since(t) - p[4] - p[2]).max(0.0);
        let refs: Vec<&crate::data::StepSample> = batch.samples.iter().collect();
        let t = Instant::now();
        let l = train_policy.loss(&fwd, &refs)?;
        p[8] = ms_since(t);
        let t = Instant::now();
        let grads = l.total.backward()?;
        p[7] = (ms_since(t) - p[5] - p[3]).max(0.0);
        let t = Instant::now();
        optim.step_sum(&[grads])?;
        p[9] = ms_since(t);
        ph.push(p);
    }
    let col = |i: usize| median(&ph.iter().map(|p| p[i]).collect::<Vec<_>>());
    let report = BenchReport {
        threads: candle_core::utils::get_num_threads(),
        points: cfg.pointnet.points,
        prompt_module: cfg.prompt_module,
        soft_prompt: cfg.soft_prompt,
        inference_ms_per_step: stats(infer_ms),
        observation_ms_per_step: stats(obs_ms),
        text_encoding_ms_per_episode: stats(text_ms),
        train_samples_per_s: trained as f64 / seconds.max(1e-9),
        train_ms_per_step: seconds * 1e3 / a.train_steps as f64,
        batch: a.batch,
        shards: a.shards,
        phases_ms: Phases {
            batch: col(0),
            sampling_and_grouping: col(1),
            text_encoder_forward: col(2),
            text_encoder_backward: col(3),
            pointnet_forward: col(4),
            pointnet_backward: col(5),
            heads_forward: col(6),
            heads_backward: col(7),
            losses: col(8),
            optimizer: col(9),
        },
        peak_rss_mb: peak_rss_mb(),
    };
    Ok(match a.format {
        crate::cli::Format::Json => json_pretty(&report),
        _ => render(&report),
    })
}

fn render(r: &BenchReport) -> String {
    let s = |x: &Stats| {
        format!(
            "{:.1} (mean {:.1}, min {:.1}, {} runs)",
            x.median, x.mean, x.min, x.runs
        )
    };
    let p = &r.phases_ms;
    let mut rows = vec![
        ("threads".to_string(), r.threads.to_string()),
        ("points per cloud".into(), r.points.to_string()),
        ("prompt module".into(), r.prompt_module.to_string()),
        ("soft prompt vectors".into(), r.soft_prompt.to_string()),
        (
            "inference ms/step (no render)".into(),
            s(&r.inference_ms_per_step),
        ),
        ("render + fuse ms/step".into(), s(&r.observation_ms_per_step)),
        (
            "text encoding ms/episode".into(),
            s(&r.text_encoding_ms_per_episode),
        ),
        (
            "training samples/s".into(),
            format!(
                "{:.2} (batch {}, {} shards, {:.0} ms/step)",
                r.train_samples_per_s, r.batch, r.shards, r.train_ms_per_step
            ),
        ),
    ];
    for (name, v) in [
        ("batch drawing", p.batch),
        ("sampling + grouping", p.sampling_and_grouping),
        ("text encoder forward", p.text_encoder_forward),
        ("text encoder backward", p.text_encoder_backward),
        ("PointNet++ forward", p.pointnet_forward),
        ("PointNet++ backward", p.pointnet_backward),
        ("heads forward", p.heads_forward),
        ("heads backward", p.heads_backward),
        ("losses", p.losses),
        ("optimizer", p.optimizer),
    ] {
        rows.push((format!("  step phase ms: {name}"), format!("{v:.1}")));
    }
    rows.push((
        "peak RSS MB".into(),
        r.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
    ));
    let width = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0) + 2;
    rows.iter().map(|(k, v)| format!("{k:<width$}{v}\n")).collect()
}
