//! The ROS 1 types (`msgs::ros1`, generated from `msgs/ros1/*.msg`) against Debian's genpy:
//! each type's md5sum (what a TCPROS connection is refused on) and the serialised bytes of
//! the examples in `ros1_golden.json` (written by `ros1_golden.py` from genpy's classes),
//! and the node's conversions to its ROS 2 structs and back keep every byte.

use msgs::ros1::types::{
    geometry_msgs as g1, nav_msgs as n1, rosgraph_msgs as r1, sensor_msgs as s1, std_msgs as sm1,
    trajectory_msgs as t1,
};
use msgs::ros1::{incoming, outgoing};
use roslibrust::RosMessageType;
use serde_json::Value;

fn golden() -> Value {
    let text = include_str!("ros1_golden.json");
    serde_json::from_str(text).expect("ros1_golden.json")
}

fn unhex(h: &str) -> Vec<u8> {
    (0..h.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap())
        .collect()
}

/// The JSON writes every time and duration as `{secs, nsecs}`; roslibrust's duration is
/// `{sec, nsec}` (its time is `{secs, nsecs}`).
fn durations_as_roslibrust(v: &mut Value) {
    match v {
        Value::Object(m) => {
            for (k, x) in m.iter_mut() {
                if k == "time_from_start" {
                    if let Value::Object(d) = x {
                        let secs = d.remove("secs").unwrap_or_default();
                        let nsecs = d.remove("nsecs").unwrap_or_default();
                        d.insert("sec".into(), secs);
                        d.insert("nsec".into(), nsecs);
                    }
                } else {
                    durations_as_roslibrust(x);
                }
            }
        }
        Value::Array(a) => a.iter_mut().for_each(durations_as_roslibrust),
        _ => {}
    }
}

/// `T`'s md5sum is genpy's, and every example serialises to genpy's bytes and back.
fn check<T: RosMessageType + PartialEq>(g: &Value) -> Vec<T> {
    let name = T::DESCRIPTION.ros_type_name;
    let entry = &g["types"][name];
    assert!(entry.is_object(), "{name} is not in ros1_golden.json");
    assert_eq!(
        T::DESCRIPTION.md5sum,
        entry["md5sum"].as_str().unwrap(),
        "{name}: md5sum"
    );
    let mut out = Vec::new();
    for ex in entry["examples"].as_array().unwrap() {
        let mut value = ex["value"].clone();
        durations_as_roslibrust(&mut value);
        let m: T = serde_json::from_value(value).unwrap_or_else(|e| panic!("{name}: {e}"));
        let bytes = roslibrust_serde_rosmsg::to_vec(&m).unwrap();
        // to_vec frames the message with its length, as TCPROS does; genpy's bytes are bare
        let want = unhex(ex["hex"].as_str().unwrap());
        assert_eq!(&bytes[4..], &want[..], "{name} {}: bytes", ex["name"]);
        assert_eq!(
            u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize,
            want.len()
        );
        let back: T = roslibrust_serde_rosmsg::from_slice(&bytes).unwrap();
        assert!(back == m, "{name}: read back");
        out.push(m);
    }
    out
}

fn bytes<T: serde::Serialize>(m: &T) -> Vec<u8> {
    roslibrust_serde_rosmsg::to_vec(m).unwrap()
}

#[test]
fn every_type_matches_genpy() {
    let g = golden();
    let n = g["types"].as_object().unwrap().len();
    // the node's twelve and what they include
    check::<sm1::Header>(&g);
    check::<sm1::String>(&g);
    check::<sm1::Bool>(&g);
    check::<sm1::MultiArrayDimension>(&g);
    check::<sm1::MultiArrayLayout>(&g);
    check::<sm1::Float64MultiArray>(&g);
    check::<sm1::Float32MultiArray>(&g);
    check::<g1::Vector3>(&g);
    check::<g1::Point>(&g);
    check::<g1::Quaternion>(&g);
    check::<g1::Pose>(&g);
    check::<g1::PoseWithCovariance>(&g);
    check::<g1::Twist>(&g);
    check::<g1::TwistStamped>(&g);
    check::<g1::TwistWithCovariance>(&g);
    check::<s1::JointState>(&g);
    check::<s1::Imu>(&g);
    check::<n1::Odometry>(&g);
    check::<r1::Clock>(&g);
    check::<r1::Log>(&g);
    check::<t1::JointTrajectoryPoint>(&g);
    check::<t1::JointTrajectory>(&g);
    assert_eq!(n, 22, "a type in ros1_golden.json is not checked here");
}

