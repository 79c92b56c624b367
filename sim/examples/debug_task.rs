//! Runs an expert demo and prints, at the end of each action, the TCP error, the finger
//! openings, the task's progress and what the robot touches:
//! `cargo run --release -p nrvlm-sim --example debug_task -- TASK VARIATION SEED`
//! (set ALL_CONTACTS=1 to list every contact, not only the robot's). The first thing
//! to run when a task's expert fails for some seed.

use nrvlm_sim::motion::Executor;
use nrvlm_sim::rollout::{execute_expert, LiveEpisode};
use nrvlm_sim::scene::Scene;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, task, variation, seed] = args.as_slice() else {
        eprintln!("usage: debug_task TASK VARIATION SEED");
        std::process::exit(2);
    };
    let (Ok(variation), Ok(seed)) = (variation.parse(), seed.parse()) else {
        eprintln!("VARIATION and SEED are numbers");
        std::process::exit(2);
    };
    let mut episode = match LiveEpisode::spawn(task, variation, seed) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    println!("start: {}", episode.state.progress(&episode.scene));
    let all = std::env::var("ALL_CONTACTS").is_ok();
    let mut ticks: Vec<(nalgebra::Vector3<f64>, [f64; 2], Vec<String>)> = Vec::new();
    let mut watch = |scene: &Scene, _: &nrvlm_sim::motion::Frame| {
        let mut touching: Vec<String> = scene
            .world
            .narrow_phase
            .contact_pairs()
            .filter(|p| p.has_any_active_contact())
            .map(|p| {
                format!(
                    "{}~{}",
                    scene.part_name(p.collider1),
                    scene.part_name(p.collider2)
                )
            })
            .filter(|n| all || n.contains("robot/"))
            .collect();
        touching.sort();
        touching.dedup();
        ticks.push((
            scene.robot.tcp(&scene.world).translation.vector,
            scene.robot.finger_openings(&scene.world),
            touching,
        ));
    };
    let (waypoints, outcome) = execute_expert(&mut episode, &Executor::default(), &mut watch);
    for (i, (w, &end)) in waypoints.iter().zip(&outcome.action_ends).enumerate() {
        let (tcp, fingers, touching) = &ticks[end];
        println!(
            "after {i} {} (frame {end}): tcp error {:.3} m, fingers {:.3?}, touching {touching:?}",
            w.verb,
            (tcp - w.action.pose.translation.vector).norm(),
            fingers
        );
    }
    println!(
        "end: {} | {}",
        outcome.progress,
        outcome.failure.as_deref().unwrap_or("solved")
    );
}
