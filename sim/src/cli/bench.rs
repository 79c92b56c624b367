//! `nrvlm-sim bench`: the simulator's speed on this machine, single thread unless said.

use std::time::Instant;

use anyhow::Result;
use serde_json::json;

use super::{Format, FormatArgs};
use crate::camera::Camera;
use crate::motion::Executor;
use crate::panda;
use crate::record::{record_demo, Destination, RecordMode, RecordPhases};
use crate::render::{self, Appearance, Light, RenderPhases, RenderedFrame, Renderer};
use crate::rollout::{run_expert, LiveEpisode};
use crate::scene::Scene;
use crate::tasks;
use nrvlm_core::time::ms_since;
use rapier3d::prelude::PhysicsWorld;

fn single_thread<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool")
        .install(f)
}

pub fn bench(a: &FormatArgs) -> Result<String> {
    // Physics: the open_drawer scene (arm, table, cabinet) with the arm moving.
    let mut episode = LiveEpisode::spawn("open_drawer", 1, 0)?;
    let steps = 20_000;
    let physics_per_s = single_thread(|| {
        let scene = &mut episode.scene;
        let t = Instant::now();
        for i in 0..steps {
            let mut q = panda::home();
            q[0] = 0.3 * (i as f64 * 0.01).sin();
            scene.robot.command(&mut scene.world, &q, panda::FINGER_TRAVEL);
            scene.world.step();
        }
        steps as f64 / t.elapsed().as_secs_f64()
    });
    let colliders = episode.scene.world.colliders.len();

    // Rendering: the four cameras of a spawned scene, best of several frames (and the
    // passes of that frame); then the same frame through rapier's query pipeline (the
    // renderer before its bins), in the same run, so the speed-up does not depend on how
    // busy the machine is.
    let scene = &episode.scene;
    let (render_one, render_phases) = single_thread(|| best_frame(scene, render::render_timed));
    let (render_all, _) = best_frame(scene, render::render_timed);
    let (render_pipeline, _) = single_thread(|| best_frame(scene, render::render_through_pipeline));

    // Rendering an episode: the four cameras every other tick of an expert demo, through
    // one Renderer (a resting camera redraws only what changed), one thread.
    let (episode_frame_ms, episode_frames, episode_phases) =
        single_thread(|| -> Result<(f64, usize, RenderPhases)> {
            let mut live = LiveEpisode::spawn("open_drawer", 1, 0)?;
            let mut renderer = Renderer::new();
            let mut phases = RenderPhases::default();
            let (mut frames, mut tick, mut ms) = (0usize, 0usize, 0.0);
            crate::rollout::execute_expert(&mut live, &Executor::default(), &mut |scene, _| {
                if tick.is_multiple_of(crate::record::VIDEO_EVERY) {
                    let t = Instant::now();
                    for cam in scene.cameras() {
                        std::hint::black_box(scene.render_with(&mut renderer, &cam, &mut phases));
                    }
                    ms += ms_since(t);
                    frames += 1;
                }
                tick += 1;
            });
            Ok((ms / frames.max(1) as f64, frames, phases))
        })?;

    // Expert episodes without images, one per task and variation 0, single thread.
    let (episodes, elapsed, physics_steps) = single_thread(|| {
        let t = Instant::now();
        let mut n = 0;
        let mut ticks = 0;
        for task in tasks::ALL {
            let (_, _, out) = run_expert(task.name(), 0, 0).expect("registry tasks spawn");
            ticks += out.frames.len();
            n += 1;
        }
        (
            n,
            t.elapsed().as_secs_f64(),
            ticks * Executor::default().steps_per_tick,
        )
    });

    // Expert episodes as the dataset records them (default recording), one per task,
    // single thread, into a scratch folder.
    let scratch = std::env::temp_dir().join(format!(".nrvlm-sim-bench.{}", nrvlm_core::fs::temp_tag()));
    let recorded = single_thread(|| -> Result<(usize, f64, RecordPhases)> {
        let dest = Destination {
            root: scratch.clone(),
            split: "bench".to_string(),
            index: 0,
        };
        let mut phases = RecordPhases::default();
        let t = Instant::now();
        for task in tasks::ALL {
            let rec = record_demo(task.name(), 0, 0, RecordMode::Keyframes, &dest)?;
            phases.add(&rec.phases);
        }
        Ok((tasks::ALL.len(), t.elapsed().as_secs_f64(), phases))
    });
    let _ = std::fs::remove_dir_all(&scratch);
    let (recorded_n, recorded_s, record_phases) = recorded?;
    let recorded_per_s = recorded_n as f64 / recorded_s;

    let threads = rayon::current_num_threads();
    let render_phase_rows = render_phase_table(&render_phases);
    let episode_phase_rows: Vec<(&str, f64)> = render_phase_table(&episode_phases)
        .into_iter()
        .map(|(name, ms)| (name, ms / episode_frames.max(1) as f64))
        .collect();
    let record_rows = record_phase_table(&record_phases, recorded_n);
    let report = json!({
        "physics_steps_per_s": physics_per_s,
        "physics_colliders": colliders,
        "render_ms_per_frame": render_one,
        "render_ms_per_frame_all_threads": render_all,
        "render_ms_per_frame_query_pipeline": render_pipeline,
        "threads": threads,
        "episodes_per_s": episodes as f64 / elapsed,
        "episode_physics_steps_per_s": physics_steps as f64 / elapsed,
        "image_size": crate::scene::IMAGE_SIZE,
        "cameras": 4,
        "render_phases_ms": phases_json(&render_phase_rows),
        "episode_render_ms_per_frame": episode_frame_ms,
        "episode_render_frames": episode_frames,
        "episode_reused_pixel_share": episode_phases.reused_pixels as f64 / episode_phases.pixels.max(1) as f64,
        "episode_render_phases_ms_per_frame": phases_json(&episode_phase_rows),
        "recorded_episodes_per_s": recorded_per_s,
        "recorded_episodes": recorded_n,
        "record_phases_ms_per_episode": phases_json(&record_rows),
    });
    Ok(match a.format {
        Format::Json => serde_json::to_string(&report)? + "\n",
        Format::Text => {
            let rows = vec![
                vec![
                    "physics (arm + cabinet, 1 thread)".to_string(),
                    format!("{physics_per_s:.0} steps/s"),
                    "target >= 3600".to_string(),
                ],
                vec![
                    "4-camera 128x128 RGB-D+mask frame, cold (1 thread)".to_string(),
                    format!("{render_one:.1} ms"),
                    String::new(),
                ],
                vec![
                    "  the same through rapier's query pipeline (1 thread)".to_string(),
                    format!("{render_pipeline:.1} ms"),
                    format!("{:.2}x the time", render_pipeline / render_one),
                ],
                vec![
                    format!("4-camera frame ({threads} threads)"),
                    format!("{render_all:.1} ms"),
                    String::new(),
                ],
                vec![
                    format!("4-camera frame in an episode, mean of {episode_frames} (1 thread)"),
                    format!("{episode_frame_ms:.1} ms"),
                    "target <= 12".to_string(),
                ],
                vec![
                    "  pixels kept from the last frame".to_string(),
                    format!(
                        "{:.0}%",
                        100.0 * episode_phases.reused_pixels as f64 / episode_phases.pixels.max(1) as f64
                    ),
                    String::new(),
                ],
                vec![
                    "expert episodes, no images (1 thread)".to_string(),
                    format!("{:.2} episodes/s", episodes as f64 / elapsed),
                    String::new(),
                ],
                vec![
                    "expert episodes, default recording (1 thread)".to_string(),
                    format!("{recorded_per_s:.2} episodes/s"),
                    "target >= 3".to_string(),
                ],
            ];
            let phase_rows = |rows: &[(&str, f64)], total: f64| -> Vec<Vec<String>> {
                rows.iter()
                    .map(|(name, ms)| {
                        vec![
                            name.to_string(),
                            format!("{ms:.2}"),
                            format!("{:.0}%", 100.0 * ms / total.max(1e-9)),
                        ]
                    })
                    .collect()
            };
            let render_total: f64 = render_phase_rows.iter().map(|r| r.1).sum();
            let record_total: f64 = record_rows.iter().map(|r| r.1).sum();
            let episode_total: f64 = episode_phase_rows.iter().map(|r| r.1).sum();
            format!(
                "{}\nrendering one 4-camera frame cold, by pass (1 thread, the best frame of 10)\n{}\n\
                 rendering a 4-camera frame in an episode, by pass (1 thread, mean of {episode_frames})\n{}\n\
                 recording an expert episode, by phase (1 thread, mean of {recorded_n} episodes, one per task)\n{}",
                super::render_table(&["measure", "value", "acceptance"], &rows),
                super::render_table(&["pass", "ms", "share"], &phase_rows(&render_phase_rows, render_total)),
                super::render_table(&["pass", "ms", "share"], &phase_rows(&episode_phase_rows, episode_total)),
                super::render_table(&["phase", "ms / episode", "share"], &phase_rows(&record_rows, record_total)),
            )
        }
    })
}

