//! Model locations: `hub:ORG/NAME[@REVISION]` through hf-hub and its cache, or a local folder.
//!
//! The cache is the one Hugging Face tools share: `HF_HUB_CACHE`, else `HUGGINGFACE_HUB_CACHE`,
//! else `$HF_HOME/hub`, else `$XDG_CACHE_HOME/huggingface/hub`, else `~/.cache/huggingface/hub`,
//! laid out as `models--ORG--NAME/{refs/REV, snapshots/SHA/FILE}`. With `HF_HUB_OFFLINE=1` only
//! the cache is read (hf-hub itself does not read that variable) and a missing file is an error.
//! A local folder is read as is, without any network. Downloads go to `HF_ENDPOINT` (default
//! `https://huggingface.co`) with the token of `HF_TOKEN`, else the token file
//! (`HF_TOKEN_PATH`, else `$HF_HOME/token`, else `~/.cache/huggingface/token`), as
//! `huggingface_hub` does; a progress bar shows on a terminal only.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::{io, NnError, Result};

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelSpec {
    Hub { repo: String, revision: String },
    Local(PathBuf),
}

impl ModelSpec {
    pub fn parse(spec: &str) -> Result<ModelSpec> {
        if let Some(rest) = spec.strip_prefix("hub:") {
            let (repo, revision) = match rest.split_once('@') {
                Some((r, rev)) => (r, rev),
                None => (rest, "main"),
            };
            let valid = repo.split('/').count() == 2
                && repo.split('/').all(|p| !p.is_empty())
                && !revision.is_empty();
            if !valid {
                return Err(NnError::Invalid(format!(
                    "model '{spec}': expected hub:ORG/NAME[@REVISION] or a local folder"
                )));
            }
            Ok(ModelSpec::Hub {
                repo: repo.to_string(),
                revision: revision.to_string(),
            })
        } else {
            Ok(ModelSpec::Local(PathBuf::from(spec)))
        }
    }

    pub fn display(&self) -> String {
        match self {
            ModelSpec::Hub { repo, revision } => format!("hub:{repo}@{revision}"),
            ModelSpec::Local(p) => p.display().to_string(),
        }
    }
}

/// A model's files, resolved to paths on this machine.
#[derive(Clone, Debug)]
pub struct ModelFiles {
    pub spec: ModelSpec,
    /// The folder holding the files (a snapshot folder for the hub).
    pub dir: PathBuf,
    /// The commit the files came from (hub), if known.
    pub commit: Option<String>,
}

impl ModelFiles {
    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }

    /// What generated a caption: the spec plus the commit (hub) or the weights' sha256 (local).
    pub fn source_id(&self, weights: &Path) -> Result<String> {
        Ok(match (&self.spec, &self.commit) {
            (ModelSpec::Hub { repo, .. }, Some(commit)) => format!("{repo}@{commit}"),
            _ => format!("{}#sha256:{}", self.spec.display(), &sha256_file(weights)?[..16]),
        })
    }
}

pub fn sha256_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let digest = Sha256::digest(&bytes);
    Ok(digest.iter().map(|b| format!("{b:02x}")).collect())
}

/// The hub cache folder, as Hugging Face's tools find it.
pub fn cache_dir() -> PathBuf {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    var("HF_HUB_CACHE")
        .or_else(|| var("HUGGINGFACE_HUB_CACHE"))
        .or_else(|| var("HF_HOME").map(|h| h.join("hub")))
        .or_else(|| var("XDG_CACHE_HOME").map(|x| x.join("huggingface").join("hub")))
        .unwrap_or_else(|| {
            var("HOME")
                .unwrap_or_else(|| PathBuf::from("."))
                .join(".cache")
                .join("huggingface")
                .join("hub")
        })
}

/// Where downloads come from: `HF_ENDPOINT` (a mirror, a proxy), else the Hugging Face hub.
pub fn endpoint() -> String {
    std::env::var("HF_ENDPOINT")
        .ok()
        .map(|e| e.trim().trim_end_matches('/').to_string())
        .filter(|e| !e.is_empty())
        .unwrap_or_else(|| "https://huggingface.co".into())
}

