//! Embedding similarity with the real all-MiniLM-L6-v2 against sentence-transformers'
//! embeddings (`nn/tests/fixtures/minilm.json`, made by transformers with that library's
//! pooling): the metric's cosine of two fixture sentences is the fixture vectors' dot
//! product. Runs when the weights are present (`NRVLM_MINILM_DIR`, as CI sets it); says
//! it was skipped otherwise.

use nrvlm_metrics::{corpus_score, Corpus, EmbeddingSimilarity, Metric};

#[test]
fn cosines_match_sentence_transformers_embeddings() {
    let Some(dir) = nrvlm_nn::text::env_dir() else {
        eprintln!("skipped: set NRVLM_MINILM_DIR to the all-MiniLM-L6-v2 folder to run this test");
        return;
    };
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("../../nn/tests/fixtures/minilm.json")).unwrap();
    let sentences: Vec<&str> = fixture["sentences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    let vectors: Vec<Vec<f64>> = fixture["embeddings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let m = EmbeddingSimilarity::load(&dir).unwrap();
    for i in 0..sentences.len() {
        for j in 0..sentences.len() {
            let got = m.similarity(sentences[i], &[sentences[j]]).unwrap();
            let want = dot(&vectors[i], &vectors[j]);
            assert!((got - want).abs() < 1e-4, "{i} vs {j}: {got} against {want}");
        }
    }
    // Best over references, and the corpus score is the mean in percent.
    let (a, b, c) = (sentences[0], sentences[1], sentences[2]);
    let best = dot(&vectors[0], &vectors[1]).max(dot(&vectors[0], &vectors[2]));
    let corpus = Corpus {
        hypotheses: vec![a.into(), b.into()],
        references: vec![vec![b.into(), c.into()], vec![b.into()]],
    };
    m.prepare(&corpus).unwrap();
    let score = corpus_score(&m, &corpus);
    assert!((score - 100.0 * (best + 1.0) / 2.0).abs() < 1e-2, "{score}");
}

#[test]
fn meaning_outweighs_wording() {
    let Some(dir) = nrvlm_nn::text::env_dir() else {
        eprintln!("skipped: set NRVLM_MINILM_DIR to the all-MiniLM-L6-v2 folder to run this test");
        return;
    };
    let m = EmbeddingSimilarity::load(&dir).unwrap();
    // Same action in other words against different action in shared words.
    let reference = ["pull the drawer open"];
    let paraphrase = m
        .similarity("drag the drawer back toward yourself", &reference)
        .unwrap();
    let other_action = m.similarity("push the drawer closed", &reference).unwrap();
    let unrelated = m.similarity("turn on the lamp", &reference).unwrap();
    assert!(paraphrase > unrelated, "{paraphrase} vs {unrelated}");
    assert!(other_action > unrelated, "{other_action} vs {unrelated}");
}
