//! Every task and variation: the expert solves a few seeds, with success read from the
//! physics (the full 50-seed figures come from `nrvlm-sim check`), and the task
//! interface is consistent.

use nrvlm_sim::rollout::{run_expert, LiveEpisode, SpawnError};
use nrvlm_sim::task::TaskGroup;
use nrvlm_sim::tasks::{self, ALL};

#[test]
fn the_expert_solves_every_task_and_variation() {
    let mut failures = Vec::new();
    for task in ALL {
        for v in 0..task.variations() {
            for seed in [v as u64, 100 + v as u64] {
                let (_, _, out) = run_expert(task.name(), v, seed).unwrap();
                if !out.success {
                    failures.push(format!("{} v{v} seed {seed}: {:?}", task.name(), out.failure));
                }
            }
        }
    }
    // 2 * 82 episodes at >= 95% measured each (`nrvlm-sim check`): allow a few misses.
    assert!(failures.len() <= 4, "expert failures: {failures:#?}");
}

#[test]
fn the_registry_lists_the_fifteen_tasks_with_82_variations() {
    let train = [
        "close_box",
        "close_door",
        "open_drawer",
        "push_button",
        "slide_cabinet_open",
        "turn_tap",
        "take_umbrella_out_of_umbrella_stand",
        "open_wine_bottle",
    ];
    let novel = [
        "close_drawer",
        "close_laptop_lid",
        "close_microwave",
        "lamp_on",
        "open_door",
        "open_grill",
        "take_item_out_of_drawer",
    ];
    let names = tasks::names();
    assert_eq!(names.len(), 15);
    for (name, split) in train
        .iter()
        .map(|n| (n, TaskGroup::Train))
        .chain(novel.iter().map(|n| (n, TaskGroup::Novel)))
    {
        let t = tasks::by_name(name).unwrap_or_else(|| panic!("{name} is not registered"));
        assert_eq!(t.group(), split, "{name}");
    }
    let variations = |split| {
        ALL.iter()
            .filter(|t| t.group() == split)
            .map(|t| t.variations())
            .sum::<usize>()
    };
    assert_eq!(variations(TaskGroup::Train), 46);
    assert_eq!(variations(TaskGroup::Novel), 36);
    for task in ALL {
        for v in 0..task.variations() {
            let d = task.descriptions(v);
            assert!(
                d.len() >= 3 && d.iter().all(|s| !s.trim().is_empty()),
                "{} v{v}",
                task.name()
            );
        }
        // Variations are told apart by their descriptions.
        let all: std::collections::BTreeSet<Vec<String>> =
            (0..task.variations()).map(|v| task.descriptions(v)).collect();
        assert_eq!(
            all.len(),
            task.variations(),
            "{} has variations with the same descriptions",
            task.name()
        );
    }
}

#[test]
fn expert_waypoints_carry_semantics_and_doing_nothing_solves_nothing() {
    for task in ALL {
        for v in [0, task.variations() - 1] {
            let mut ep = LiveEpisode::spawn(task.name(), v, 5).unwrap();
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
        LiveEpisode::spawn("open_door_please", 0, 0).err(),
        Some(SpawnError::UnknownTask { .. })
    ));
    let err = LiveEpisode::spawn("open_drawer", 9, 0).err().unwrap();
    assert!(matches!(err, SpawnError::UnknownVariation { count: 9, .. }));
    assert!(err.to_string().contains("open_drawer") && err.to_string().contains('9'));
}

#[test]
fn the_same_seed_spawns_the_same_scene_and_another_seed_does_not() {
    let pose = |seed| {
        let ep = LiveEpisode::spawn("open_drawer", 1, seed).unwrap();
        let w = &ep.expert()[1];
        w.action.pose.translation.vector
    };
    assert_eq!(pose(7), pose(7));
    assert_ne!(pose(7), pose(8));
}
