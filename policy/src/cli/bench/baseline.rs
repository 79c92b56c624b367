//! `nrvlm-policy bench --method ibc|ibc-f|peract|peract-f`: a baseline's figures at its
//! default configuration (I-BC: four 128 x 128 RGB-D cameras; PerAct: 32^3 voxels of the
//! fused cloud): training samples per second end to end and each step phase by phase
//! (assembling the batch, forward, backward, optimizer; a short run from scratch on the
//! first train episodes of each task, as `train` runs it), inference latency per step and
//! the observation (rendering, and for PerAct fusing the cloud) apart, peak memory.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use candle_core::Device;
use serde::Serialize;

use super::{peak_rss_mb, BenchArgs, WARMUP_STEPS};
use crate::data::{cloud_seed, episodes, InstructionSource};
use crate::models::ibc::images::RgbdImages;
use crate::models::ibc::run::IbcRun;
use crate::models::ibc::IbcConfig;
use crate::models::peract::run::PerActRun;
use crate::models::peract::PerActConfig;
use crate::observe::observe_scene;
use crate::training::baseline::BaselineTrainOptions;
use crate::training::{LogLine, Phases};
use nrvlm_core::cli::json_pretty;
use nrvlm_core::time::ms_since;

#[derive(Debug, Serialize)]
pub struct BaselineBenchReport {
    pub method: String,
    pub threads: usize,
    /// What the model reads, in words (cameras and resolution, or voxels and points).
    pub input: String,
    pub trainable_parameters: usize,
    pub batch: usize,
    pub train_steps: u64,
    pub train_samples_per_s: f64,
    pub train_ms_per_step: f64,
    /// The training steps' time phase by phase (mean ms per step).
    pub train_phases_ms: Phases,
    /// Median over the repeats.
    pub inference_ms_per_step: f64,
    pub observation_ms_per_step: f64,
    pub peak_rss_mb: Option<f64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn options<C>(a: &BenchArgs, out: &Path, text_encoder: &Path, config: C) -> BaselineTrainOptions<C> {
    BaselineTrainOptions {
        data: a.data.clone(),
        out: out.to_path_buf(),
        config,
        steps: (a.train_steps + WARMUP_STEPS) as u64,
        batch: a.batch,
        seed: 0,
        learning_rate: 1e-3,
        warmup: 1,
        text_encoder: text_encoder.to_path_buf(),
        tasks: Vec::new(),
        checkpoint_every: u64::MAX,
        // A log line per step: its speed, validation left out, after the warm-up.
        log_every: 1,
        stop_after: None,
        val_every: u64::MAX,
        val_episodes_per_task: 1,
        device: Device::Cpu,
        dtype: candle_core::DType::F32,
        shards: a.shards,
        episodes_per_task: Some(a.episodes_per_task),
    }
}

pub fn run(a: &BenchArgs) -> Result<String> {
    let text_encoder = nrvlm_nn::text::locate(a.text_encoder.as_deref())?;
    // A scratch run folder, removed afterwards (the figures are what is kept).
    let out = std::env::temp_dir().join(format!("nrvlm-bench-baseline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = timed(a, &out, &text_encoder);
    let _ = std::fs::remove_dir_all(&out);
    let bench = result?;
    Ok(match a.format {
        crate::cli::Format::Json => json_pretty(&bench),
        _ => {
            let p = &bench.train_phases_ms;
            let rows = [
                ("training samples/s", format!("{:.1}", bench.train_samples_per_s)),
                ("training ms/step", format!("{:.0}", bench.train_ms_per_step)),
                ("  phase ms: assemble", format!("{:.0}", p.assemble)),
                ("  phase ms: forward + losses", format!("{:.0}", p.forward)),
                ("  phase ms: backward", format!("{:.0}", p.backward)),
                ("  phase ms: optimizer", format!("{:.0}", p.optimizer)),
                ("inference ms/step", format!("{:.1}", bench.inference_ms_per_step)),
                (
                    "observation ms/step",
                    format!("{:.1}", bench.observation_ms_per_step),
                ),
                (
                    "peak memory MB",
                    bench.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
                ),
            ];
            let mut s = format!(
                "{} ({} parameters, {}, batch {}, {} threads)\n",
                bench.method, bench.trainable_parameters, bench.input, bench.batch, bench.threads
            );
            for (k, v) in rows {
                s.push_str(&format!("{k:<32}{v:>10}\n"));
            }
            s
        }
    })
}

/// The mean wall time of the run's steps after the warm-up, from its per-step log lines.
fn steady_ms_per_step(out: &Path, batch: usize) -> Result<f64> {
    let lines: Vec<LogLine> = nrvlm_nn::run::RunFolder::open(out)?.read_log()?;
    let ms: Vec<f64> = lines
        .iter()
        .skip(WARMUP_STEPS)
        .filter(|l| l.samples_per_s > 0.0)
        .map(|l| batch as f64 * 1e3 / l.samples_per_s)
        .collect();
    if ms.is_empty() {
        anyhow::bail!("{}: no timed step after the warm-up in its log", out.display());
    }
    Ok(ms.iter().sum::<f64>() / ms.len() as f64)
}

/// Trains the short run and times its decisions on the first test episode's scene.
fn timed(a: &BenchArgs, out: &Path, text_encoder: &Path) -> Result<BaselineBenchReport> {
    let fine_grained = a.method.ends_with("-f");
    let test = episodes(&a.data, "test", &[])?;
    let ep = &test[0];
    let refs = InstructionSource::references(std::slice::from_ref(ep))?;
    let instructions = refs.for_episode(ep, 0, false, "references")?;
    let sim = nrvlm_sim::rollout::LiveEpisode::spawn(&ep.meta.task, ep.meta.variation, ep.meta.seed)?;
    let state = [1.0, 0.3, 0.0, 1.2];
    let (mut obs_ms, mut infer_ms) = (Vec::new(), Vec::new());
    let (report, input) = if a.method.starts_with("ibc") {
        let config = IbcConfig {
            fine_grained,
            ..IbcConfig::default()
        };
        let report =
            crate::models::ibc::train::train_ibc(&options(a, out, text_encoder, config), &|_, _, _| {})?;
        let run = IbcRun::load(out, text_encoder, &Device::Cpu)?;
        let cfg = run.config().clone();
        let texts = run.encode(&ep.meta.description, &instructions)?;
        let mut images = RgbdImages::live(&sim.scene, &cfg.cameras, cfg.image_size)?;
        for _ in 0..a.repeats.min(10) {
            let t = Instant::now();
            images = RgbdImages::live(&sim.scene, &cfg.cameras, cfg.image_size)?;
            obs_ms.push(ms_since(t));
        }
        run.decide(&texts, &images, state, 0)?;
        for _ in 0..a.repeats {
            let t = Instant::now();
            run.decide(&texts, &images, state, 0)?;
            infer_ms.push(ms_since(t));
        }
        let input = format!(
            "{} cameras at {}x{}",
            cfg.cameras.len(),
            cfg.image_size,
            cfg.image_size
        );
        (report, input)
    } else {
        let config = PerActConfig {
            fine_grained,
            ..PerActConfig::default()
        };
        let report = crate::models::peract::train::train_peract(
            &options(a, out, text_encoder, config),
            &|_, _, _| {},
        )?;
        let run = PerActRun::load(out, text_encoder, &Device::Cpu)?;
        let cfg = run.config().clone();
        let texts = run.encode(&ep.meta.description, &instructions)?;
        let observe = |i: usize| {
            let seed = cloud_seed(0, "bench", i);
            observe_scene(&sim.scene, true, cfg.points, cfg.min_height, seed)
        };
        let mut obs = observe(0)?;
        for i in 0..a.repeats.min(10) {
            let t = Instant::now();
            obs = observe(i)?;
            obs_ms.push(ms_since(t));
        }
        run.decide(&texts, &obs.cloud, state, 0)?;
        for _ in 0..a.repeats {
            let t = Instant::now();
            run.decide(&texts, &obs.cloud, state, 0)?;
            infer_ms.push(ms_since(t));
        }
        let input = format!("{}^3 voxels from {} points", cfg.grid, cfg.points);
        (report, input)
    };
    let ms_per_step = steady_ms_per_step(out, a.batch)?;
    Ok(BaselineBenchReport {
        method: a.method.clone(),
        threads: rayon::current_num_threads(),
        input,
        trainable_parameters: report.trainable_parameters,
        batch: a.batch,
        train_steps: a.train_steps as u64,
        train_samples_per_s: a.batch as f64 * 1e3 / ms_per_step,
        train_ms_per_step: ms_per_step,
        train_phases_ms: report.phases_ms.clone().unwrap_or_default(),
        inference_ms_per_step: median(infer_ms),
        observation_ms_per_step: median(obs_ms),
        peak_rss_mb: peak_rss_mb(),
    })
}
