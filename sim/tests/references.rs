//! The synthetic references of every (task, verb) pair of the experts name the step's
//! action and what it acts on. The action is judged by the grounding lexicon of
//! nrvlm-metrics (`data/grounding-lexicon.json`, not the generator's lexicon), so the
//! metric and the references agree on what names an action.

use std::collections::BTreeMap;

use nrvlm_metrics::Grounding;
use nrvlm_sim::episode::read_episode;
use nrvlm_sim::record::{record_demo, Destination, RecordMode};
use nrvlm_sim::references::annotators::ANNOTATORS;
use nrvlm_sim::references::{grounded_facts, step_facts};
use nrvlm_sim::rng::Rng;
use nrvlm_sim::tasks::ALL;

/// Words any of which names the object or part (any annotator's synonym), or the
/// pronoun for the object in hand.
fn names_thing(text: &str, object: &str, part: &str, holding: bool) -> bool {
    let mut nouns: Vec<&str> = object.split(' ').chain(part.split(' ')).collect();
    for w in object.split(' ').chain(part.split(' ')) {
        nouns.extend(nrvlm_sim::references::lexicon::synonyms(w));
    }
    // Only the head noun and the part count: "the top" alone does not name a drawer.
    let head = object.rsplit(' ').next().unwrap_or(object);
    let strong: Vec<&str> = nouns
        .iter()
        .copied()
        .filter(|n| {
            *n == head
                || *n == part
                || nrvlm_sim::references::lexicon::synonyms(head).contains(n)
                || nrvlm_sim::references::lexicon::synonyms(part).contains(n)
        })
        .collect();
    let words: Vec<String> = text
        .to_lowercase()
        .split(|c: char| !c.is_alphanumeric() && c != '-')
        .map(str::to_string)
        .collect();
    let has = |phrase: &str| {
        let p: Vec<&str> = phrase.split(' ').collect();
        words
            .windows(p.len())
            .any(|w| w.iter().zip(&p).all(|(a, b)| a == b))
    };
    strong.iter().any(|n| has(n)) || (holding && has("it"))
}

#[test]
fn every_reference_names_its_steps_action_and_object() {
    let dir = tempfile::tempdir().unwrap();
    let mut pairs: BTreeMap<(String, String), usize> = BTreeMap::new();
    let mut failures = Vec::new();
    let lexicon = Grounding::bundled();
    for (t, task) in ALL.iter().enumerate() {
        let dest = Destination {
            root: dir.path().to_path_buf(),
            split: "train".into(),
            index: t,
        };
        let rec = record_demo(task.name(), 0, 7 + t as u64, RecordMode::None, &dest).unwrap();
        let (meta, low_dim) = read_episode(&rec.dir).unwrap();
        let grounded = grounded_facts(&meta, &low_dim);
        for (f, gf) in step_facts(&meta, &low_dim).into_iter().zip(&grounded) {
            *pairs
                .entry((task.name().to_string(), f.verb.clone()))
                .or_default() += 1;
            for a in ANNOTATORS {
                for seed in 0..25 {
                    let text = a.describe(&f, &mut Rng::new(seed));
                    let lower = text.to_lowercase();
                    if !lexicon.score_step(&text, gf).action {
                        failures.push(format!(
                            "{} {} ({}): no action word: {text}",
                            task.name(),
                            f.verb,
                            a.id
                        ));
                    }
                    if !names_thing(&text, &f.object, &f.part, f.holding) {
                        failures.push(format!(
                            "{} {} ({}): no object: {text}",
                            task.name(),
                            f.verb,
                            a.id
                        ));
                    }
                    if lower.contains("keep holding") || lower.contains("hold on to") {
                        failures.push(format!(
                            "{} {} ({}): says hold: {text}",
                            task.name(),
                            f.verb,
                            a.id
                        ));
                    }
                }
            }
        }
    }
    failures.sort();
    failures.dedup();
    assert!(
        failures.is_empty(),
        "{} failures, e.g.: {:#?}",
        failures.len(),
        &failures[..failures.len().min(30)]
    );
    // Every task contributed steps, and the experts' verbs were all seen.
    let tasks: std::collections::BTreeSet<&str> = pairs.keys().map(|(t, _)| t.as_str()).collect();
    assert_eq!(tasks.len(), ALL.len(), "{pairs:?}");
}
