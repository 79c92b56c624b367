//! Property-test strategies shared by every crate's reader tests (feature `testing`):
//! JSON values of any type, and mutations of a valid document (a value replaced by one
//! of another type, or a key removed), so readers see both random bytes and nearly
//! valid files.

use proptest::prelude::*;
use serde_json::Value;

/// A small JSON value of any type, numbers from the edges included.
pub fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        prop_oneof![Just(0u64), Just(1), Just(2), Just(u64::MAX), 0u64..64].prop_map(Value::from),
        any::<f64>().prop_map(|f| serde_json::json!(f)),
        ".{0,12}".prop_map(Value::from),
    ];
    leaf.prop_recursive(2, 8, 3, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..3).prop_map(Value::from),
            prop::collection::btree_map("[a-z_]{1,8}", inner, 0..3)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// Every JSON pointer in `v` down to `depth` levels (the root excluded).
pub fn pointers(v: &Value, depth: usize) -> Vec<String> {
    let mut out = Vec::new();
    fn walk(v: &Value, at: String, depth: usize, out: &mut Vec<String>) {
        if depth == 0 {
            return;
        }
        let children: Vec<(String, &Value)> = match v {
            Value::Object(m) => m.iter().map(|(k, c)| (format!("{at}/{k}"), c)).collect(),
            Value::Array(a) => a
                .iter()
                .take(3)
                .enumerate()
                .map(|(i, c)| (format!("{at}/{i}"), c))
                .collect(),
            _ => Vec::new(),
        };
        for (p, c) in children {
            out.push(p.clone());
            walk(c, p, depth - 1, out);
        }
    }
    walk(v, String::new(), depth, &mut out);
    out
}

/// `valid` with up to three of its values (down to `depth` levels) replaced by values
/// of any type or removed.
pub fn mutated(valid: Value, depth: usize) -> impl Strategy<Value = Value> {
    let places = pointers(&valid, depth);
    let n = places.len().max(1);
    prop::collection::vec((0..n, json_value(), any::<bool>()), 1..4).prop_map(move |edits| {
        let mut v = valid.clone();
        for (i, replacement, remove) in edits {
            let Some(p) = places.get(i) else { continue };
            let (parent, key) = p.rsplit_once('/').expect("pointers start with /");
            match v.pointer_mut(if parent.is_empty() { "" } else { parent }) {
                Some(Value::Object(m)) if remove => {
                    m.remove(key);
                }
                Some(Value::Object(m)) => {
                    m.insert(key.to_string(), replacement);
                }
                Some(Value::Array(a)) => {
                    if let Ok(k) = key.parse::<usize>() {
                        if k < a.len() {
                            a[k] = replacement;
                        }
                    }
                }
                _ => {}
            }
        }
        v
    })
}
