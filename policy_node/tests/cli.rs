//! The binary refuses bad policies and parameters at start with a clear message. Every run uses
//! `--check`, which validates and exits before any DDS entity exists (no network in unit tests).

use policy_node::test_support::*;
use std::process::Command;

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_policy_node"))
        .args(args)
        .arg("--check")
        .env("RUST_LOG", "info")
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .env_remove("ROS_DOMAIN_ID")
        .output()
        .expect("run policy_node");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn good_policy_checks_ok() {
    let dir = tempfile::tempdir().unwrap();
    write_synthetic_policy(dir.path(), 2);
    let d = dir.path().to_str().unwrap();
    let (rc, out, err) = run(&[
        "--policy-dir",
        d,
        "--mode",
        "lockstep",
        "-p",
        "stand_ramp_s=1.5",
    ]);
    assert_eq!(rc, 0, "{err}");
    assert!(out.contains("policy ok: synthetic (12 joints)"), "{out}");
    // the robot's joint set, given in another order, is accepted
    let names = leg_joint_names();
    let list = format!(
        "expected_joints=[{}]",
        names.iter().rev().cloned().collect::<Vec<_>>().join(", ")
    );
    assert_eq!(run(&["--policy-dir", d, "-p", &list]).0, 0);
}

#[test]
fn bad_starts_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    // missing files
    let (rc, _, err) = run(&["--policy-dir", d]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("refusing policy") && err.contains("policy.json"),
        "{err}"
    );
    // corrupt weights
    write_synthetic_policy(dir.path(), 2);
    std::fs::write(
        dir.path().join("policy.safetensors"),
        b"\x10\0\0\0\0\0\0\0{not json",
    )
    .unwrap();
    let (rc, _, err) = run(&["--policy-dir", d]);
    assert_eq!(rc, 2);
    assert!(err.contains("not a valid safetensors"), "{err}");
    // joint set disagrees with the robot
    write_synthetic_policy(dir.path(), 2);
    let (rc, _, err) = run(&[
        "--policy-dir",
        d,
        "-p",
        "expected_joints=[leg_left_1_joint, arm_joint]",
    ]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("joint set mismatch") && err.contains("arm_joint"),
        "{err}"
    );
    // MJCF hash disagrees
    let model = dir.path().join("model.xml");
    std::fs::write(&model, "<mujoco/>").unwrap();
    let (rc, _, err) = run(&[
        "--policy-dir",
        d,
        "-p",
        &format!("mjcf_path={}", model.display()),
    ]);
    assert_eq!(rc, 2);
    assert!(err.contains("MJCF hash mismatch"), "{err}");
    // bad parameters
    let (rc, _, err) = run(&["--policy-dir", d, "-p", "stand_ramp_s=soon"]);
    assert_eq!(rc, 2);
    assert!(err.contains("stand_ramp_s"), "{err}");
    let (rc, _, err) = run(&["--policy-dir", d, "-p", "no_such_param=1"]);
    assert_eq!(rc, 2);
    assert!(
        err.contains("no_such_param") && err.contains("unknown"),
        "{err}"
    );
    let (rc, _, err) = run(&[]);
    assert_eq!(rc, 2);
    assert!(err.contains("policy_dir"), "{err}");
}

#[test]
fn bad_environment_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_synthetic_policy(dir.path(), 2);
    let out = Command::new(env!("CARGO_BIN_EXE_policy_node"))
        .args(["--policy-dir", dir.path().to_str().unwrap(), "--check"])
        .env("ROS_DOMAIN_ID", "999")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ROS_DOMAIN_ID"));
    let out = Command::new(env!("CARGO_BIN_EXE_policy_node"))
        .args(["--policy-dir", dir.path().to_str().unwrap(), "--check"])
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "EVERYWHERE")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ROS_AUTOMATIC_DISCOVERY_RANGE"));
}