#[test]
fn the_nodes_conversions_keep_every_byte() {
    let g = golden();
    // in: ROS 1 -> the node's struct -> ROS 1 again (outgoing numbers headers by seq)
    for m in check::<s1::JointState>(&g) {
        let back = outgoing::joint_state(&incoming::joint_state(&m), m.header.seq);
        assert_eq!(bytes(&back), bytes(&m));
    }
    for m in check::<t1::JointTrajectory>(&g) {
        // the node's structs have no incoming trajectory; build it from the ROS 1 one
        let two = msgs::trajectory_msgs::JointTrajectory {
            header: msgs::std_msgs::Header {
                stamp: msgs::builtin_interfaces::Time {
                    sec: m.header.stamp.secs,
                    nanosec: m.header.stamp.nsecs as u32,
                },
                frame_id: m.header.frame_id.clone(),
            },
            joint_names: m.joint_names.clone(),
            points: m
                .points
                .iter()
                .map(|p| msgs::trajectory_msgs::JointTrajectoryPoint {
                    positions: p.positions.clone(),
                    velocities: p.velocities.clone(),
                    accelerations: p.accelerations.clone(),
                    effort: p.effort.clone(),
                    time_from_start: msgs::builtin_interfaces::Duration {
                        sec: p.time_from_start.sec,
                        nanosec: p.time_from_start.nsec as u32,
                    },
                })
                .collect(),
        };
        let back = outgoing::joint_trajectory(&two, m.header.seq);
        assert_eq!(bytes(&back), bytes(&m));
    }
    // the inputs: every field lands where the ROS 2 struct has it
    for m in check::<s1::Imu>(&g) {
        let two = incoming::imu(&m);
        assert_eq!(two.header.stamp.sec, m.header.stamp.secs);
        assert_eq!(two.header.frame_id, m.header.frame_id);
        assert_eq!(two.orientation.w, m.orientation.w);
        assert_eq!(two.angular_velocity.z, m.angular_velocity.z);
        assert_eq!(
            two.linear_acceleration_covariance[8],
            m.linear_acceleration_covariance[8]
        );
    }
    for m in check::<n1::Odometry>(&g) {
        let two = incoming::odometry(&m);
        assert_eq!(two.pose.pose.position.z, m.pose.pose.position.z);
        assert_eq!(two.twist.covariance[35], m.twist.covariance[35]);
    }
    for m in check::<g1::TwistStamped>(&g) {
        let two = incoming::twist_stamped(&m);
        assert_eq!(two.twist.angular.z, m.twist.angular.z);
        assert_eq!(two.header.stamp.nanosec, m.header.stamp.nsecs as u32);
    }
    for m in check::<r1::Clock>(&g) {
        assert_eq!(incoming::clock(&m).clock.nanosec, m.clock.nsecs as u32);
    }
    for m in check::<sm1::Float32MultiArray>(&g) {
        let two = msgs::std_msgs::Float32MultiArray {
            layout: msgs::std_msgs::MultiArrayLayout {
                dim: m
                    .layout
                    .dim
                    .iter()
                    .map(|d| msgs::std_msgs::MultiArrayDimension {
                        label: d.label.clone(),
                        size: d.size,
                        stride: d.stride,
                    })
                    .collect(),
                data_offset: m.layout.data_offset,
            },
            data: m.data.clone(),
        };
        assert_eq!(bytes(&outgoing::float32_array(&two)), bytes(&m));
    }
}
