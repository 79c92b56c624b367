//! `nrvlm-sim bench`: the simulator's speed on this machine, single thread unless said.

use std::time::Instant;

use anyhow::Result;
use serde_json::json;

use super::{Format, FormatArgs};
use crate::motion::Executor;
use crate::panda;
use crate::rollout::{run_expert, LiveEpisode};
use crate::tasks;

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

    // Rendering: the four cameras of a spawned scene, best of several frames.
    let frame_ms = |threads_one: bool| {
        let scene = &episode.scene;
        let go = || {
            let mut best = f64::INFINITY;
            for _ in 0..10 {
                let t = Instant::now();
                for cam in scene.cameras() {
                    std::hint::black_box(scene.render(&cam));
                }
                best = best.min(t.elapsed().as_secs_f64() * 1e3);
            }
            best
        };
        if threads_one {
            single_thread(go)
        } else {
            go()
        }
    };
    let render_one = frame_ms(true);
    let render_all = frame_ms(false);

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
    let threads = rayon::current_num_threads();
    let report = json!({
        "physics_steps_per_s": physics_per_s,
        "physics_colliders": colliders,
        "render_ms_per_frame": render_one,
        "render_ms_per_frame_all_threads": render_all,
        "threads": threads,
        "episodes_per_s": episodes as f64 / elapsed,
        "episode_physics_steps_per_s": physics_steps as f64 / elapsed,
        "image_size": crate::scene::IMAGE_SIZE,
        "cameras": 4,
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
                    "4-camera 128x128 RGB-D+mask frame (1 thread)".to_string(),
                    format!("{render_one:.1} ms"),
                    "target <= 40".to_string(),
                ],
                vec![
                    format!("4-camera frame ({threads} threads)"),
                    format!("{render_all:.1} ms"),
                    String::new(),
                ],
                vec![
                    "expert episodes, no images (1 thread)".to_string(),
                    format!("{:.2} episodes/s", episodes as f64 / elapsed),
                    String::new(),
                ],
            ];
            super::render_table(&["measure", "value", "acceptance"], &rows)
        }
    })
}
