//! Reproducibility signatures in sacrebleu's format.
//!
//! sacrebleu orders the keys `nrefs|bs|ar|seed|<metric fields>|version`; the
//! short form abbreviates each key (`#`, `bs`, `ar`, `rs`, ..., `v`).

use std::fmt;

/// How many references each segment has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefCount {
    /// Every segment has this many references.
    Fixed(usize),
    /// Segments have different numbers of references (`nrefs:var`).
    Variable,
}

impl RefCount {
    /// The count over a corpus given each segment's number of references.
    pub fn from_counts(counts: impl IntoIterator<Item = usize>) -> RefCount {
        let mut seen = None;
        for c in counts {
            match seen {
                None => seen = Some(c),
                Some(s) if s != c => return RefCount::Variable,
                _ => {}
            }
        }
        RefCount::Fixed(seen.unwrap_or(0))
    }
}

impl fmt::Display for RefCount {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RefCount::Fixed(n) => write!(f, "{n}"),
            RefCount::Variable => f.write_str("var"),
        }
    }
}

/// One `key:value` entry with its long and short key.
#[derive(Clone, Debug, PartialEq)]
struct Field {
    long: &'static str,
    short: &'static str,
    value: String,
}

/// A signature that says exactly how a score was computed.
#[derive(Clone, Debug, PartialEq)]
pub struct Signature {
    nrefs: RefCount,
    bootstrap: Option<usize>,
    approximate_randomization: Option<usize>,
    seed: Option<String>,
    fields: Vec<Field>,
    version: String,
}

impl Signature {
    pub fn new(nrefs: RefCount, version: impl Into<String>) -> Self {
        Signature {
            nrefs,
            bootstrap: None,
            approximate_randomization: None,
            seed: None,
            fields: Vec::new(),
            version: version.into(),
        }
    }

    /// Adds a metric-specific field, after the ones already added.
    pub fn with(mut self, long: &'static str, short: &'static str, value: impl fmt::Display) -> Self {
        self.fields.push(Field {
            long,
            short,
            value: value.to_string(),
        });
        self
    }

    /// Marks bootstrap resampling (`bs:N|seed:S`).
    pub fn with_bootstrap(mut self, samples: usize, seed: Option<u64>) -> Self {
        self.bootstrap = Some(samples);
        self.seed = Some(seed_string(seed));
        self
    }

    /// Marks an approximate randomization test (`ar:N|seed:S`).
    pub fn with_approximate_randomization(mut self, trials: usize, seed: Option<u64>) -> Self {
        self.approximate_randomization = Some(trials);
        self.seed = Some(seed_string(seed));
        self
    }

    /// The signature string; `short` gives sacrebleu's abbreviated form.
    pub fn format(&self, short: bool) -> String {
        let mut parts = Vec::with_capacity(self.fields.len() + 5);
        let key = |long: &'static str, s: &'static str| if short { s } else { long };
        parts.push(format!("{}:{}", key("nrefs", "#"), self.nrefs));
        if let Some(n) = self.bootstrap {
            parts.push(format!("bs:{n}"));
        }
        if let Some(n) = self.approximate_randomization {
            parts.push(format!("ar:{n}"));
        }
        if let Some(seed) = &self.seed {
            parts.push(format!("{}:{seed}", key("seed", "rs")));
        }
        for f in &self.fields {
            parts.push(format!("{}:{}", key(f.long, f.short), f.value));
        }
        parts.push(format!("{}:{}", key("version", "v"), self.version));
        parts.join("|")
    }
}

fn seed_string(seed: Option<u64>) -> String {
    seed.map_or_else(|| "none".to_string(), |s| s.to_string())
}

impl fmt::Display for Signature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.format(false))
    }
}

/// `yes`/`no`, as sacrebleu prints booleans.
pub fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_keys_like_sacrebleu() {
        let sig = Signature::new(RefCount::Fixed(1), "2.6.0")
            .with("case", "c", "mixed")
            .with_bootstrap(1000, Some(12345));
        assert_eq!(
            sig.format(false),
            "nrefs:1|bs:1000|seed:12345|case:mixed|version:2.6.0"
        );
        assert_eq!(sig.format(true), "#:1|bs:1000|rs:12345|c:mixed|v:2.6.0");
    }

    #[test]
    fn variable_reference_counts() {
        assert_eq!(RefCount::from_counts([1, 2]), RefCount::Variable);
        assert_eq!(RefCount::from_counts([2, 2]), RefCount::Fixed(2));
    }
}
