//! Quick expert success survey while tuning: `cargo run --release -p nrvlm-sim --example expert_rates -- TASK N`.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10);
    for task in nrvlm_sim::tasks::ALL {
        if args.get(1).is_some_and(|t| t != "all" && t != task.name()) {
            continue;
        }
        for v in 0..task.variations().min(3) {
            let mut ok = 0;
            let mut fails = Vec::new();
            for seed in 0..n {
                let (_, _, out) = nrvlm_sim::rollout::run_expert(task.name(), v, seed).unwrap();
                if out.success {
                    ok += 1
                } else {
                    fails.push(format!("seed {seed}: {}", out.failure.unwrap_or_default()));
                }
            }
            println!("{} v{v}: {ok}/{n}", task.name());
            for f in fails.iter().take(4) {
                println!("   {f}");
            }
        }
    }
}
