//! Atomic file writes: the bytes go to a temporary file beside the target, which is
//! flushed to disk and renamed over it, so a reader (or a resumed run after a kill)
//! never sees half a file.

use std::io::Write;
use std::path::Path;

use crate::error::{io, Result};

/// Reads and parses a JSON file, naming the file (and line) on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| crate::CoreError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// `name` as a safe file-name part: ASCII letters, digits, `-`, `_` and `.` kept, every
/// other character `-` (an episode id or a label becomes one file name).
pub fn file_name_part(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Writes `contents` to `path` atomically.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    write_atomic_with(path, |file| file.write_all(contents))
}

/// Writes `path` atomically through `write`, which gets the temporary file.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    let mut tmp = temp_beside(path)?;
    write(tmp.as_file_mut()).map_err(io(path))?;
    tmp.as_file().sync_all().map_err(io(path))?;
    tmp.persist(path).map_err(|e| io(path)(e.error))?;
    Ok(())
}

/// Writes `path` atomically through a writer that wants a path of its own (safetensors
/// savers, image encoders): `write` gets the temporary file's path, whose name ends in
/// `path`'s own extension. Its error type is the caller's.
pub fn write_atomic_via<E: From<crate::CoreError>>(
    path: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    let tmp = temp_beside(path)?;
    write(tmp.path())?;
    tmp.as_file().sync_all().map_err(io(path))?;
    tmp.persist(path).map_err(|e| io(path)(e.error))?;
    Ok(())
}

/// A temporary file in `path`'s folder (so the rename stays on one file system), named
/// `.NAME.tmp-HOST-PID-XXXXXX.EXT` so it ends in the target's extension and a later run
/// can tell whether its writer is still alive ([`remove_stale_temps`]).
fn temp_beside(path: &Path) -> Result<tempfile::NamedTempFile> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let prefix = format!(".{name}.{}-", temp_tag());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(&ext);
    // tempfile makes its files 0600; an output file gets the mode any new file gets
    // (0666 less the umask), as if it had been written in place.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir).map_err(io(path))
}

/// `tmp-HOST-PID`: what every temporary name of this process carries, so that a
/// resumed run can remove what a killed one left ([`is_stale_temp`]).
pub fn temp_tag() -> String {
    format!("tmp-{}-{}", host_name(), std::process::id())
}

/// This machine's name (Linux: the kernel's), `-` and `.` replaced so the tag stays parseable.
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().replace(['-', '.'], "_"))
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "host".to_string())
}

/// Whether `name` is a temporary of a process of this machine that no longer runs. A
/// temporary of another machine (a shard on a shared file system) is never stale here,
/// nor is anything where processes cannot be looked up (no `/proc`).
pub fn is_stale_temp(name: &str) -> bool {
    if !name.starts_with('.') || !Path::new("/proc/self").exists() {
        return false;
    }
    let Some(at) = name.find(".tmp-") else {
        return false;
    };
    let mut fields = name[at + 5..].splitn(3, ['-', '.']);
    let (Some(host), Some(pid)) = (fields.next(), fields.next()) else {
        return false;
    };
    let Ok(pid) = pid.parse::<u32>() else {
        return false;
    };
    host == host_name() && pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists()
}

/// Removes the stale temporaries ([`is_stale_temp`]) directly in `dir`; returns how many.
pub fn remove_stale_temps(dir: &Path) -> Result<usize> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(io(dir)(e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(io(dir))?;
        if !is_stale_temp(&entry.file_name().to_string_lossy()) {
            continue;
        }
        let path = entry.path();
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        result.map_err(io(&path))?;
        removed += 1;
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_replaces_leaving_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_write_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"old").unwrap();
        let err = write_atomic_with(&p, |_| Err(std::io::Error::other("disk full"))).unwrap_err();
        assert!(err.to_string().contains("a.txt"), "{err}");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_path_writer_sees_the_extension() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.safetensors");
        write_atomic_via::<crate::CoreError>(&p, |tmp| {
            assert!(tmp.to_string_lossy().ends_with(".safetensors"));
            std::fs::write(tmp, b"x").map_err(io(tmp))
        })
        .unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"x");
    }

    #[test]
    fn lexical_normalisation_folds_dot_dot() {
        assert_eq!(
            normalize_lexically(Path::new("cfg/../models/x")),
            Path::new("models/x")
        );
        assert_eq!(normalize_lexically(Path::new("./a/./b")), Path::new("a/b"));
        assert_eq!(
            normalize_lexically(Path::new("../a/../../b")),
            Path::new("../../b")
        );
        assert_eq!(normalize_lexically(Path::new("/a/../..")), Path::new("/"));
    }

    #[cfg(unix)]
    #[test]
    fn outputs_are_not_private_to_the_owner() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("shared.json");
        write_atomic(&p, b"{}").unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_ne!(mode & 0o044, 0, "mode {mode:o}");
    }

    #[test]
    fn a_missing_folder_is_an_error_naming_the_file() {
        let err = write_atomic(Path::new("/nonexistent-nrvlm/x.json"), b"").unwrap_err();
        assert!(err.to_string().contains("x.json"), "{err}");
    }
}

/// `path` with `.` dropped and each `..` taking back the component before it, without
/// touching the file system (`cfg/../models/x` -> `models/x`), so paths joined onto a
/// config file's folder read as a user would write them. A leading `..` stays.
pub fn normalize_lexically(path: &Path) -> std::path::PathBuf {
    use std::path::Component;
    let mut out: Vec<Component> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir | Component::Prefix(_)) => {}
                _ => out.push(c),
            },
            other => out.push(other),
        }
    }
    out.iter().map(|c| c.as_os_str()).collect()
}

/// A path as a committed report records it: a relative path as given, an absolute one
/// relative to the working directory when it lies below it, else by its last component
/// (a report names its dataset or run folder, not this machine's layout).
pub fn portable_path(path: &Path) -> String {
    if path.is_relative() {
        return path.display().to_string();
    }
    if let Ok(cwd) = std::env::current_dir() {
        if let Ok(rel) = path.strip_prefix(&cwd) {
            return rel.display().to_string();
        }
    }
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

#[cfg(test)]
mod portable_tests {
    use super::*;

    #[test]
    fn reports_record_no_absolute_path_outside_the_working_directory() {
        assert_eq!(portable_path(Path::new("runs/prompt")), "runs/prompt");
        assert_eq!(portable_path(Path::new("/nonexistent/x/ds/full")), "full");
        let inside = std::env::current_dir().unwrap().join("data/models/p");
        assert_eq!(portable_path(&inside), "data/models/p");
    }

    #[test]
    fn temporaries_of_dead_processes_are_stale_and_live_ones_are_not() {
        let mine = format!(".a.json.{}-abc.json", temp_tag());
        assert!(!is_stale_temp(&mine), "this process is alive");
        assert!(!is_stale_temp("a.json"));
        assert!(!is_stale_temp(".a.json.tmp-otherhost-1-abc.json"));
        if Path::new("/proc/self").exists() {
            // pid_max is at most 2^22 on Linux: this pid cannot run.
            let dead = format!(".episode0001.tmp-{}-4194999", host_name());
            assert!(is_stale_temp(&dead));
            let dir = tempfile::tempdir().unwrap();
            std::fs::create_dir(dir.path().join(&dead)).unwrap();
            std::fs::write(dir.path().join(&mine), b"x").unwrap();
            std::fs::write(dir.path().join("keep.json"), b"x").unwrap();
            assert_eq!(remove_stale_temps(dir.path()).unwrap(), 1);
            assert!(dir.path().join(&mine).exists() && dir.path().join("keep.json").exists());
        }
    }
}
