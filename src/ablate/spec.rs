//! What an ablation compares: named instruction sources (`NAME=SPEC` on the command
//! line or `[[sources]]` in a config file) and the settings around them. Every check
//! here runs before anything is written.

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nrvlm_policy::controls::Control;
use nrvlm_policy::degrade::Degradation;
use serde::{Deserialize, Serialize};

/// Where a source's instructions come from.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    /// Any instruction JSONL.
    File(PathBuf),
    /// The dataset's references: every annotator (one per episode and step, as the
    /// policy is fed them), or one annotator's over every step.
    References(Option<String>),
    Template,
    Retrieval,
    /// The nrvlm captioner in a folder.
    Captioner(PathBuf),
    /// A VLM backend of `nrvlm-gen caption` with its `--model`.
    Vlm {
        backend: String,
        model: String,
    },
    /// A control of `nrvlm-policy perturb`: changes what the policy is fed without
    /// generating anything.
    Control(Control),
    Degrade {
        kind: Degradation,
        level: f64,
    },
}

const SPEC_FORMS: &str = "file:PATH, references, references:ANNOTATOR, template, retrieval, captioner:DIR, \
                          vlm:BACKEND:MODEL, control:shuffle|wrong-variation|wrong-task|empty|spoken|spoken-named, \
                          degrade:word-dropout|noun-swap|verb-swap|order-swap|paraphrase:LEVEL";

impl SourceSpec {
    /// Parses a SPEC; relative paths are taken from `base`.
    pub fn parse(text: &str, base: &Path) -> Result<SourceSpec> {
        let (kind, rest) = match text.split_once(':') {
            Some((k, r)) => (k, Some(r)),
            None => (text, None),
        };
        let path = |r: &str| -> Result<PathBuf> {
            if r.is_empty() {
                bail!("'{text}' names no path");
            }
            Ok(nrvlm_core::fs::normalize_lexically(&base.join(r)))
        };
        Ok(match (kind, rest) {
            ("file", Some(r)) => SourceSpec::File(path(r)?),
            ("references", None) => SourceSpec::References(None),
            ("references", Some(a)) if !a.is_empty() => SourceSpec::References(Some(a.to_string())),
            ("template", None) => SourceSpec::Template,
            ("retrieval", None) => SourceSpec::Retrieval,
            ("captioner", Some(r)) => SourceSpec::Captioner(path(r)?),
            ("vlm", Some(r)) => match r.split_once(':') {
                Some((b, m)) if !b.is_empty() && !m.is_empty() => {
                    if !nrvlm_gen::backend::BACKENDS.contains(&b) {
                        bail!(
                            "'{text}': unknown backend '{b}' (known: {})",
                            nrvlm_gen::backend::BACKENDS.join(", ")
                        );
                    }
                    // A local folder is relative to the base like every path; a hub id is not.
                    let model = if m.starts_with("hub:") || Path::new(m).is_absolute() {
                        m.to_string()
                    } else {
                        nrvlm_core::fs::normalize_lexically(&base.join(m))
                            .display()
                            .to_string()
                    };
                    SourceSpec::Vlm {
                        backend: b.to_string(),
                        model,
                    }
                }
                _ => bail!("'{text}': expected vlm:BACKEND:MODEL"),
            },
            ("control", Some(c)) => {
                SourceSpec::Control(Control::parse(c).map_err(|e| anyhow::anyhow!("'{text}': {e}"))?)
            }
            ("degrade", Some(r)) => {
                let Some((k, level)) = r.rsplit_once(':') else {
                    bail!("'{text}': expected degrade:KIND:LEVEL");
                };
                let kind = Degradation::parse(k).map_err(|e| anyhow::anyhow!("'{text}': {e}"))?;
                let level: f64 = level
                    .parse()
                    .map_err(|_| anyhow::anyhow!("'{text}': level '{level}' is not a number"))?;
                if !(0.0..=1.0).contains(&level) {
                    bail!("'{text}': degradation level {level} is outside [0, 1]");
                }
                SourceSpec::Degrade { kind, level }
            }
            _ => bail!("unknown source spec '{text}' (forms: {SPEC_FORMS})"),
        })
    }
}

impl fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceSpec::File(p) => write!(f, "file:{}", nrvlm_core::fs::portable_path(p)),
            SourceSpec::References(None) => write!(f, "references"),
            SourceSpec::References(Some(a)) => write!(f, "references:{a}"),
            SourceSpec::Template => write!(f, "template"),
            SourceSpec::Retrieval => write!(f, "retrieval"),
            SourceSpec::Captioner(p) => write!(f, "captioner:{}", nrvlm_core::fs::portable_path(p)),
            SourceSpec::Vlm { backend, model } => {
                let model = if model.starts_with("hub:") {
                    model.clone()
                } else {
                    nrvlm_core::fs::portable_path(Path::new(model))
                };
                write!(f, "vlm:{backend}:{model}")
            }
            SourceSpec::Control(k) => write!(f, "control:{}", k.name()),
            SourceSpec::Degrade { kind, level } => write!(f, "degrade:{}:{level}", kind.name()),
        }
    }
}

/// A named source.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    pub name: String,
    pub spec: SourceSpec,
}

/// Checks a source name: it names files, so letters, digits, `.`, `_`, `-`.
fn check_name(name: &str, what: &str) -> Result<()> {
    let ok = !name.is_empty()
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if !ok {
        bail!("{what}: source name '{name}' must be letters, digits, '.', '_' or '-' (it names files)");
    }
    Ok(())
}

