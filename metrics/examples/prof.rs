use nrvlm_metrics::{corpus_score, Bleu};
use std::time::Instant;
fn main() {
    let c = nrvlm_metrics::cli::bench_corpus(20000, 12345);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    for _ in 0..10 {
        let t = Instant::now();
        let s = pool.install(|| corpus_score(&Bleu::default(), &c));
        println!("{:?} {s}", t.elapsed());
    }
}
