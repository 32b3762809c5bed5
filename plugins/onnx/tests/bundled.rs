//! The bundled behaviour-cloned model (`models/bc.onnx`, made by training/train_bc.py) is found
//! by its name, and the plugin's outputs on the fixture batch the script wrote beside it
//! (`models/bc.check.json`: held-out rows and scikit-learn's outputs on them) equal
//! scikit-learn's within the stated tolerance. (A model trained in CI is checked the same way
//! through a run's `/policy` trace: training/test_train_bc.py.)

use std::path::PathBuf;

use laneplay_abi::{CreateContext, DriverModel};
use laneplay_features::LEN;
use laneplay_onnx::OnnxPolicy;

fn check(dir: &std::path::Path, config: &str) {
    let text = std::fs::read_to_string(dir.join("bc.check.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("bc.check.json").display()));
    let check: serde_json::Value = serde_json::from_str(&text).unwrap();
    let tolerance = check["tolerance"].as_f64().unwrap();
    let rows: Vec<Vec<f32>> = serde_json::from_value(check["features"].clone()).unwrap();
    let want_p: Vec<[f32; 3]> = serde_json::from_value(check["probabilities"].clone()).unwrap();
    let want_a: Vec<f32> = serde_json::from_value(check["accel"].clone()).unwrap();
    assert!(rows.len() >= 8, "the check batch has {} rows", rows.len());
    assert!(rows.iter().all(|r| r.len() == LEN));

    let mut policy = OnnxPolicy::create(&CreateContext::new(config)).unwrap();
    let flat: Vec<f32> = rows.concat();
    policy.infer_rows(&flat).unwrap();
    let mut worst = 0.0f64;
    for (i, (got, want)) in policy.last_probabilities().iter().zip(&want_p).enumerate() {
        for k in 0..3 {
            let d = f64::from((got[k] - want[k]).abs());
            assert!(
                d <= tolerance,
                "row {i} class {k}: plugin {} vs scikit-learn {}",
                got[k],
                want[k]
            );
            worst = worst.max(d);
        }
    }
    for (i, (got, want)) in policy.last_long_values().iter().zip(&want_a).enumerate() {
        let d = f64::from((got - want).abs());
        assert!(
            d <= tolerance,
            "row {i} accel: plugin {got} vs scikit-learn {want}"
        );
        worst = worst.max(d);
    }
    assert_eq!(policy.last_probabilities().len(), want_p.len());
    assert_eq!(policy.last_long_values().len(), want_a.len());
    eprintln!(
        "{}: {} rows, worst difference {worst:.2e}",
        dir.display(),
        rows.len()
    );
}

#[test]
fn the_bundled_model_equals_scikit_learn_on_its_check_batch() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models");
    // By name: the bundled model is found in the crate's models/ folder.
    check(&dir, r#"{"model": "bc"}"#);
}
