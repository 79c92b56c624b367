//! End to end: `nrvlm ablate` on a tiny dataset (open_drawer, a train task, and
//! close_drawer, a novel one) with a tiny random BERT, a briefly trained policy, a tiny
//! captioner and a tiny LLaVA: every source kind, the statistics against values computed
//! here, byte-identical re-runs, resume after a kill, shards + merge, and bad input.

mod fixtures;
mod stats;

use std::path::Path;
use std::process::Command;

use fixtures::*;
use stats::*;

#[test]
fn every_source_kind_runs_and_the_statistics_are_right() {
    let out = scratch().join("all-kinds");
    let sources = all_kinds();
    let refs: Vec<&str> = sources.iter().map(String::as_str).collect();
    let o = ablate(&out, &refs, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("Does the metric predict success?"), "{text}");
    let r = report(&out);
    assert_eq!(r["format"], "nrvlm-ablation/2");
    let rows = r["sources"].as_array().unwrap();
    assert_eq!(rows.len(), ALL_KINDS.len());
    assert_eq!(r["plan"]["baseline"], "refs");
    for s in rows {
        let eps = s["episodes"].as_array().unwrap();
        assert_eq!(eps.len(), 4, "{}", s["name"]);
        // Success and its Wilson interval, from the episodes.
        let k = eps.iter().filter(|e| e["success"].as_bool().unwrap()).count() as f64;
        assert_eq!(s["success"]["hits"].as_f64().unwrap(), k);
        let (lo, hi) = wilson(k, 4.0);
        assert!(
            (s["success"]["low"].as_f64().unwrap() - lo).abs() < 1e-12,
            "{}",
            s["name"]
        );
        assert!((s["success"]["high"].as_f64().unwrap() - hi).abs() < 1e-12);
        // The sign test against the baseline, from the paired episodes.
        if s["name"] != "refs" {
            let base = rows[0]["episodes"].as_array().unwrap();
            let b = base
                .iter()
                .zip(eps)
                .filter(|(x, y)| x["success"] == true && y["success"] == false)
                .count();
            let c = base
                .iter()
                .zip(eps)
                .filter(|(x, y)| x["success"] == false && y["success"] == true)
                .count();
            let paired = &s["paired"];
            assert_eq!(paired["only_baseline"].as_u64().unwrap(), b as u64);
            assert_eq!(paired["only_this"].as_u64().unwrap(), c as u64);
            let want = sign_p(b as u64, c as u64);
            assert!((paired["sign_test_p"].as_f64().unwrap() - want).abs() < 1e-12);
        }
        for g in s["quality"].as_array().unwrap() {
            for m in ["bleu", "rouge_l", "chrf"] {
                let v = g[m]["score"].as_f64().unwrap();
                assert!((0.0..=100.0).contains(&v), "{m} {v}");
            }
            // A cosine x 100 (the tiny random BERT's can be below 0).
            let e = g["embedding"]["score"].as_f64().unwrap();
            assert!((-100.0..=100.0).contains(&e), "embedding {e}");
        }
        assert!(out.join(s["instructions"].as_str().unwrap()).is_file());
    }
    let by_name = |n: &str| rows.iter().find(|s| s["name"] == n).unwrap();
    // Empty instructions name nothing; a reference is not scored against itself.
    assert_eq!(
        by_name("empty")["quality"][0]["bleu"]["score"].as_f64().unwrap(),
        0.0
    );
    assert_eq!(
        by_name("empty")["quality"][0]["embedding"]["score"]
            .as_f64()
            .unwrap(),
        0.0
    );
    assert!(r["signatures"]["embedding"]
        .as_str()
        .unwrap()
        .contains("metric:embedding|model:sha256:"));
    assert_eq!(
        by_name("empty")["quality"][0]["grounded"]["score"]
            .as_f64()
            .unwrap(),
        0.0
    );
    assert!(by_name("refs")["quality"][0]["bleu"]["score"].as_f64().unwrap() < 100.0);
    // Dropping every word leaves nothing; the series holds the baseline at level 0.
    assert_eq!(
        by_name("drop-1")["quality"][0]["bleu"]["score"].as_f64().unwrap(),
        0.0
    );
    let series = r["dose_response"].as_array().unwrap();
    let dropout = series.iter().find(|s| s["kind"] == "word-dropout").unwrap();
    let levels: Vec<f64> = dropout["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["level"].as_f64().unwrap())
        .collect();
    assert_eq!(levels, vec![0.0, 0.5, 1.0]);
    assert_eq!(dropout["points"][0]["source"], "refs");
    // Spearman's rho of success against BLEU across sources, recomputed here.
    let bleu: Vec<f64> = rows
        .iter()
        .map(|s| s["quality"][0]["bleu"]["score"].as_f64().unwrap())
        .collect();
    let success: Vec<f64> = rows
        .iter()
        .map(|s| 100.0 * s["success"]["rate"].as_f64().unwrap())
        .collect();
    let rel = r["relation"]["across_sources"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["metric"] == "BLEU" && x["outcome"] == "success")
        .unwrap();
    let want = pearson(&average_ranks(&bleu), &average_ranks(&success));
    match rel["spearman"]["coefficient"].as_f64() {
        Some(got) => assert!((got - want).abs() < 1e-9, "{got} vs {want}"),
        None => assert!(want.is_nan(), "rho {want} not reported"),
    }
    // The fed texts: one per step, the references source feeding one of the step's references.
    let fed = std::fs::read_to_string(out.join("work/instructions/refs.jsonl")).unwrap();
    let steps: usize = rows[0]["episodes"].as_array().unwrap().len();
    assert!(fed.lines().count() >= steps);
    for f in ["success-vs-bleu", "dose-response", "task-heatmap"] {
        let png = std::fs::read(out.join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{f}");
    }
    assert!(std::fs::read_to_string(out.join("ablation.md"))
        .unwrap()
        .contains("| refs |"));
}

const FEW: &[&str] = &[
    "refs=references",
    "empty=control:empty",
    "drop=degrade:word-dropout:0.5",
];

#[test]
fn reruns_resumes_and_shards_give_the_same_bytes() {
    let one = scratch().join("few-1");
    let two = scratch().join("few-2");
    for out in [&one, &two] {
        let o = ablate(out, FEW, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let bytes = std::fs::read(one.join("ablation.json")).unwrap();
    assert_eq!(bytes, std::fs::read(two.join("ablation.json")).unwrap());

    // A run killed once some units are done, then resumed.
    let killed = scratch().join("few-killed");
    let mut args = base(&killed);
    for s in FEW {
        args.extend(["--source".to_string(), s.to_string()]);
    }
    args.extend(["--jobs".to_string(), "1".to_string()]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_nrvlm"))
        .args(&args)
        .spawn()
        .unwrap();
    let rollouts = killed.join("work/rollouts");
    let started = std::time::Instant::now();
    loop {
        let units = walk(&rollouts);
        if units >= 2 || started.elapsed().as_secs() > 600 {
            break;
        }
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    let o = ablate(&killed, FEW, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(bytes, std::fs::read(killed.join("ablation.json")).unwrap());

    // Two shards in their own folders, merged into a third.
    let (s0, s1, merged) = (
        scratch().join("shard-0"),
        scratch().join("shard-1"),
        scratch().join("merged"),
    );
    for (dir, shard) in [(&s0, "0/2"), (&s1, "1/2")] {
        let o = ablate(dir, FEW, &["--shard", shard]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            !dir.join("ablation.json").exists(),
            "a shard alone writes no report"
        );
        assert!(String::from_utf8_lossy(&o.stdout).contains("merge"));
    }
    ok(&[
        "ablate",
        "merge",
        "--out",
        p(&merged),
        "--text-encoder",
        p(encoder()),
        "--data",
        p(dataset()),
        p(&s0),
        p(&s1),
    ]);
    assert_eq!(bytes, std::fs::read(merged.join("ablation.json")).unwrap());
    // An incomplete merge says what is missing and fails.
    let partial = scratch().join("partial");
    let o = nrvlm(&[
        "ablate",
        "merge",
        "--out",
        p(&partial),
        "--data",
        p(dataset()),
        p(&s0),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not done"));

    // The same ablation from a TOML config.
    let cfg = scratch().join("ablation.toml");
    let mut text = format!(
        "format = \"nrvlm-ablation-config/1\"\ndata = \"{}\"\nrun = \"{}\"\nsplit = \"train\"\nepisodes_per_task = 2\nmax_steps = 3\nconfidence_n = 50\n",
        p(dataset()),
        p(run())
    );
    for s in FEW {
        let (name, spec) = s.split_once('=').unwrap();
        text.push_str(&format!("[[sources]]\nname = \"{name}\"\nspec = \"{spec}\"\n"));
    }
    std::fs::write(&cfg, text).unwrap();
    let from_cfg = scratch().join("from-config");
    ok(&[
        "ablate",
        "--config",
        p(&cfg),
        "--out",
        p(&from_cfg),
        "--text-encoder",
        p(encoder()),
    ]);
    assert_eq!(bytes, std::fs::read(from_cfg.join("ablation.json")).unwrap());
}

fn walk(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| {
            let path = e.path();
            if path.is_dir() {
                walk(&path)
            } else {
                usize::from(path.extension().is_some_and(|x| x == "json"))
            }
        })
        .sum()
}

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let partial = scratch().join("partial-hand.jsonl");
    let full = std::fs::read_to_string(hand_file()).unwrap();
    std::fs::write(
        &partial,
        full.lines().skip(1).collect::<Vec<_>>().join("\n") + "\n",
    )
    .unwrap();
    // A run trained on a task this dataset lacks.
    let other_run = scratch().join("other-run");
    if !other_run.exists() {
        std::fs::create_dir_all(other_run.join("checkpoint")).unwrap();
        for f in ["config.json", "lexicon.json", "model.safetensors"] {
            std::fs::copy(run().join(f), other_run.join(f)).unwrap();
        }
        let state = std::fs::read_to_string(run().join("checkpoint/state.json")).unwrap();
        std::fs::write(
            other_run.join("checkpoint/state.json"),
            state.replace("\"open_drawer\"", "\"open_wine_bottle\""),
        )
        .unwrap();
    }
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--source".into(), "x=bleu".into()], "unknown source spec"),
        (
            vec!["--source".into(), "x=degrade:word-dropout:1.5".into()],
            "outside [0, 1]",
        ),
        (
            vec!["--source".into(), format!("x=file:{}", p(&partial))],
            "no instruction for",
        ),
        (
            vec!["--source".into(), "x=references:nobody".into()],
            "no annotator 'nobody'",
        ),
        (
            vec![
                "--source".into(),
                "x=references".into(),
                "--source".into(),
                "x=template".into(),
            ],
            "two sources",
        ),
        (
            vec![
                "--source".into(),
                "x=references".into(),
                "--shard".into(),
                "2/2".into(),
            ],
            "--shard",
        ),
    ];
    for (i, (extra, needle)) in cases.iter().enumerate() {
        let out = scratch().join(format!("bad-{i}"));
        let mut args = base(&out);
        args.extend(extra.iter().cloned());
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = nrvlm(&refs);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(o.stdout.is_empty());
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    let out = scratch().join("bad-run");
    let mut args = base(&out);
    let at = args.iter().position(|a| a == "--run").unwrap();
    args[at + 1] = p(&other_run).to_string();
    args.extend(["--source".to_string(), "x=references".to_string()]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = nrvlm(&refs);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("not a run for this dataset") && err.contains("open_wine_bottle"),
        "{err}"
    );
    assert!(!out.exists());
    // Another ablation in the same folder is refused.
    let taken = scratch().join("few-1");
    if taken.join("work/plan.json").exists() {
        let o = ablate(&taken, &["refs=references"], &[]);
        assert!(String::from_utf8_lossy(&o.stderr).contains("holds another ablation"));
    }
}
