//! Spearman, Kendall and the least-squares line against scipy.stats (fixture made by
//! `fixtures/make_correlation_fixture.py`: samples with and without ties, n from 3 to
//! 200, so both of Kendall's p-value methods are exercised).

use nrvlm_metrics::correlation::{kendall, linear_fit, spearman};
use serde_json::Value;

fn close(a: f64, b: f64, what: &str) {
    let tol = 1e-9 * b.abs().max(1.0);
    assert!(
        (a - b).abs() <= tol || (a.is_nan() && b.is_nan()),
        "{what}: {a} vs scipy {b}"
    );
}

#[test]
fn correlations_match_scipy() {
    let fixture: Value = serde_json::from_str(include_str!("fixtures/correlation.json")).unwrap();
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for (i, case) in fixture["cases"].as_array().unwrap().iter().enumerate() {
        let (x, y) = (floats(&case["x"]), floats(&case["y"]));
        let what = |name: &str| format!("case {i} (n {}) {name}", x.len());
        let s = spearman(&x, &y);
        let want = floats(&case["spearman"]);
        close(s.coefficient, want[0], &what("rho"));
        close(s.p_value, want[1], &what("spearman p"));
        let k = kendall(&x, &y);
        let want = floats(&case["kendall"]);
        close(k.coefficient, want[0], &what("tau"));
        close(k.p_value, want[1], &what("kendall p"));
        let l = linear_fit(&x, &y);
        let want = floats(&case["linregress"]);
        close(l.slope, want[0], &what("slope"));
        close(l.intercept, want[1], &what("intercept"));
        close(l.r, want[2], &what("r"));
        close(l.slope_stderr, want[3], &what("stderr"));
    }
}