/// A renderer's signature: [`render::render_timed`], [`render::render_through_pipeline`].
type RenderFn = fn(&PhysicsWorld, &Camera, &Appearance, &Light, &mut RenderPhases) -> RenderedFrame;

/// The fastest of 10 renders of `scene`'s four cameras (ms) and that frame's passes.
fn best_frame(scene: &Scene, render: RenderFn) -> (f64, RenderPhases) {
    let mut best = (f64::INFINITY, RenderPhases::default());
    for _ in 0..10 {
        let mut phases = RenderPhases::default();
        let t = Instant::now();
        for cam in scene.cameras() {
            std::hint::black_box(render(
                &scene.world,
                &cam,
                &scene.appearance,
                &scene.light,
                &mut phases,
            ));
        }
        let ms = ms_since(t);
        if ms < best.0 {
            best = (ms, phases);
        }
    }
    best
}

fn render_phase_table(p: &RenderPhases) -> Vec<(&'static str, f64)> {
    vec![
        ("binning colliders", p.binning_ms),
        ("primary rays", p.primary_ms),
        ("shadow rays", p.shadows_ms),
        ("shading, texture, depth", p.shading_ms),
        ("supersampling edges", p.supersampling_ms),
        ("finding changed colliders", p.changes_ms),
    ]
}