/// `NAME=SPEC` from the command line (paths relative to the working directory).
pub fn parse_flag(text: &str) -> Result<Source> {
    let Some((name, spec)) = text.split_once('=') else {
        bail!("--source '{text}': expected NAME=SPEC (forms: {SPEC_FORMS})");
    };
    check_name(name, &format!("--source '{text}'"))?;
    let spec = SourceSpec::parse(spec, Path::new("")).with_context(|| format!("--source {name}"))?;
    Ok(Source {
        name: name.to_string(),
        spec,
    })
}

/// The config file (TOML or JSON, by extension), format `nrvlm-ablation-config/1`.
/// Every field is optional; command-line flags win, and `--source` flags add to
/// `sources`. Paths are relative to the file's folder.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    pub format: Option<String>,
    pub data: Option<PathBuf>,
    pub run: Option<PathBuf>,
    pub split: Option<String>,
    pub episodes_per_task: Option<usize>,
    pub seed: Option<u64>,
    pub protocol: Option<String>,
    pub max_steps: Option<usize>,
    pub confidence_n: Option<usize>,
    #[serde(default)]
    pub sources: Vec<ConfigSource>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigSource {
    pub name: String,
    pub spec: String,
}

pub const CONFIG_FORMAT: &str = "nrvlm-ablation-config/1";

/// Reads a config file; paths in it are made relative to its folder.
pub fn read_config(path: &Path) -> Result<(ConfigFile, Vec<Source>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut cfg: ConfigFile = match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!(
                "{}: {}",
                path.display(),
                e.to_string().lines().collect::<Vec<_>>().join(" ")
            )
        })?,
        Some("json") => serde_json::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: line {}: {e}", path.display(), e.line()))?,
        _ => bail!("{}: a config file is .toml or .json", path.display()),
    };
    if let Some(f) = &cfg.format {
        if f != CONFIG_FORMAT {
            bail!("{}: format '{f}' is not {CONFIG_FORMAT}", path.display());
        }
    }
    let base = path.parent().unwrap_or(Path::new(""));
    cfg.data = cfg
        .data
        .map(|d| nrvlm_core::fs::normalize_lexically(&base.join(d)));
    cfg.run = cfg
        .run
        .map(|r| nrvlm_core::fs::normalize_lexically(&base.join(r)));
    let mut sources = Vec::new();
    for (i, s) in cfg.sources.iter().enumerate() {
        let what = format!("{}: sources[{i}]", path.display());
        check_name(&s.name, &what)?;
        let spec = SourceSpec::parse(&s.spec, base).with_context(|| format!("{what} ({})", s.name))?;
        sources.push(Source {
            name: s.name.clone(),
            spec,
        });
    }
    Ok((cfg, sources))
}

/// Refuses two sources of one name and an empty list.
pub fn check_sources(sources: &[Source]) -> Result<()> {
    if sources.is_empty() {
        bail!("no instruction sources: give --source NAME=SPEC or a --config with [[sources]]");
    }
    for (i, s) in sources.iter().enumerate() {
        if sources[..i].iter().any(|o| o.name == s.name) {
            bail!("two sources are named '{}'", s.name);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_spec_form_parses_and_prints_back() {
        for text in [
            "references",
            "references:synth-a05",
            "template",
            "retrieval",
            "control:shuffle",
            "control:wrong-variation",
            "control:wrong-task",
            "control:empty",
            "control:spoken",
            "control:spoken-named",
            "degrade:word-dropout:0.3",
            "degrade:noun-swap:1",
            "degrade:order-swap:0",
            "vlm:llava:hub:llava-hf/llava-1.5-7b-hf",
        ] {
            let spec = SourceSpec::parse(text, Path::new("")).unwrap();
            assert_eq!(spec.to_string(), text);
        }
        assert_eq!(
            SourceSpec::parse("file:x.jsonl", Path::new("cfg")).unwrap(),
            SourceSpec::File(PathBuf::from("cfg/x.jsonl"))
        );
    }

    #[test]
    fn bad_specs_are_refused_with_what_is_wrong() {
        let err = |t: &str| SourceSpec::parse(t, Path::new("")).unwrap_err().to_string();
        assert!(err("degrade:word-dropout:1.5").contains("outside [0, 1]"));
        assert!(err("degrade:word-dropout:-0.1").contains("outside [0, 1]"));
        assert!(err("degrade:word-dropout:x").contains("not a number"));
        assert!(err("degrade:melt:0.5").contains("melt"));
        assert!(err("control:loud").contains("unknown control"));
        assert!(
            err("control:loud").contains("spoken-named"),
            "the known controls are listed"
        );
        assert!(err("vlm:gpt:foo").contains("unknown backend"));
        assert!(err("bleu").contains("unknown source spec"));
        assert!(err("file:").contains("no path"));
        assert!(parse_flag("novalue")
            .unwrap_err()
            .to_string()
            .contains("NAME=SPEC"));
        assert!(parse_flag("a/b=template")
            .unwrap_err()
            .to_string()
            .contains("names files"));
        let two = [
            parse_flag("a=template").unwrap(),
            parse_flag("a=retrieval").unwrap(),
        ];
        assert!(check_sources(&two)
            .unwrap_err()
            .to_string()
            .contains("two sources"));
    }

    #[test]
    fn a_toml_config_reads_paths_from_its_folder() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ab.toml");
        std::fs::write(
            &path,
            "data = \"ds\"\nepisodes_per_task = 2\n[[sources]]\nname = \"h\"\nspec = \"file:h.jsonl\"\n",
        )
        .unwrap();
        let (cfg, sources) = read_config(&path).unwrap();
        assert_eq!(cfg.data.unwrap(), dir.path().join("ds"));
        assert_eq!(cfg.episodes_per_task, Some(2));
        assert_eq!(sources[0].spec, SourceSpec::File(dir.path().join("h.jsonl")));
        std::fs::write(&path, "colour = 1\n").unwrap();
        assert!(read_config(&path).unwrap_err().to_string().contains("colour"));
    }
}
