//! Golden-byte CDR tests: every fixture in `msgs/fixtures/*.bin` was written by Python `rosbags`
//! 0.11.9 (`fixtures/generate.py`). Each test builds the same message by hand, checks that our
//! serialisation is byte-identical, and that decoding the fixture gives the message back.

use msgs::builtin_interfaces::{Duration, Time};
use msgs::cdr::{from_payload, to_payload, CdrError};
use msgs::geometry_msgs::*;
use msgs::nav_msgs::Odometry;
use msgs::rosgraph_msgs::Clock;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::{
    Bool, Float32MultiArray, Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout,
};
use msgs::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use serde::{de::DeserializeOwned, Serialize};
use std::fmt::Debug;
use std::path::PathBuf;

fn fixture(stem: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(format!("{stem}.bin"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("missing fixture {}: {e}", path.display()))
}

fn hex(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("{x:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn golden<M: Serialize + DeserializeOwned + PartialEq + Debug>(stem: &str, msg: M) {
    let want = fixture(stem);
    let got = to_payload(&msg).expect("serialise");
    assert!(
        got == want,
        "{stem}: bytes differ\n ours:    {}\n rosbags: {}",
        hex(&got),
        hex(&want)
    );
    let back: M = from_payload(&want).expect("deserialise fixture");
    assert_eq!(back, msg, "{stem}: decoded fixture differs");
}

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn twist(lx: f64, ly: f64, lz: f64, ax: f64, ay: f64, az: f64) -> Twist {
    Twist {
        linear: v3(lx, ly, lz),
        angular: v3(ax, ay, az),
    }
}

fn leg_joints() -> Vec<String> {
    ["left", "right"]
        .iter()
        .flat_map(|s| (1..=6).map(move |i| format!("leg_{s}_{i}_joint")))
        .collect()
}

#[test]
fn time() {
    golden(
        "time",
        Time {
            sec: 1_700_000_123,
            nanosec: 456_789_012,
        },
    );
    golden(
        "time_negative",
        Time {
            sec: -5,
            nanosec: 999_999_999,
        },
    );
    golden(
        "duration",
        Duration {
            sec: -2,
            nanosec: 500_000_000,
        },
    );
    golden(
        "clock",
        Clock {
            clock: Time {
                sec: 123,
                nanosec: 456,
            },
        },
    );
}

#[test]
fn header_and_string() {
    golden("header", header(12, 340_000_000, "base_link"));
    golden("header_empty_frame", header(0, 0, ""));
    golden(
        "string",
        msgs::std_msgs::String {
            data: r#"{"state":"WALKING","tick":42,"note":"ünïcödé"}"#.into(),
        },
    );
    golden("string_empty", msgs::std_msgs::String::default());
}

#[test]
fn multi_arrays() {
    golden(
        "float64_multi_array",
        Float64MultiArray {
            layout: MultiArrayLayout::vector("joints", 12),
            data: (0..12).map(|i| 0.1 * f64::from(i) - 0.55).collect(),
        },
    );
    golden(
        "float64_multi_array_empty",
        Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![],
                data_offset: 3,
            },
            data: vec![],
        },
    );
    golden(
        "float32_multi_array",
        Float32MultiArray {
            layout: MultiArrayLayout {
                dim: vec![
                    MultiArrayDimension {
                        label: "obs".into(),
                        size: 45,
                        stride: 45,
                    },
                    MultiArrayDimension {
                        label: "x".into(),
                        size: 1,
                        stride: 1,
                    },
                ],
                data_offset: 0,
            },
            data: vec![0.5, -1.25, 3.0, 1e-7, -0.0],
        },
    );
}

#[test]
fn joint_state() {
    golden(
        "joint_state",
        JointState {
            header: header(3, 20_000_000, "a"),
            name: leg_joints(),
            position: (0..12).map(|i| 0.01 * f64::from(i + 1)).collect(),
            velocity: (0..12).map(|i| -0.1 * f64::from(i + 1)).collect(),
            effort: (0..12).map(|i| 1.5 * f64::from(i)).collect(),
        },
    );
    golden(
        "joint_state_names_only",
        JointState {
            header: header(7, 1, ""),
            name: vec!["j1".into(), "joint_two".into()],
            position: vec![1.0, -2.0],
            velocity: vec![],
            effort: vec![],
        },
    );
}

#[test]
fn imu() {
    let mut lin_cov = [0.0; 9];
    for (i, c) in lin_cov.iter_mut().enumerate() {
        *c = i as f64;
    }
    let mut ori_cov = [0.0; 9];
    for (i, c) in ori_cov.iter_mut().enumerate() {
        *c = 0.01 * i as f64;
    }
    let mut gyro_cov = [0.0; 9];
    gyro_cov[0] = -1.0;
    golden(
        "imu",
        Imu {
            header: header(4, 500, "base_link"),
            orientation: Quaternion {
                x: 0.1,
                y: -0.2,
                z: 0.3,
                w: (1.0f64 - 0.14).sqrt(),
            },
            orientation_covariance: ori_cov,
            angular_velocity: v3(0.5, -0.25, 0.125),
            angular_velocity_covariance: gyro_cov,
            linear_acceleration: v3(0.0, 0.1, -9.81),
            linear_acceleration_covariance: lin_cov,
        },
    );
}

