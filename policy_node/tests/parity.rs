//! MLP parity with the vectors the training code computed for the exported `random_init` policy
//! (`weights/random_init/test_vectors.json`, written by `reemc_train.export` with Brax's own
//! inference function). Max abs error must be ≤ 1e-5 (and ≤ the file's own tolerance).

use policy_node::core::contract::{Policy, TestVectors};
use policy_node::core::mlp::Mlp;
use std::path::{Path, PathBuf};

fn policy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/random_init")
}

/// The exported policy is part of the repository: a missing file is a failure, not a skip.
fn load() -> (Policy, TestVectors) {
    let dir = policy_dir();
    let policy =
        Policy::load(&dir).unwrap_or_else(|e| panic!("exported policy in {}: {e}", dir.display()));
    let tv = TestVectors::load(&dir.join("test_vectors.json"))
        .unwrap_or_else(|e| panic!("test vectors in {}: {e}", dir.display()));
    (policy, tv)
}

#[test]
fn mlp_reproduces_exported_test_vectors() {
    let (policy, tv) = load();
    assert!(!tv.obs.is_empty(), "no test vectors");
    assert_eq!(tv.obs.len(), tv.action.len());
    let tol = tv.tolerance.min(1e-5);
    let mut mlp = Mlp::new(&policy.weights);
    let mut worst = 0.0f64;
    let mut a = vec![0.0f32; mlp.output_size()];
    for (i, (obs, want)) in tv.obs.iter().zip(&tv.action).enumerate() {
        assert_eq!(
            obs.len(),
            policy.contract.observation_size,
            "vector {i}: obs size"
        );
        assert_eq!(want.len(), a.len(), "vector {i}: action size");
        mlp.act(obs, &mut a);
        for (j, (g, w)) in a.iter().zip(want).enumerate() {
            let err = (f64::from(*g) - f64::from(*w)).abs();
            assert!(
                err <= tol,
                "vector {i} action {j}: ours {g}, training {w}, |err| {err:e} > {tol:e}"
            );
            worst = worst.max(err);
        }
    }
    eprintln!(
        "{} vectors, max abs error {worst:e} (tolerance {tol:e})",
        tv.obs.len()
    );
}

#[test]
fn targets_match_exported_test_vectors() {
    let (policy, tv) = load();
    assert_eq!(
        tv.target.len(),
        tv.action.len(),
        "test_vectors.json has no targets"
    );
    for (i, (a, want)) in tv.action.iter().zip(&tv.target).enumerate() {
        let a64: Vec<f64> = a.iter().map(|x| f64::from(*x)).collect();
        let got = policy_node::core::safety::action_to_targets(&policy.contract, &a64);
        for (j, (g, w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-5,
                "vector {i} target {j}: ours {g}, training {w}"
            );
        }
    }
}