/// Per episode.
fn record_phase_table(p: &RecordPhases, episodes: usize) -> Vec<(&'static str, f64)> {
    let n = episodes.max(1) as f64;
    let r = &p.render;
    [
        ("expert run (physics, control)", p.keyframe_pass_ms),
        ("copying the scene at each frame", p.snapshot_ms),
        ("render: binning colliders", r.binning_ms),
        ("render: primary rays", r.primary_ms),
        ("render: shadow rays", r.shadows_ms),
        ("render: shading, texture, depth", r.shading_ms),
        ("render: supersampling edges", r.supersampling_ms),
        ("render: finding changed colliders", r.changes_ms),
        ("PNG encoding", p.write.encode_ms),
        ("writing files", p.write.write_ms),
    ]
    .into_iter()
    .map(|(name, ms)| (name, ms / n))
    .collect()
}

fn phases_json(rows: &[(&str, f64)]) -> serde_json::Value {
    serde_json::Value::Object(
        rows.iter()
            .map(|(name, ms)| (json_key(name), json!(ms)))
            .collect(),
    )
}

/// "render: shading, texture, depth" -> "render_shading_texture_depth".
fn json_key(name: &str) -> String {
    name.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
        .collect::<Vec<_>>()
        .join("_")
        .to_lowercase()
}