/// The access token for gated and private models: `HF_TOKEN`, else the token file
/// `huggingface-cli login` writes (`HF_TOKEN_PATH`, else `$HF_HOME/token`, else
/// `$XDG_CACHE_HOME/huggingface/token`, else `~/.cache/huggingface/token`).
pub fn token() -> Option<String> {
    let var = |k: &str| {
        std::env::var(k)
            .ok()
            .map(|v| v.trim().to_string())
            .filter(|v| !v.is_empty())
    };
    if let Some(t) = var("HF_TOKEN") {
        return Some(t);
    }
    let file = var("HF_TOKEN_PATH")
        .map(PathBuf::from)
        .or_else(|| var("HF_HOME").map(|h| PathBuf::from(h).join("token")))
        .or_else(|| var("XDG_CACHE_HOME").map(|x| PathBuf::from(x).join("huggingface").join("token")))
        .or_else(|| var("HOME").map(|h| PathBuf::from(h).join(".cache").join("huggingface").join("token")))?;
    std::fs::read_to_string(file)
        .ok()
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty())
}

pub fn offline() -> bool {
    std::env::var("HF_HUB_OFFLINE")
        .is_ok_and(|v| matches!(v.trim(), "1" | "true" | "TRUE" | "yes" | "ON" | "on"))
}

/// Resolves `files` (all required) of a model; for the hub, downloads what the cache lacks
/// unless offline.
pub fn resolve(spec: &ModelSpec, files: &[&str]) -> Result<ModelFiles> {
    match spec {
        ModelSpec::Local(dir) => {
            if !dir.is_dir() {
                return Err(NnError::Model {
                    model: dir.display().to_string(),
                    message: "no such folder (name a hub model as hub:ORG/NAME)".into(),
                });
            }
            for f in files {
                if !dir.join(f).is_file() {
                    return Err(NnError::Model {
                        model: dir.display().to_string(),
                        message: format!("missing {f}"),
                    });
                }
            }
            Ok(ModelFiles {
                spec: spec.clone(),
                dir: dir.clone(),
                commit: None,
            })
        }
        ModelSpec::Hub { repo, revision } => resolve_hub(spec, repo, revision, files),
    }
}

fn snapshot_in_cache(cache: &Path, repo: &str, revision: &str) -> Option<(String, PathBuf)> {
    let base = cache.join(format!("models--{}", repo.replace('/', "--")));
    let is_sha = revision.len() == 40 && revision.chars().all(|c| c.is_ascii_hexdigit());
    let commit = if is_sha {
        revision.to_string()
    } else {
        std::fs::read_to_string(base.join("refs").join(revision))
            .ok()?
            .trim()
            .to_string()
    };
    let dir = base.join("snapshots").join(&commit);
    dir.is_dir().then_some((commit, dir))
}

fn resolve_hub(spec: &ModelSpec, repo: &str, revision: &str, files: &[&str]) -> Result<ModelFiles> {
    let cache = cache_dir();
    let model = spec.display();
    if let Some((commit, dir)) = snapshot_in_cache(&cache, repo, revision) {
        if files.iter().all(|f| dir.join(f).is_file()) {
            return Ok(ModelFiles {
                spec: spec.clone(),
                dir,
                commit: Some(commit),
            });
        }
    }
    if offline() {
        let missing: Vec<&str> = match snapshot_in_cache(&cache, repo, revision) {
            Some((_, dir)) => files.iter().copied().filter(|f| !dir.join(f).is_file()).collect(),
            None => files.to_vec(),
        };
        return Err(NnError::Model {
            model,
            message: format!(
                "HF_HUB_OFFLINE is set and the cache at {} lacks {} (revision {revision})",
                cache.display(),
                missing.join(", ")
            ),
        });
    }
    let api = hf_hub::api::sync::ApiBuilder::from_cache(hf_hub::Cache::new(cache.clone()))
        .with_endpoint(endpoint())
        .with_token(token())
        .with_progress(std::io::stderr().is_terminal() && !nrvlm_core::log::quiet())
        .build()
        .map_err(|e| NnError::Model {
            model: model.clone(),
            message: e.to_string(),
        })?;
    let api_repo = api.repo(hf_hub::Repo::with_revision(
        repo.to_string(),
        hf_hub::RepoType::Model,
        revision.to_string(),
    ));
    let mut dir = None;
    for f in files {
        tracing::info!(model = %model, file = f, endpoint = %endpoint(), "fetching (from the cache when there)");
        let path = api_repo.get(f).map_err(|e| NnError::Model {
            model: model.clone(),
            message: format!("downloading {f}: {e}"),
        })?;
        dir = path.parent().map(Path::to_path_buf);
    }
    let dir = dir.ok_or_else(|| NnError::Model {
        model: model.clone(),
        message: "no files requested".into(),
    })?;
    let commit = dir.file_name().map(|n| n.to_string_lossy().to_string());
    Ok(ModelFiles {
        spec: spec.clone(),
        dir,
        commit,
    })
}

