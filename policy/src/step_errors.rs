//! `nrvlm-policy table --steps DS`: where rollouts leave the demo. For every task and
//! demo step, over a report's episodes: how many rollouts reached the step (Selection
//! picked its instruction for some action), how far the first such action's position
//! lies from the demo's keyframe action, and whether its gripper state is the demo's.
//! The demo's later keyframes assume the demo's earlier motions, so an error there also
//! carries what earlier actions did differently (a drawer opened less moves its content).

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::error::{PolicyError, Result};
use crate::eval::EpisodeResult;

/// One demo step of one task, over the episodes whose demo has it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct StepError {
    pub task: String,
    pub step: usize,
    pub verb: String,
    /// The part acted on (the object differs by variation: "top drawer", "red cube").
    pub part: String,
    /// Episodes whose demo has this step (with this verb and part).
    pub episodes: usize,
    /// Of those, rollouts with an action Selection made for this step.
    pub reached: usize,
    /// Median distance (m) from the first such action's position to the demo's.
    pub median_position_error: Option<f64>,
    /// Share of those first actions whose gripper state is the demo's.
    pub gripper_agreement: Option<f64>,
}

/// The step errors of `episodes` against their demos in dataset `data`, in task order
/// (the registry's) then step order; `tasks` non-empty keeps those tasks only.
pub fn step_errors(episodes: &[EpisodeResult], data: &Path, tasks: &[String]) -> Result<Vec<StepError>> {
    type Key = (usize, String, usize, String, String);
    let order = |task: &str| {
        nrvlm_sim::tasks::ALL
            .iter()
            .position(|t| t.name() == task)
            .unwrap_or(usize::MAX)
    };
    let mut groups: BTreeMap<Key, (usize, Vec<f64>, usize)> = BTreeMap::new();
    for e in episodes {
        if !tasks.is_empty() && !tasks.contains(&e.task) {
            continue;
        }
        let dir = data.join(&e.episode);
        let (meta, _) = nrvlm_sim::episode::read_episode(&dir).map_err(|err| PolicyError::File {
            path: dir.clone(),
            message: format!("the demo of a reported episode: {err}"),
        })?;
        // A dataset built with another seed has the same episode names over other scenes.
        if meta.seed != e.seed {
            return Err(PolicyError::File {
                path: dir,
                message: format!(
                    "field `seed`: the demo's scene seed is {}, the reported episode's {}: \
                     the report was evaluated on another dataset",
                    meta.seed, e.seed
                ),
            });
        }
        for (k, step) in meta.steps.iter().enumerate() {
            let key = (
                order(&e.task),
                e.task.clone(),
                k,
                step.verb.clone(),
                step.part.clone(),
            );
            let g = groups.entry(key).or_insert((0, Vec::new(), 0));
            g.0 += 1;
            if let Some(a) = e.actions.iter().find(|a| a.selected_step == Some(k)) {
                let demo = step.action.pose.position;
                let d = (0..3)
                    .map(|i| (a.position[i] - demo[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                g.1.push(d);
                g.2 += usize::from(a.gripper_open == step.action.gripper_open);
            }
        }
    }
    Ok(groups
        .into_iter()
        .map(|((_, task, step, verb, part), (n, mut errors, agree))| {
            errors.sort_by(f64::total_cmp);
            let reached = errors.len();
            let median = match reached {
                0 => None,
                r if r % 2 == 1 => Some(errors[r / 2]),
                r => Some(0.5 * (errors[r / 2 - 1] + errors[r / 2])),
            };
            StepError {
                task,
                step,
                verb,
                part,
                episodes: n,
                reached,
                median_position_error: median,
                gripper_agreement: (reached > 0).then(|| agree as f64 / reached as f64),
            }
        })
        .collect())
}

/// The rows of [`step_errors`] for a table.
pub fn step_error_rows(rows: &[StepError]) -> (Vec<String>, Vec<Vec<String>>) {
    let header = [
        "task",
        "step",
        "demo step",
        "episodes",
        "reached",
        "position error (median, cm)",
        "gripper as demo",
    ]
    .map(String::from)
    .to_vec();
    let body = rows
        .iter()
        .map(|r| {
            vec![
                r.task.clone(),
                r.step.to_string(),
                format!("{} {}", r.verb, r.part),
                r.episodes.to_string(),
                r.reached.to_string(),
                r.median_position_error
                    .map_or("-".into(), |d| format!("{:.1}", 100.0 * d)),
                r.gripper_agreement.map_or("-".into(), |g| format!("{:.2}", g)),
            ]
        })
        .collect();
    (header, body)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::ActionLog;

    /// A dataset of one recorded push_button demo and a result that reproduces its
    /// first action, moves 10 cm off on the second and never reaches the rest.
    #[test]
    fn errors_are_measured_against_the_demo_step_the_action_was_selected_for() {
        let dir = tempfile::TempDir::new().unwrap();
        let cfg = nrvlm_sim::dataset::DatasetConfig {
            out: dir.path().to_path_buf(),
            tasks: vec![nrvlm_sim::tasks::by_name("push_button").unwrap()],
            episodes_per_task: 3,
            seed: 0,
            refs_per_step: 1,
            record: nrvlm_sim::record::RecordMode::None,
            splits: vec!["test"],
            shard: None,
            command: "step errors test".into(),
        };
        nrvlm_sim::dataset::build(&cfg, &|| {}).unwrap();
        let recorded = nrvlm_sim::dataset::reader::list_split(dir.path(), "test", &[]).unwrap();
        let (rel, meta) = (recorded[0].id.clone(), recorded[0].meta.clone());
        let rel_dir = rel.clone();
        assert!(meta.steps.len() >= 3, "{} steps", meta.steps.len());
        let log = |k: usize, dx: f64, flip: bool| {
            let a = &meta.steps[k].action;
            let p = a.pose.position;
            ActionLog {
                position: [p[0] + dx, p[1], p[2]],
                quaternion: [1.0, 0.0, 0.0, 0.0],
                gripper_open: a.gripper_open != flip,
                ignore_collisions: a.ignore_collisions,
                selected_step: Some(k),
                contact: None,
            }
        };
        let result = EpisodeResult {
            episode: rel,
            task: "push_button".into(),
            variation: 0,
            seed: meta.seed,
            success: false,
            failure: None,
            actions: vec![log(0, 0.0, false), log(1, 0.1, true), log(1, 0.0, false)],
            selection_steps: 0,
            selection_correct: 0,
            missing_instructions: 0,
        };
        let rows = step_errors(std::slice::from_ref(&result), dir.path(), &[]).unwrap();
        assert_eq!(rows.len(), meta.steps.len());
        assert_eq!((rows[0].reached, rows[0].median_position_error), (1, Some(0.0)));
        assert_eq!(rows[0].gripper_agreement, Some(1.0));
        // The first action selected for step 1 counts, not the later exact one.
        assert!((rows[1].median_position_error.unwrap() - 0.1).abs() < 1e-9);
        assert_eq!(rows[1].gripper_agreement, Some(0.0));
        assert_eq!((rows[2].reached, rows[2].median_position_error), (0, None));
        assert!(rows.iter().all(|r| r.episodes == 1 && r.task == "push_button"));
        assert_eq!(rows[1].verb, meta.steps[1].verb);
        // A task filter that excludes it leaves nothing; a missing demo is an error.
        assert!(
            step_errors(std::slice::from_ref(&result), dir.path(), &["close_box".into()])
                .unwrap()
                .is_empty()
        );
        let err = step_errors(std::slice::from_ref(&result), &dir.path().join("nowhere"), &[]).unwrap_err();
        assert!(
            err.to_string().contains("the demo of a reported episode"),
            "{err}"
        );
        // The same name over another scene (a dataset built with another seed) is an error.
        let elsewhere = EpisodeResult {
            seed: meta.seed ^ 1,
            ..result
        };
        let err = step_errors(&[elsewhere], dir.path(), &[])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("field `seed`") && err.contains("another dataset") && err.contains(&rel_dir),
            "{err}"
        );
    }
}
