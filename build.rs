//! Records the git commit `nrvlm` is built from (`NRVLM_GIT_COMMIT`, `-dirty` when tracked
//! files differ from it), for the provenance every report carries. Outside a git checkout,
//! or without git, nothing is recorded and reports say `"commit": null`. A commit given in
//! the environment (`NRVLM_GIT_COMMIT=...`, e.g. by a packager) wins.

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-env-changed=NRVLM_GIT_COMMIT");
    if let Ok(given) = std::env::var("NRVLM_GIT_COMMIT") {
        println!("cargo:rustc-env=NRVLM_BUILD_COMMIT={given}");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let git_dir = root.join(".git");
    if !git_dir.exists() {
        return;
    }
    // A commit moves HEAD's ref (or packed-refs); staging changes the index; the sources
    // are what a dirty build differs in. Only files that exist are named: cargo reruns a
    // build script for a missing one on every build (a worktree's `.git` is a file).
    let watch = |rel: &str| {
        if root.join(rel).is_file() {
            println!("cargo:rerun-if-changed={rel}");
        }
    };
    watch(".git/HEAD");
    watch(".git/index");
    watch(".git/packed-refs");
    if let Some(reference) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watch(&format!(".git/{reference}"));
    }
    for dir in [
        "src",
        "core",
        "nn",
        "metrics",
        "sim",
        "gen",
        "policy",
        "Cargo.toml",
        "Cargo.lock",
    ] {
        println!("cargo:rerun-if-changed={dir}");
    }
    let Some(commit) = git(&["rev-parse", "HEAD"]) else {
        return;
    };
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let suffix = if dirty { "-dirty" } else { "" };
    println!("cargo:rustc-env=NRVLM_BUILD_COMMIT={commit}{suffix}");
}
