//! `nrvlm-policy bench --method ibc|ibc-f`: the I-BC baseline's figures at its default
//! configuration (four 128 x 128 RGB-D cameras): training samples per second end to end
//! (a short run from scratch on the first train episodes of each task, as `train` runs
//! it), inference latency per step and the cameras' rendering apart, peak memory.

use std::time::Instant;

use anyhow::Result;
use candle_core::Device;
use serde::Serialize;

use super::bench::{peak_rss_mb, BenchArgs};
use crate::data::{episodes, InstructionSource};
use crate::ibc::IbcConfig;
use crate::ibc_run::IbcRun;
use crate::ibc_train::{train_ibc, IbcTrainOptions};
use crate::images::RgbdImages;
use crate::train::to_json;

#[derive(Debug, Serialize)]
pub struct IbcBenchReport {
    pub method: String,
    pub threads: usize,
    pub image_size: usize,
    pub cameras: usize,
    pub trainable_parameters: usize,
    pub batch: usize,
    pub train_steps: u64,
    pub train_samples_per_s: f64,
    pub train_ms_per_step: f64,
    /// Median over the repeats.
    pub inference_ms_per_step: f64,
    pub observation_ms_per_step: f64,
    pub peak_rss_mb: Option<f64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

pub fn run(a: &BenchArgs, fine_grained: bool) -> Result<String> {
    let text_encoder = nrvlm_nn::text::locate(a.text_encoder.as_deref())?;
    // A scratch run folder, removed afterwards (the figures are what is kept).
    let out = std::env::temp_dir().join(format!("nrvlm-bench-ibc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let opts = IbcTrainOptions {
        data: a.data.clone(),
        out: out.clone(),
        config: IbcConfig {
            fine_grained,
            ..IbcConfig::default()
        },
        steps: a.train_steps as u64,
        batch: a.batch,
        seed: 0,
        learning_rate: 1e-3,
        warmup: 1,
        text_encoder: text_encoder.clone(),
        tasks: Vec::new(),
        checkpoint_every: u64::MAX,
        log_every: u64::MAX,
        stop_after: None,
        val_every: u64::MAX,
        val_episodes_per_task: 1,
        device: Device::Cpu,
        dtype: candle_core::DType::F32,
        episodes_per_task: Some(a.episodes_per_task),
    };
    let trained = train_ibc(&opts, &|_, _, _| {});
    let result = trained.and_then(|report| {
        let run = IbcRun::load(&out, &text_encoder, &Device::Cpu)?;
        Ok((report, run))
    });
    let (report, run) = match result {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&out);
            return Err(e.into());
        }
    };
    let cfg = run.config().clone();
    let test = episodes(&a.data, "test", &[])?;
    let ep = &test[0];
    let refs = InstructionSource::references(std::slice::from_ref(ep))?;
    let texts = run.encode(
        &ep.meta.description,
        &refs.for_episode(ep, 0, false, "references")?,
    )?;
    let sim = nrvlm_sim::rollout::LiveEpisode::spawn(&ep.meta.task, ep.meta.variation, ep.meta.seed)?;
    let mut obs_ms = Vec::new();
    let mut images = RgbdImages::live(&sim.scene, &cfg.cameras, cfg.image_size)?;
    for _ in 0..a.repeats.min(10) {
        let t = Instant::now();
        images = RgbdImages::live(&sim.scene, &cfg.cameras, cfg.image_size)?;
        obs_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let state = [1.0, 0.3, 0.0, 1.2];
    run.decide(&texts, &images, state, 0)?;
    let mut infer_ms = Vec::new();
    for _ in 0..a.repeats {
        let t = Instant::now();
        run.decide(&texts, &images, state, 0)?;
        infer_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let _ = std::fs::remove_dir_all(&out);
    let bench = IbcBenchReport {
        method: report.method.clone(),
        threads: rayon::current_num_threads(),
        image_size: cfg.image_size,
        cameras: cfg.cameras.len(),
        trainable_parameters: report.trainable_parameters,
        batch: a.batch,
        train_steps: report.steps,
        train_samples_per_s: report.samples_per_s,
        train_ms_per_step: report.train_seconds * 1e3 / report.steps.max(1) as f64,
        inference_ms_per_step: median(infer_ms),
        observation_ms_per_step: median(obs_ms),
        peak_rss_mb: peak_rss_mb(),
    };
    Ok(match a.format {
        super::Format::Json => String::from_utf8(to_json(&bench)?)?,
        _ => {
            let rows = [
                ("training samples/s", format!("{:.1}", bench.train_samples_per_s)),
                ("training ms/step", format!("{:.0}", bench.train_ms_per_step)),
                ("inference ms/step", format!("{:.1}", bench.inference_ms_per_step)),
                (
                    "rendering the cameras ms/step",
                    format!("{:.1}", bench.observation_ms_per_step),
                ),
                (
                    "peak memory MB",
                    bench.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
                ),
            ];
            let mut s = format!(
                "{} ({} parameters, {} cameras at {}x{}, batch {}, {} threads)\n",
                bench.method,
                bench.trainable_parameters,
                bench.cameras,
                bench.image_size,
                bench.image_size,
                bench.batch,
                bench.threads
            );
            for (k, v) in rows {
                s.push_str(&format!("{k:<32}{v:>10}\n"));
            }
            s
        }
    })
}
