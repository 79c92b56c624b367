//! Walks an expert demo one action at a time and prints, after each, the TCP error,
//! the finger openings, the task's progress and what the robot touches:
//! `cargo run --release -p nrvlm-sim --example debug_task -- TASK VARIATION SEED`.
//! The first thing to run when a task's expert fails for some seed.

use nrvlm_sim::motion::{Action, Executor};
use nrvlm_sim::rollout::{execute, Episode};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, task, variation, seed] = args.as_slice() else {
        eprintln!("usage: debug_task TASK VARIATION SEED");
        std::process::exit(2);
    };
    let (variation, seed) = match (variation.parse(), seed.parse()) {
        (Ok(v), Ok(s)) => (v, s),
        _ => {
            eprintln!("VARIATION and SEED are numbers");
            std::process::exit(2);
        }
    };
    let first = match Episode::spawn(task, variation, seed) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let waypoints = first.expert();
    println!("start: {}", first.state.progress(&first.scene));
    for (i, w) in waypoints.iter().enumerate() {
        // Re-run from the start up to this action, so each line is a fresh prefix.
        let mut ep = Episode::spawn(task, variation, seed).expect("spawned once already");
        let actions: Vec<Action> = waypoints[..=i].iter().map(|w| w.action.clone()).collect();
        let out = execute(&mut ep, &actions, &Executor::default(), false, &mut |_, _| {});
        let scene = &ep.scene;
        let tcp = scene.robot.tcp(&scene.world).translation.vector;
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
            .filter(|n| n.contains("robot/") || std::env::var("ALL_CONTACTS").is_ok())
            .collect();
        touching.sort();
        touching.dedup();
        println!(
            "after {i} {}: {} frames, tcp error {:.3} m, fingers {:.3?} | {} | {}",
            w.verb,
            out.frames.len(),
            (tcp - w.action.pose.translation.vector).norm(),
            scene.robot.finger_openings(&scene.world),
            ep.state.progress(scene),
            out.failure.as_deref().unwrap_or("solved")
        );
        println!("    touching: {touching:?}");
    }
}
