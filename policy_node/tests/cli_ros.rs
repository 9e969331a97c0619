//! The binary's ROS command line and robot checks (issue 17), all with `--check` (no DDS).

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_policy_node"))
        .args(args)
        .current_dir(repo())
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

/// The issue's line, `--check` after the ROS arguments as written there.
#[test]
fn issue_command_line_prints_the_resolved_topics() {
    let (rc, out, err) = run(&[
        "--ros-args",
        "-p",
        "policy_dir:=weights/reemc_walk_v1",
        "-r",
        "/imu/data:=/base_imu",
        "-r",
        "__ns:=/reemc",
        "--check",
    ]);
    assert_eq!(rc, 0, "{err}");
    assert!(out.contains("policy ok: reemc_walk_v1"), "{out}");
    assert!(out.contains("node: /reemc/policy_node"), "{out}");
    assert!(
        out.lines()
            .any(|l| l.starts_with("in  /base_imu ") && l.contains("sensor_msgs/Imu")),
        "{out}"
    );
    assert!(out.contains("/joint_states"), "absolute names stay: {out}");
    assert!(err.contains("--check inside --ros-args"), "{err}");
    // The same, ended with `--` as rcl wants: no warning.
    let (rc, _, err) = run(&[
        "--ros-args",
        "-p",
        "policy_dir:=weights/reemc_walk_v1",
        "--",
        "--check",
    ]);
    assert_eq!(rc, 0, "{err}");
    assert!(!err.contains("inside --ros-args"), "{err}");
}

#[test]
fn wrong_ros_arguments_are_named() {
    for (args, named) in [
        (
            &["--ros-args", "-r", "/imu/data:=/b ar", "--", "--check"][..],
            "/imu/data:=/b ar",
        ),
        (
            &["--ros-args", "--remapp", "a:=b", "--", "--check"],
            "--remapp",
        ),
        (&["--ros-args", "-p", "nope:=1", "--", "--check"], "nope"),
        (
            &["--ros-args", "-p", "stand_ramp_s:=fast", "--", "--check"],
            "stand_ramp_s",
        ),
        (
            &["--ros-args", "-r", "__ns:=relative", "--", "--check"],
            "__ns:=relative",
        ),
        (&["--check", "--ros-args", "-p"], "-p"),
        (
            &[
                "--ros-args",
                "--params-file",
                "/nonexistent.yaml",
                "--",
                "--check",
            ],
            "/nonexistent.yaml",
        ),
    ] {
        let mut a = vec!["--policy-dir", "weights/reemc_walk_v1"];
        a.extend_from_slice(args);
        let (rc, _, err) = run(&a);
        assert_eq!(rc, 2, "{args:?}: {err}");
        assert!(err.contains(named), "{args:?} should name {named}: {err}");
    }
    // A ROS params file's OS error is printed once.
    let (_, _, err) = run(&[
        "--ros-args",
        "--params-file",
        "/nonexistent.yaml",
        "--",
        "--check",
    ]);
    assert_eq!(err.matches("os error").count(), 1, "{err}");
}

#[test]
fn help_shows_both_command_lines() {
    let (rc, out, _) = run(&["--help"]);
    assert_eq!(rc, 0);
    for s in [
        "--policy-dir",
        "--params-file",
        "--ros-args",
        "-r, --remap",
        "__ns:=",
        "reemc_pal.yaml",
    ] {
        assert!(out.contains(s), "--help lacks {s}: {out}");
    }
}

/// The PAL profile: PAL's topics and both leg controllers, resolved.
#[test]
fn pal_profile_checks_and_lists_the_controllers() {
    let (rc, out, err) = run(&[
        "--check",
        "--ros-args",
        "--params-file",
        "policy_node/config/reemc_pal.yaml",
    ]);
    assert_eq!(rc, 0, "{err}");
    for s in [
        "/base_imu",
        "/joint_states",
        "/policy/estop",
        "/left_leg_controller/command",
        "/right_leg_controller/command",
        "trajectory_msgs/JointTrajectory",
    ] {
        assert!(out.contains(s), "{s} missing: {out}");
    }
}

