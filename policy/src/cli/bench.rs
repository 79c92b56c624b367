//! `nrvlm-policy bench`: inference latency per step (policy only, and the rendering and
//! fusion of an observation separately), text encoding per episode, training samples per
//! second, and peak memory. Threads: candle and rayon follow `RAYON_NUM_THREADS`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use candle_core::Device;
use candle_nn::VarMap;
use clap::Args;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::AdamW;
use serde::Serialize;

use crate::config::PolicyConfig;
use crate::data::{episodes, load_samples, InstructionSource};
use crate::eval::{decide, encode_episode};
use crate::model::Policy;
use crate::model::{BatchInput, Teacher};
use crate::observe::observe_scene;
use crate::prompt::Lexicon;
use crate::train::{batch_texts, draw_batch, to_json};

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// A trained run (default: a freshly initialised policy of the default configuration).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// The dataset whose test episodes give observations and whose train episodes the
    /// training steps.
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Timed inference calls.
    #[arg(long, default_value_t = 30)]
    pub repeats: usize,
    /// Timed training steps.
    #[arg(long, default_value_t = 10)]
    pub train_steps: usize,
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    #[arg(long)]
    pub no_prompt: bool,
    #[arg(long, value_enum, default_value_t = super::Format::Text)]
    pub format: super::Format,
}

#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub threads: usize,
    pub points: usize,
    pub prompt_module: bool,
    pub inference_ms_per_step: Stats,
    pub observation_ms_per_step: Stats,
    pub text_encoding_ms_per_episode: Stats,
    pub train_samples_per_s: f64,
    pub train_ms_per_step: f64,
    pub batch: usize,
    pub peak_rss_mb: Option<f64>,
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

/// Peak resident memory (Linux `VmHWM`), in MB.
pub fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub fn run(a: &BenchArgs) -> Result<String> {
    if a.repeats == 0 || a.batch == 0 {
        bail!("--repeats and --batch must be positive");
    }
    let test = episodes(&a.data, "test", &[])?;
    let train_eps = episodes(&a.data, "train", &[])?;
    let train_eps: Vec<_> = train_eps.into_iter().take(8).collect();
    let refs = InstructionSource::references(&train_eps)?;
    // The configuration first (the run's, or the default), so the samples load once.
    let config: PolicyConfig = match &a.run {
        Some(run) => crate::error::read_json(&run.join("config.json"))?,
        None => PolicyConfig {
            prompt_module: !a.no_prompt,
            ..PolicyConfig::default()
        },
    };
    let samples = load_samples(&train_eps, config.pointnet.points, config.min_height, 0, &|| {})?;
    let (policy, varmap) = match &a.run {
        Some(run) => (Policy::load(run, a.text_encoder.as_deref())?, None),
        None => {
            let mut examples = Vec::new();
            for s in &samples {
                for t in refs.all(&train_eps[s.episode], s.step)? {
                    examples.push((t.clone(), s.verb.clone(), s.noun.clone()));
                }
            }
            let encoder = crate::text_encoder::locate(a.text_encoder.as_deref())?;
            let varmap = VarMap::new();
            let mut p = Policy::build(
                &config,
                &encoder,
                Lexicon::learn(&examples),
                &varmap,
                &Device::Cpu,
            )?;
            init_varmap(&varmap, 0)?;
            p.refresh_label_features()?;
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
        text_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let sim = nrvlm_sim::rollout::LiveEpisode::spawn(&ep.meta.task, ep.meta.variation, ep.meta.seed)?;
    let mut obs_ms = Vec::new();
    let mut obs = observe_scene(&sim.scene, true, cfg.pointnet.points, cfg.min_height, 0)?;
    for i in 0..a.repeats.min(10) {
        let t = Instant::now();
        obs = observe_scene(&sim.scene, true, cfg.pointnet.points, cfg.min_height, i as u64)?;
        obs_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    decide(&policy, &texts, &[&obs])?;
    let mut infer_ms = Vec::new();
    for _ in 0..a.repeats {
        let t = Instant::now();
        decide(&policy, &texts, &[&obs])?;
        infer_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }

    // Training steps on a fresh copy (a loaded run is not modified).
    let train_varmap = match varmap {
        Some(v) => v,
        None => VarMap::new(),
    };
    let train_policy = if a.run.is_some() {
        let encoder = crate::text_encoder::locate(a.text_encoder.as_deref())?;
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
    let mut optim = AdamW::new(&train_varmap, 5e-4)?;
    let mut by_episode: Vec<Vec<usize>> = vec![Vec::new(); train_eps.len()];
    for (i, s) in samples.iter().enumerate() {
        by_episode[s.episode].push(i);
    }
    let mut seconds = 0.0;
    let mut trained = 0usize;
    for step in 0..a.train_steps + 1 {
        // Batches as training draws them: whole episodes.
        let (chosen, mut rng) = draw_batch(&by_episode, a.batch, 0, step as u64);
        let batch: Vec<&crate::data::StepSample> = chosen.iter().map(|&i| &samples[i]).collect();
        let t = Instant::now();
        let (table, goal, ins) = batch_texts(&batch, &train_eps, &refs, &mut rng)?;
        let observations: Vec<_> = batch.iter().map(|s| &s.observation).collect();
        let steps: Vec<usize> = batch.iter().map(|s| s.step).collect();
        let contacts: Vec<[f32; 3]> = batch.iter().map(|s| s.contact).collect();
        let fwd = train_policy.forward(&BatchInput {
            observations: &observations,
            texts: &table.texts,
            goal: &goal,
            instructions: &ins,
            encoded: None,
            teacher: Some(Teacher {
                step: &steps,
                contact: &contacts,
            }),
        })?;
        let l = train_policy.loss(&fwd, &batch)?;
        optim.backward_step(&l.total)?;
        // The first step warms caches and is not timed.
        if step > 0 {
            seconds += t.elapsed().as_secs_f64();
            trained += batch.len();
        }
    }
    let report = BenchReport {
        threads: candle_core::utils::get_num_threads(),
        points: cfg.pointnet.points,
        prompt_module: cfg.prompt_module,
        inference_ms_per_step: stats(infer_ms),
        observation_ms_per_step: stats(obs_ms),
        text_encoding_ms_per_episode: stats(text_ms),
        train_samples_per_s: trained as f64 / seconds.max(1e-9),
        train_ms_per_step: seconds * 1e3 / a.train_steps.max(1) as f64,
        batch: a.batch,
        peak_rss_mb: peak_rss_mb(),
    };
    Ok(match a.format {
        super::Format::Json => String::from_utf8(to_json(&report)?)?,
        _ => {
            let s = |x: &Stats| {
                format!(
                    "{:.1} (mean {:.1}, min {:.1}, {} runs)",
                    x.median, x.mean, x.min, x.runs
                )
            };
            format!(
                "threads                         {}\n\
                 points per cloud                {}\n\
                 prompt module                   {}\n\
                 inference ms/step (no render)   {}\n\
                 render + fuse ms/step           {}\n\
                 text encoding ms/episode        {}\n\
                 training samples/s              {:.2} (batch {}, {:.0} ms/step)\n\
                 peak RSS MB                     {}\n",
                report.threads,
                report.points,
                report.prompt_module,
                s(&report.inference_ms_per_step),
                s(&report.observation_ms_per_step),
                s(&report.text_encoding_ms_per_episode),
                report.train_samples_per_s,
                report.batch,
                report.train_ms_per_step,
                report.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
            )
        }
    })
}