/// Lays a local model folder out as a hub cache entry (`refs/main`, `snapshots/<sha>`,
/// `blobs/<sha256>`), the way `huggingface_hub` writes it; used by tests and by users who
/// want to seed a cache without network. Returns the snapshot folder.
pub fn install_into_cache(
    cache: &Path,
    repo: &str,
    commit: &str,
    from: &Path,
    files: &[&str],
) -> Result<PathBuf> {
    let base = cache.join(format!("models--{}", repo.replace('/', "--")));
    let snapshot = base.join("snapshots").join(commit);
    std::fs::create_dir_all(&snapshot).map_err(io(&snapshot))?;
    std::fs::create_dir_all(base.join("blobs")).map_err(io(base.join("blobs")))?;
    std::fs::create_dir_all(base.join("refs")).map_err(io(base.join("refs")))?;
    for f in files {
        let src = from.join(f);
        let blob = base.join("blobs").join(sha256_file(&src)?);
        std::fs::copy(&src, &blob).map_err(io(&src))?;
        let link = snapshot.join(f);
        let _ = std::fs::remove_file(&link);
        #[cfg(unix)]
        std::os::unix::fs::symlink(Path::new("../../blobs").join(blob.file_name().unwrap()), &link)
            .map_err(io(&link))?;
        #[cfg(not(unix))]
        std::fs::copy(&blob, &link).map_err(io(&link))?;
    }
    std::fs::write(base.join("refs").join("main"), commit).map_err(io(base.join("refs")))?;
    Ok(snapshot)
}

/// The safetensors files of a model: `model.safetensors`, or the shards that
/// `model.safetensors.index.json` names (downloaded for the hub when missing).
pub fn weight_files(files: &ModelFiles) -> Result<Vec<PathBuf>> {
    let single = files.path("model.safetensors");
    if single.is_file() {
        return Ok(vec![single]);
    }
    let try_fetch = |names: &[&str]| resolve(&files.spec, names).map(|f| f.dir);
    let index = files.path("model.safetensors.index.json");
    let dir = if index.is_file() {
        files.dir.clone()
    } else {
        match try_fetch(&["model.safetensors"]) {
            Ok(dir) => return Ok(vec![dir.join("model.safetensors")]),
            Err(_) => try_fetch(&["model.safetensors.index.json"]).map_err(|_| NnError::Model {
                model: files.spec.display(),
                message: "missing model.safetensors (or model.safetensors.index.json)".into(),
            })?,
        }
    };
    let index_path = dir.join("model.safetensors.index.json");
    let v: serde_json::Value = crate::error::read_json(&index_path)?;
    let mut shards: Vec<String> = v["weight_map"]
        .as_object()
        .map(|m| {
            m.values()
                .filter_map(|s| s.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default();
    shards.sort();
    shards.dedup();
    if shards.is_empty() {
        return Err(nrvlm_core::CoreError::Json {
            path: index_path,
            message: "weight_map names no files".into(),
        }
        .into());
    }
    let names: Vec<&str> = shards.iter().map(String::as_str).collect();
    let dir = if names.iter().all(|n| dir.join(n).is_file()) {
        dir
    } else {
        try_fetch(&names)?
    };
    Ok(names.iter().map(|n| dir.join(n)).collect())
}

/// The tensor names in safetensors files, read from their headers only (the 8-byte
/// length and the JSON that follows), so a config can be checked against its weights
/// before a model is built from them.
pub fn tensor_names(files: &[PathBuf]) -> Result<std::collections::BTreeSet<String>> {
    Ok(tensor_shapes(files)?.into_keys().collect())
}

/// Each tensor's shape in safetensors files, from their headers only.
pub fn tensor_shapes(files: &[PathBuf]) -> Result<BTreeMap<String, Vec<usize>>> {
    use std::io::Read;
    let mut shapes = BTreeMap::new();
    for path in files {
        let invalid = |message: String| {
            NnError::Core(nrvlm_core::CoreError::Json {
                path: path.clone(),
                message,
            })
        };
        let mut file = std::fs::File::open(path).map_err(nrvlm_core::error::io(path))?;
        let mut len = [0u8; 8];
        file.read_exact(&mut len)
            .map_err(|_| invalid("too short for a safetensors header".into()))?;
        let len = u64::from_le_bytes(len);
        let size = file.metadata().map_err(nrvlm_core::error::io(path))?.len();
        if len > size.saturating_sub(8) || len > 100 << 20 {
            return Err(invalid(format!(
                "a safetensors header of {len} bytes in a {size}-byte file"
            )));
        }
        let mut header = vec![0u8; len as usize];
        file.read_exact(&mut header)
            .map_err(nrvlm_core::error::io(path))?;
        let map: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&header).map_err(|e| invalid(format!("safetensors header: {e}")))?;
        for (name, entry) in map {
            if name == "__metadata__" {
                continue;
            }
            let shape = entry
                .get("shape")
                .and_then(|s| s.as_array())
                .and_then(|dims| {
                    dims.iter()
                        .map(|d| d.as_u64().map(|d| d as usize))
                        .collect::<Option<Vec<_>>>()
                })
                .ok_or_else(|| invalid(format!("safetensors header: {name} has no shape")))?;
            shapes.insert(name, shape);
        }
    }
    Ok(shapes)
}

/// The first tensor a model would ask of weights holding `held` (name to shape) that is
/// missing or has another shape, found by building the model on placeholders: every
/// tensor is a broadcast zero of its shape in the weights, so nothing the size of the
/// weights is allocated. candle-transformers `unwrap`s a failed tensor read inside its
/// loaders, so a config that does not fit its weights has to be found before the real
/// build; the dry build stops at the first misfit (an unwind that skips the panic hook,
/// so nothing is printed) before a loader can use a tensor of the wrong shape.
pub fn first_misfit<T>(
    held: &BTreeMap<String, Vec<usize>>,
    build: impl FnOnce(candle_nn::VarBuilder<'_>) -> candle_core::Result<T>,
) -> Option<String> {
    let dry = DryRun { held };
    let built = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let vb = candle_nn::VarBuilder::from_backend(
            Box::new(&dry),
            candle_core::DType::F32,
            candle_core::Device::Cpu,
        );
        build(vb).map(|_| ())
    }));
    match built {
        Ok(Ok(())) => None,
        Ok(Err(e)) => Some(crate::candle_message(&e)),
        Err(payload) => match payload.downcast::<Misfit>() {
            Ok(misfit) => Some(misfit.0),
            Err(other) => std::panic::resume_unwind(other),
        },
    }
}