/// A contract whose fourth joint was renamed keeps the MJCF hash; with the model at hand the
/// joint set is checked against the MJCF's actuated joints too.
#[test]
fn mjcf_path_checks_the_joint_set() {
    let dir = tempfile::tempdir().unwrap();
    let src = repo().join("weights/reemc_walk_v1");
    for f in ["policy.json", "policy.safetensors"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    // the model v1 was trained on (its contract names it; reemc.xml adds leg collisions)
    let mjcf = repo().join("sim_bridge/sim_bridge/model/reemc_feet_only.xml");
    let p_mjcf = format!("mjcf_path={}", mjcf.display());
    let d = dir.path().to_str().unwrap();
    let (rc, out, err) = run(&["--policy-dir", d, "-p", &p_mjcf, "--check"]);
    assert_eq!(rc, 0, "the shipped contract matches its model: {err}");
    assert!(out.contains("policy ok"));
    let path = dir.path().join("policy.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["joints"][3]["name"] = "leg_left_9_joint".into();
    std::fs::write(&path, serde_json::to_string(&json).unwrap()).unwrap();
    let (rc, _, err) = run(&["--policy-dir", d, "-p", &p_mjcf, "--check"]);
    assert_eq!(rc, 2, "{err}");
    assert!(
        err.contains("leg_left_9_joint") && err.contains("actuated"),
        "{err}"
    );
}

/// What `ros2 launch` runs for a launch_ros `Node(name=..., namespace=..., parameters=[{...}],
/// remappings=[...])`: `--ros-args -r __node:=… -r __ns:=… --params-file /tmp/launch_params_…
/// -r from:=to`, the file written by launch_ros as `/**: {ros__parameters: …}` (yaml.dump,
/// nested dicts kept nested).
#[test]
fn launch_ros_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("launch_params_abc123");
    // yaml.dump(..., default_flow_style=False) of the parameters, as launch_ros writes it
    let yaml = r#"/**:
  ros__parameters:
    controller_joints:
      left_leg_controller:
      - leg_left_1_joint
      - leg_left_2_joint
      - leg_left_3_joint
      - leg_left_4_joint
      - leg_left_5_joint
      - leg_left_6_joint
      right_leg_controller:
      - leg_right_1_joint
      - leg_right_2_joint
      - leg_right_3_joint
      - leg_right_4_joint
      - leg_right_5_joint
      - leg_right_6_joint
    imu_mount:
    - 3.141592653589793
    - 0.0
    - 0.0
    policy_dir: weights/reemc_walk_v1
"#;
    std::fs::write(&params, yaml).unwrap();
    let p = params.to_str().unwrap();
    let (rc, out, err) = run(&[
        "--check",
        "--ros-args",
        "-r",
        "__node:=walker",
        "-r",
        "__ns:=/reemc",
        "--params-file",
        p,
        "-r",
        "/imu/data:=/base_imu",
    ]);
    assert_eq!(rc, 0, "{err}");
    assert!(out.contains("node: /reemc/walker"), "{out}");
    assert!(out.contains("/base_imu"), "{out}");
    assert!(out.contains("/left_leg_controller/command"), "{out}");
    assert!(out.contains("/right_leg_controller/command"), "{out}");
}

/// An argument that is not UTF-8 is refused by name, not a panic.
#[test]
fn non_utf8_argument_is_refused() {
    use std::os::unix::ffi::OsStrExt;
    let bad = std::ffi::OsStr::from_bytes(b"--policy-dir=\xff");
    let out = Command::new(env!("CARGO_BIN_EXE_policy_node"))
        .arg(bad)
        .arg("--check")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not valid UTF-8"), "{err}");
}

/// A missing policy folder: the OS error once, not twice.
#[test]
fn missing_policy_folder_os_error_once() {
    let (rc, _, err) = run(&["--policy-dir", "/nonexistent_policy_dir", "--check"]);
    assert_eq!(rc, 2);
    assert!(err.contains("/nonexistent_policy_dir"), "{err}");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
}
