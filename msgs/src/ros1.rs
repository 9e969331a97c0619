//! The same messages as ROS 1 (Kinetic … Noetic) speaks them over TCPROS, and the conversions
//! between them and the ROS 2 structs the node works with.
//!
//! The ROS 1 types are generated at compile time by roslibrust's code generator from the `.msg`
//! files in `msgs/ros1/` (copied from Debian's packages), with their md5sums and full
//! definitions; `tests/ros1_golden.rs` holds both, and the serialised bytes, to Debian's genpy.
//! What differs from ROS 2 is small: a `Header` has a `seq`, time is `secs`/`nsecs`.

/// The generated ROS 1 types: `ros1::types::sensor_msgs::JointState`, ….
#[allow(clippy::all, missing_docs, non_snake_case, dead_code, unused_imports)]
pub mod types {
    // the path is relative to the workspace root, where cargo runs the compiler
    roslibrust::generate_ros_types!("msgs/ros1");
}

use crate::{builtin_interfaces as bi, geometry_msgs as g, nav_msgs as n, rosgraph_msgs as r};
use crate::{sensor_msgs as s, std_msgs as sm, trajectory_msgs as t};
use types::{
    geometry_msgs as g1, nav_msgs as n1, rosgraph_msgs as r1, sensor_msgs as s1, std_msgs as sm1,
    trajectory_msgs as t1,
};

type Time1 = roslibrust::codegen::integral_types::Time;
type Duration1 = roslibrust::codegen::integral_types::Duration;

/// ROS 1 time on the wire is two u32; roslibrust holds them as i32 (the same bits).
fn time_in(t: &Time1) -> bi::Time {
    bi::Time {
        sec: t.secs,
        nanosec: t.nsecs as u32,
    }
}

fn time_out(t: &bi::Time) -> Time1 {
    Time1 {
        secs: t.sec,
        nsecs: t.nanosec as i32,
    }
}

fn duration_out(d: &bi::Duration) -> Duration1 {
    Duration1 {
        sec: d.sec,
        nsec: d.nanosec as i32,
    }
}

fn header_in(h: &sm1::Header) -> sm::Header {
    sm::Header {
        stamp: time_in(&h.stamp),
        frame_id: h.frame_id.clone(),
    }
}

/// A ROS 2 header as ROS 1's, numbered `seq` (ROS 1 publishers count their messages).
pub fn header_out(h: &sm::Header, seq: u32) -> sm1::Header {
    sm1::Header {
        seq,
        stamp: time_out(&h.stamp),
        frame_id: h.frame_id.clone(),
    }
}

fn vector3(v: &g1::Vector3) -> g::Vector3 {
    g::Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn twist(t: &g1::Twist) -> g::Twist {
    g::Twist {
        linear: vector3(&t.linear),
        angular: vector3(&t.angular),
    }
}

fn array<const N: usize>(v: &[f64]) -> [f64; N] {
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = *x;
    }
    out
}

/// Incoming messages: ROS 1 → the node's (ROS 2) structs.
pub mod incoming {
    use super::*;

    pub fn clock(m: &r1::Clock) -> r::Clock {
        r::Clock {
            clock: time_in(&m.clock),
        }
    }

    pub fn string(m: &sm1::String) -> sm::String {
        sm::String {
            data: m.data.clone(),
        }
    }

    pub fn bool(m: &sm1::Bool) -> sm::Bool {
        sm::Bool { data: m.data }
    }

    pub fn twist(m: &g1::Twist) -> g::Twist {
        super::twist(m)
    }

    pub fn twist_stamped(m: &g1::TwistStamped) -> g::TwistStamped {
        g::TwistStamped {
            header: header_in(&m.header),
            twist: super::twist(&m.twist),
        }
    }

    pub fn joint_state(m: &s1::JointState) -> s::JointState {
        s::JointState {
            header: header_in(&m.header),
            name: m.name.clone(),
            position: m.position.clone(),
            velocity: m.velocity.clone(),
            effort: m.effort.clone(),
        }
    }

    pub fn imu(m: &s1::Imu) -> s::Imu {
        let q = &m.orientation;
        s::Imu {
            header: header_in(&m.header),
            orientation: g::Quaternion {
                x: q.x,
                y: q.y,
                z: q.z,
                w: q.w,
            },
            orientation_covariance: array(&m.orientation_covariance[..]),
            angular_velocity: vector3(&m.angular_velocity),
            angular_velocity_covariance: array(&m.angular_velocity_covariance[..]),
            linear_acceleration: vector3(&m.linear_acceleration),
            linear_acceleration_covariance: array(&m.linear_acceleration_covariance[..]),
        }
    }

    pub fn odometry(m: &n1::Odometry) -> n::Odometry {
        let p = &m.pose.pose;
        n::Odometry {
            header: header_in(&m.header),
            child_frame_id: m.child_frame_id.clone(),
            pose: g::PoseWithCovariance {
                pose: g::Pose {
                    position: g::Point {
                        x: p.position.x,
                        y: p.position.y,
                        z: p.position.z,
                    },
                    orientation: g::Quaternion {
                        x: p.orientation.x,
                        y: p.orientation.y,
                        z: p.orientation.z,
                        w: p.orientation.w,
                    },
                },
                covariance: array(&m.pose.covariance[..]),
            },
            twist: g::TwistWithCovariance {
                twist: super::twist(&m.twist.twist),
                covariance: array(&m.twist.covariance[..]),
            },
        }
    }
}

/// Outgoing messages: the node's (ROS 2) structs → ROS 1; headers numbered `seq`.
pub mod outgoing {
    use super::*;

    pub fn joint_state(m: &s::JointState, seq: u32) -> s1::JointState {
        s1::JointState {
            header: header_out(&m.header, seq),
            name: m.name.clone(),
            position: m.position.clone(),
            velocity: m.velocity.clone(),
            effort: m.effort.clone(),
        }
    }

    pub fn joint_trajectory(m: &t::JointTrajectory, seq: u32) -> t1::JointTrajectory {
        t1::JointTrajectory {
            header: header_out(&m.header, seq),
            joint_names: m.joint_names.clone(),
            points: m
                .points
                .iter()
                .map(|p| t1::JointTrajectoryPoint {
                    positions: p.positions.clone(),
                    velocities: p.velocities.clone(),
                    accelerations: p.accelerations.clone(),
                    effort: p.effort.clone(),
                    time_from_start: duration_out(&p.time_from_start),
                })
                .collect(),
        }
    }

    fn layout(l: &sm::MultiArrayLayout) -> sm1::MultiArrayLayout {
        sm1::MultiArrayLayout {
            dim: l
                .dim
                .iter()
                .map(|d| sm1::MultiArrayDimension {
                    label: d.label.clone(),
                    size: d.size,
                    stride: d.stride,
                })
                .collect(),
            data_offset: l.data_offset,
        }
    }

    pub fn float64_array(m: &sm::Float64MultiArray) -> sm1::Float64MultiArray {
        sm1::Float64MultiArray {
            layout: layout(&m.layout),
            data: m.data.clone(),
        }
    }

    pub fn float32_array(m: &sm::Float32MultiArray) -> sm1::Float32MultiArray {
        sm1::Float32MultiArray {
            layout: layout(&m.layout),
            data: m.data.clone(),
        }
    }

    pub fn string(m: &sm::String) -> sm1::String {
        sm1::String {
            data: m.data.clone(),
        }
    }
}
