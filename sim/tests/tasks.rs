//! Every task and variation: the expert solves a few seeds, with success read from the
//! physics (the full 50-seed figures come from `nrvlm-sim check`), and the task
//! interface is consistent.

use nrvlm_sim::rollout::{run_expert, Episode, SpawnError};
use nrvlm_sim::tasks::{self, ALL};

#[test]
fn the_expert_solves_every_task_and_variation() {
    let mut failures = Vec::new();
    for task in ALL {
        for v in 0..task.variations() {
            // push_button's 18 colour variations share one geometry: two seeds each.
            for seed in [v as u64, 100 + v as u64] {
                let (_, _, out) = run_expert(task.name(), v, seed).unwrap();
                if !out.success {
                    failures.push(format!("{} v{v} seed {seed}: {:?}", task.name(), out.failure));
                }
            }
        }
    }
    // 2 * 27 episodes at >= 96% measured (`nrvlm-sim check`): allow one miss.
    assert!(failures.len() <= 1, "expert failures: {failures:#?}");
}

#[test]
fn the_registry_lists_the_first_five_tasks_with_descriptions() {
    let names = tasks::names();
    assert_eq!(
        names,
        [
            "open_drawer",
            "close_drawer",
            "push_button",
            "close_box",
            "turn_tap"
        ]
    );
    for task in ALL {
        assert!(tasks::by_name(task.name()).is_some());
        for v in 0..task.variations() {
            let d = task.descriptions(v);
            assert!(!d.is_empty() && d.iter().all(|s| !s.trim().is_empty()));
        }
    }
    assert_eq!(tasks::by_name("open_drawer").unwrap().variations(), 3);
    assert_eq!(tasks::by_name("push_button").unwrap().variations(), 18);
    assert_eq!(tasks::by_name("turn_tap").unwrap().variations(), 2);
}

#[test]
fn expert_waypoints_carry_semantics_and_doing_nothing_solves_nothing() {
    for task in ALL {
        for v in [0, task.variations() - 1] {
            let mut ep = Episode::spawn(task.name(), v, 5).unwrap();
            let waypoints = ep.expert();
            assert!(waypoints.len() >= 2, "{}", task.name());
            assert!(waypoints.iter().any(|w| w.contact_point.is_some()));
            for w in &waypoints {
                assert!(!w.verb.is_empty() && !w.object.is_empty() && !w.part.is_empty());
                // Named parts exist in the scene's segmentation labels.
                if w.object != "gripper" {
                    assert!(
                        ep.scene
                            .parts
                            .iter()
                            .any(|p| p.object == w.object && p.part == w.part),
                        "{} names {}/{} which the scene does not label",
                        task.name(),
                        w.object,
                        w.part
                    );
                }
            }
            let idle = nrvlm_sim::rollout::execute(
                &mut ep,
                &[],
                &nrvlm_sim::motion::Executor::default(),
                false,
                &mut |_, _| {},
            );
            assert!(!idle.success, "{} v{v} succeeds without acting", task.name());
        }
    }
}

#[test]
fn unknown_tasks_and_variations_are_errors() {
    assert!(matches!(
        Episode::spawn("open_door_please", 0, 0).err(),
        Some(SpawnError::UnknownTask { .. })
    ));
    let err = Episode::spawn("open_drawer", 3, 0).err().unwrap();
    assert!(matches!(err, SpawnError::UnknownVariation { count: 3, .. }));
    assert!(err.to_string().contains("open_drawer") && err.to_string().contains('3'));
}

#[test]
fn the_same_seed_spawns_the_same_scene_and_another_seed_does_not() {
    let pose = |seed| {
        let ep = Episode::spawn("open_drawer", 1, seed).unwrap();
        let w = &ep.expert()[1];
        w.action.pose.translation.vector
    };
    assert_eq!(pose(7), pose(7));
    assert_ne!(pose(7), pose(8));
}
