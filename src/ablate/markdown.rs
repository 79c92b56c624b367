//! `ablation.md`, the human side of an [`AblationReport`]: the table a paper would print,
//! the relation between quality and success, the dose-response series, per-task successes
//! and the signatures.

use nrvlm_metrics::correlation::Correlation;

use super::report::{AblationReport, Rate};

fn pct(r: &Rate) -> String {
    format!(
        "{:.1} ({:.1}-{:.1})",
        100.0 * r.rate,
        100.0 * r.low,
        100.0 * r.high
    )
}

fn p(x: f64) -> String {
    if !x.is_finite() {
        "-".into()
    } else if x < 0.001 {
        "<0.001".into()
    } else {
        format!("{x:.3}")
    }
}

fn corr(c: &Correlation) -> String {
    if c.coefficient.is_finite() {
        format!("{:+.2} (p {})", c.coefficient, p(c.p_value))
    } else {
        "-".into()
    }
}

/// `ablation.md`: the table a paper would print, the relation, the dose-response, the
/// per-task successes and the signatures.
pub fn markdown(r: &AblationReport) -> String {
    let plan = &r.plan;
    let protocol = match plan.protocol {
        super::Protocol::Rlbench => "RLBench (no retry)",
        super::Protocol::Peract => "PerAct (retry ignoring collisions)",
    };
    let mut out = String::new();
    out.push_str("# Ablation: instruction sources and task success\n\n");
    out.push_str(&format!("`{}`\n\n", r.command));
    out.push_str(&format!(
        "Policy `{}` (weights FNV-1a {}, prompt module {}); split `{}`, {} episodes; protocol {}; seed {}; \
         bootstrap {} resamples. Quality is scored on the texts the policy was fed, each against its \
         step's references but the one it came from (or the one the references source feeds): {} per step. \
         Success and IF (instruction following) are pooled over episodes, 95% Wilson intervals; each row is \
         paired with `{}` (exact sign test on per-episode success).\n\n",
        plan.run,
        plan.run_weights,
        if plan.prompt_module { "on" } else { "off" },
        plan.split,
        plan.episodes.len(),
        protocol,
        plan.seed,
        plan.confidence_n,
        r.references_per_step,
        plan.baseline
    ));
    let mut t = vec![vec![
        "source".to_string(),
        "spec".into(),
        "BLEU".into(),
        "ROUGE-L F".into(),
        "chrF".into(),
        "EmbSim".into(),
        "grounded".into(),
        "success % (95% CI)".into(),
        "vs baseline".into(),
        "p".into(),
        "IF %".into(),
        "invalid".into(),
    ]];
    for s in &r.sources {
        let q = &s.quality[0];
        let (delta, pv) = match &s.paired {
            Some(pr) => (
                format!("{:+} / {:+}", -(pr.only_baseline as i64), pr.only_this),
                p(pr.sign_test_p),
            ),
            None => ("baseline".into(), "".into()),
        };
        t.push(vec![
            s.name.clone(),
            format!("`{}`", s.spec),
            format!("{:.2} ± {:.2}", q.bleu.score, q.bleu.half_width),
            format!("{:.2} ± {:.2}", q.rouge_l.score, q.rouge_l.half_width),
            format!("{:.2} ± {:.2}", q.chrf.score, q.chrf.half_width),
            format!("{:.2} ± {:.2}", q.embedding.score, q.embedding.half_width),
            format!("{:.1}", q.grounded.score),
            pct(&s.success),
            delta,
            pv,
            format!("{:.1}", 100.0 * s.instruction_following.rate),
            format!("{}", s.invalid_action_episodes),
        ]);
    }
    out.push_str(&md_table(&t));
    out.push_str(
        "\n\"vs baseline\": episodes only the baseline solves / only this source solves. Train and novel \
         task groups are in ablation.json (`quality`, `train_tasks`, `novel_tasks`).\n\n",
    );
    out.push_str("## Does the metric predict success?\n\n");
    let mut t = vec![vec![
        "metric".to_string(),
        "outcome".into(),
        "Spearman ρ across sources".into(),
        "Kendall τ across sources".into(),
        "slope (points per metric point)".into(),
        "Spearman ρ per episode".into(),
        "Kendall τ per episode".into(),
    ]];
    for (a, e) in r.relation.across_sources.iter().zip(&r.relation.per_episode) {
        t.push(vec![
            a.metric.to_string(),
            a.outcome.to_string(),
            corr(&a.spearman),
            corr(&a.kendall),
            match (a.line.slope.is_finite(), a.line.slope_stderr.is_finite()) {
                (true, true) => format!("{:+.3} ± {:.3}", a.line.slope, a.line.slope_stderr),
                (true, false) => format!("{:+.3}", a.line.slope),
                _ => "-".into(),
            },
            corr(&e.spearman),
            corr(&e.kendall),
        ]);
    }
    out.push_str(&md_table(&t));
    let n = r.sources.len();
    out.push_str(&match &r.relation.best_predictor {
        Some(b) => {
            let tied = if b.tied_with.is_empty() {
                String::new()
            } else {
                format!(", tied with {}", b.tied_with.join(", "))
            };
            if b.significant {
                format!(
                    "\nBest predictor of success across the {n} sources: **{}** (Spearman ρ {:+.2}, p {}{tied}).\n\n",
                    b.metric,
                    b.spearman.coefficient,
                    p(b.spearman.p_value)
                )
            } else {
                format!(
                    "\nNo metric predicts success across the {n} sources (no Spearman ρ > 0 with p < 0.05); the \
                     highest is {}'s (ρ {:+.2}, p {}{tied}).\n\n",
                    b.metric,
                    b.spearman.coefficient,
                    p(b.spearman.p_value)
                )
            }
        }
        None if n < 3 => "\nFewer than three sources: no correlation across sources.\n\n".into(),
        None => "\nSuccess is the same for every source: no metric can predict it.\n\n".into(),
    });
    if !r.dose_response.is_empty() {
        out.push_str("## Dose-response\n\n");
        let mut t = vec![vec![
            "degradation".to_string(),
            "level".into(),
            "source".into(),
            "success %".into(),
            "IF %".into(),
            "BLEU".into(),
        ]];
        for s in &r.dose_response {
            for pt in &s.points {
                t.push(vec![
                    s.kind.clone(),
                    format!("{}", pt.level),
                    pt.source.clone(),
                    pct(&pt.success),
                    format!("{:.1}", 100.0 * pt.instruction_following.rate),
                    format!("{:.2}", pt.bleu),
                ]);
            }
        }
        out.push_str(&md_table(&t));
        out.push('\n');
    }
    out.push_str("## Success per task (%)\n\n");
    let mut header = vec!["task".to_string(), "group".into()];
    header.extend(r.sources.iter().map(|s| s.name.clone()));
    let mut t = vec![header];
    if let Some(first) = r.sources.first() {
        for (ti, task) in first.tasks.iter().enumerate() {
            let mut line = vec![task.task.clone(), task.split.clone()];
            for s in &r.sources {
                line.push(format!("{:.0}", 100.0 * s.tasks[ti].success_rate.unwrap_or(0.0)));
            }
            t.push(line);
        }
    }
    out.push_str(&md_table(&t));
    out.push_str("\n## Signatures\n\n");
    for (m, sig) in &r.signatures {
        out.push_str(&format!("- {m}: `{sig}`\n"));
    }
    out
}

fn md_table(rows: &[Vec<String>]) -> String {
    nrvlm_core::table::markdown_table(&rows[0], &rows[1..])
}