#[test]
fn geometry() {
    golden("twist", twist(0.5, -0.1, 0.0, 0.0, 0.0, 0.3));
    golden(
        "twist_stamped",
        TwistStamped {
            header: header(9, 9, "odom"),
            twist: twist(1.0, 0.2, 0.0, 0.0, 0.0, -0.4),
        },
    );
    golden(
        "wrench_stamped",
        WrenchStamped {
            header: header(11, 12, "left_sole_link"),
            wrench: Wrench {
                force: v3(1.0, 2.0, 700.5),
                torque: v3(-3.0, 4.0, 0.5),
            },
        },
    );
}

#[test]
fn odometry() {
    let mut pcov = [0.0; 36];
    let mut tcov = [0.0; 36];
    for i in 0..36 {
        pcov[i] = 0.001 * i as f64;
        tcov[i] = -0.5 * i as f64;
    }
    golden(
        "odometry",
        Odometry {
            header: header(20, 0, "world"),
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: 1.0,
                        y: -0.5,
                        z: 0.82,
                    },
                    orientation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                        w: 1.0,
                    },
                },
                covariance: pcov,
            },
            twist: TwistWithCovariance {
                twist: twist(0.3, 0.0, 0.01, 0.0, 0.0, 0.1),
                covariance: tcov,
            },
        },
    );
}

#[test]
fn bool() {
    golden("bool_true", Bool { data: true });
    golden("bool_false", Bool { data: false });
    // Any byte but 0 or 1 is not a bool: refused, not read as true.
    let mut bad = fixture("bool_true");
    bad[4] = 2;
    assert!(from_payload::<Bool>(&bad).is_err());
}

#[test]
fn joint_trajectory() {
    golden(
        "joint_trajectory",
        JointTrajectory {
            header: header(5, 20_000_000, ""),
            joint_names: leg_joints()[..6].to_vec(),
            points: vec![JointTrajectoryPoint {
                positions: (0..6).map(|i| -0.45 + 0.1 * f64::from(i)).collect(),
                time_from_start: Duration {
                    sec: 0,
                    nanosec: 20_000_000,
                },
                ..Default::default()
            }],
        },
    );
    golden(
        "joint_trajectory_full",
        JointTrajectory {
            header: header(1, 2, "odd"),
            joint_names: vec!["j".into()],
            points: vec![
                JointTrajectoryPoint {
                    positions: vec![1.0],
                    velocities: vec![-0.5],
                    accelerations: vec![0.25],
                    effort: vec![10.0],
                    time_from_start: Duration { sec: 1, nanosec: 5 },
                },
                JointTrajectoryPoint {
                    positions: vec![2.0],
                    time_from_start: Duration {
                        sec: -1,
                        nanosec: 999_999_999,
                    },
                    ..Default::default()
                },
            ],
        },
    );
    golden("joint_trajectory_empty", JointTrajectory::default());
}

/// Every fixture file is used by a test above (a new fixture without a test fails here).
#[test]
fn every_fixture_is_tested() {
    let used = [
        "time",
        "time_negative",
        "duration",
        "clock",
        "header",
        "header_empty_frame",
        "string",
        "string_empty",
        "float64_multi_array",
        "float64_multi_array_empty",
        "float32_multi_array",
        "joint_state",
        "joint_state_names_only",
        "imu",
        "twist",
        "twist_stamped",
        "wrench_stamped",
        "odometry",
        "bool_true",
        "bool_false",
        "joint_trajectory",
        "joint_trajectory_full",
        "joint_trajectory_empty",
    ];
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut found: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "bin").then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    found.sort();
    let mut used: Vec<String> = used.iter().map(|s| s.to_string()).collect();
    used.sort();
    assert_eq!(found, used);
}

#[test]
fn malformed_payloads_are_errors_not_panics() {
    let good = fixture("joint_state");
    assert!(matches!(
        from_payload::<JointState>(&good[..2]),
        Err(CdrError::TooShort(2))
    ));
    assert!(matches!(
        from_payload::<JointState>(&[0x00, 0x07, 0, 0, 1, 2, 3]),
        Err(CdrError::UnsupportedEncapsulation(_))
    ));
    // Every truncation of a valid message is an error, never a panic.
    for n in 4..good.len() - 1 {
        assert!(
            from_payload::<JointState>(&good[..n]).is_err(),
            "truncated to {n}"
        );
    }
    // A sequence length far beyond the payload is an error, not an allocation of gigabytes.
    let mut bad = good.clone();
    // the name sequence length sits after header: stamp(8) + frame len(4) + "a\0"(2) + pad(2)
    let off = 4 + 8 + 4 + 2 + 2;
    assert_eq!(&bad[off..off + 4], &12u32.to_le_bytes());
    bad[off..off + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(from_payload::<JointState>(&bad).is_err());
}

#[test]
fn big_endian_payload_decodes() {
    // Build a BE payload of a Twist by hand: header 00 00 then 6 BE doubles.
    let t = twist(0.5, -0.1, 0.0, 0.0, 0.0, 0.3);
    let mut be = vec![0u8, 0, 0, 0];
    for v in [0.5f64, -0.1, 0.0, 0.0, 0.0, 0.3] {
        be.extend_from_slice(&v.to_be_bytes());
    }
    assert_eq!(from_payload::<Twist>(&be).unwrap(), t);
}
