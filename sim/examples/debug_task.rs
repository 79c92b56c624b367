//! Prints the state after each expert action: `--example debug_task -- TASK VAR SEED`.
use nrvlm_sim::motion::{Action, Executor};
use nrvlm_sim::rollout::{execute, Episode};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (task, v, seed) = (&a[1], a[2].parse().unwrap(), a[3].parse().unwrap());
    let mut ep = Episode::spawn(task, v, seed).unwrap();
    let wps = ep.expert();
    println!("start: {}", ep.state.progress(&ep.scene));
    for (i, w) in wps.iter().enumerate() {
        let mut one = Episode::spawn(task, v, seed).unwrap();
        let actions: Vec<Action> = wps[..=i].iter().map(|w| w.action.clone()).collect();
        let out = execute(&mut one, &actions, &Executor::default(), false, &mut |_, _| {});
        let tcp = one.scene.robot.tcp(&one.scene.world).translation.vector;
        let target = w.action.pose.translation.vector;
        println!(
            "after {i} {} -> frames {} tcp err {:.3} fingers {:?} | {} | {:?}",
            w.verb,
            out.frames.len(),
            (tcp - target).norm(),
            one.scene
                .robot
                .finger_openings(&one.scene.world)
                .map(|f| (f * 1000.0).round() / 1000.0),
            one.state.progress(&one.scene),
            out.failure
        );
        let sc = &one.scene;
        let mut touching = Vec::new();
        for pair in sc.world.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let name = |c| {
                let l = sc.appearance.label_of(c) as usize;
                if l == 0 {
                    "?".to_string()
                } else {
                    format!("{}/{}", sc.parts[l - 1].object, sc.parts[l - 1].part)
                }
            };
            let (a, b) = (name(pair.collider1), name(pair.collider2));
            if a.starts_with("robot") || b.starts_with("robot") {
                touching.push(format!("{a}~{b}"));
            }
        }
        touching.sort();
        touching.dedup();
        println!("      contacts: {touching:?}");
    }
    let _ = &mut ep;
}
