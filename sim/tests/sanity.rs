//! Random episodes with jittered expert actions stay physical: finite, inside the
//! scene, and without interpenetration beyond 3 cm (`nrvlm-sim sanity` runs 1,000).

use nrvlm_sim::sanity::random_episode;

#[test]
fn random_perturbed_episodes_stay_finite_in_the_scene_and_apart() {
    for i in 0..40 {
        let r = random_episode(i, 7);
        assert!(
            r.problem.is_none(),
            "episode {i} ({} v{}): {:?}",
            r.task,
            r.variation,
            r.problem
        );
        assert!(
            r.deepest_penetration < 0.03,
            "episode {i} ({} v{} seed {}): {:.4} m between {}",
            r.task,
            r.variation,
            r.seed,
            r.deepest_penetration,
            r.deepest_pair
        );
    }
}

#[test]
fn random_episodes_follow_from_the_seed() {
    assert_eq!(random_episode(3, 1), random_episode(3, 1));
}
