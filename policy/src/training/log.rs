//! `train-log.jsonl`, the same line for every model: the step, the loss, the model's own
//! loss terms by name, the speed and learning rate, and on validation steps the
//! validation figures.

use serde::de::{MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A model's loss terms (and batch figures such as NaturalVLM's selection accuracy),
/// named and in the model's order; means over the line's steps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Terms(pub Vec<(String, f64)>);

impl Terms {
    pub fn new(terms: &[(&str, f64)]) -> Terms {
        Terms(terms.iter().map(|(k, v)| ((*k).to_string(), *v)).collect())
    }

    /// The term called `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|(k, _)| k == name).map(|(_, v)| *v)
    }

    /// Term by term sums with `other` (an empty set takes `other`'s names).
    fn add(&self, other: &Terms) -> Terms {
        if self.0.is_empty() {
            return other.clone();
        }
        Terms(
            self.0
                .iter()
                .zip(&other.0)
                .map(|((k, a), (_, b))| (k.clone(), a + b))
                .collect(),
        )
    }

    fn scaled(&self, k: f64) -> Terms {
        Terms(self.0.iter().map(|(n, v)| (n.clone(), v * k)).collect())
    }
}

impl Serialize for Terms {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Terms {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Terms, D::Error> {
        struct InOrder;
        impl<'de> Visitor<'de> for InOrder {
            type Value = Terms;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("loss terms (name: number)")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Terms, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = m.next_entry::<String, f64>()? {
                    out.push((k, v));
                }
                Ok(Terms(out))
            }
        }
        d.deserialize_map(InOrder)
    }
}

/// One line of `train-log.jsonl`: the means over the steps since the last line, and on
/// validation steps the validation figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LogLine {
    pub step: u64,
    pub loss: f64,
    #[serde(flatten)]
    pub terms: Terms,
    pub samples_per_s: f64,
    #[serde(default)]
    pub learning_rate: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val: Option<Validation>,
}

impl LogLine {
    /// A batch's losses (no step, speed or validation yet).
    pub fn losses(loss: f64, terms: Terms) -> LogLine {
        LogLine {
            loss,
            terms,
            ..LogLine::default()
        }
    }

    /// The sum of this line's losses and `other`'s (the other fields default).
    pub fn add(&self, other: &LogLine) -> LogLine {
        LogLine::losses(self.loss + other.loss, self.terms.add(&other.terms))
    }

    /// This line's losses times `k` (the other fields default).
    pub fn scaled(&self, k: f64) -> LogLine {
        LogLine::losses(self.loss * k, self.terms.scaled(k))
    }
}

/// The validation figures logged every `val_every` steps: the val split's first episodes
/// of each training task, texts drawn once, the model as at inference.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Validation {
    pub samples: usize,
    pub loss: f64,
    pub selection_accuracy: f64,
    /// Mean distance (m) of the predicted position from the demo's.
    pub position_error_m: f64,
    /// Mean angle (degrees) between the decoded rotation bins and the demo's rotation.
    pub rotation_error_deg: f64,
    /// NaturalVLM: mean distance (m) of the affordance's best point from the contact target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub affordance_error_m: Option<f64>,
    pub gripper_accuracy: f64,
    pub collision_accuracy: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_keeps_its_terms_in_order_and_reads_back() {
        let line = LogLine {
            step: 4,
            samples_per_s: 2.0,
            ..LogLine::losses(1.5, Terms::new(&[("selection", 0.5), ("affordance", 1.0)]))
        };
        let text = serde_json::to_string(&line).unwrap();
        assert_eq!(
            text,
            r#"{"step":4,"loss":1.5,"selection":0.5,"affordance":1.0,"samples_per_s":2.0,"learning_rate":0.0}"#
        );
        assert_eq!(serde_json::from_str::<LogLine>(&text).unwrap(), line);
        let sum = line.add(&line).scaled(0.5);
        assert_eq!(sum.terms, line.terms);
        assert_eq!(sum.loss, 1.5);
        assert_eq!(LogLine::default().add(&line).terms.get("affordance"), Some(1.0));
    }
}