/// The unwind payload that ends a dry build at its first misfit, saying what it was.
struct Misfit(String);

struct DryRun<'a> {
    held: &'a BTreeMap<String, Vec<usize>>,
}

impl DryRun<'_> {
    fn stop(&self, misfit: String) -> ! {
        std::panic::resume_unwind(Box::new(Misfit(misfit)))
    }

    fn placeholder(
        dims: &[usize],
        dtype: candle_core::DType,
        dev: &candle_core::Device,
    ) -> candle_core::Result<candle_core::Tensor> {
        candle_core::Tensor::zeros((), dtype, dev)?.broadcast_as(dims)
    }
}

impl candle_nn::var_builder::SimpleBackend for &DryRun<'_> {
    fn get(
        &self,
        s: candle_core::Shape,
        name: &str,
        _: candle_nn::Init,
        dtype: candle_core::DType,
        dev: &candle_core::Device,
    ) -> candle_core::Result<candle_core::Tensor> {
        match self.held.get(name) {
            None => self.stop(format!("the model needs {name}, which the weights do not hold")),
            Some(dims) if dims.as_slice() != s.dims() => self.stop(format!(
                "the config makes {name} {:?}, the weights hold {dims:?}",
                s.dims()
            )),
            Some(dims) => DryRun::placeholder(dims, dtype, dev),
        }
    }

    fn get_unchecked(
        &self,
        name: &str,
        dtype: candle_core::DType,
        dev: &candle_core::Device,
    ) -> candle_core::Result<candle_core::Tensor> {
        match self.held.get(name) {
            Some(dims) => DryRun::placeholder(dims, dtype, dev),
            None => self.stop(format!("the model needs {name}, which the weights do not hold")),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.held.contains_key(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_specs() {
        assert_eq!(
            ModelSpec::parse("hub:org/name@v1").unwrap(),
            ModelSpec::Hub {
                repo: "org/name".into(),
                revision: "v1".into()
            }
        );
        assert_eq!(
            ModelSpec::parse("hub:org/name").unwrap().display(),
            "hub:org/name@main"
        );
        assert!(ModelSpec::parse("hub:name").is_err());
        assert!(ModelSpec::parse("hub:org/name@").is_err());
        assert_eq!(
            ModelSpec::parse("models/x").unwrap(),
            ModelSpec::Local("models/x".into())
        );
    }
}
