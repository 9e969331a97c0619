//! The ROS 2 (Jazzy) message types reemc-walk uses, as hand-written serde structs.
//!
//! Fields are declared in `.msg` order, so serde + CDR (RustDDS's `cdr_encoding`) produce the
//! exact bytes a ROS 2 node would: this is locked down by golden-byte tests against fixtures
//! written by an independent implementation (Python `rosbags`, see `fixtures/generate.py`).
//! Fixed-size `.msg` arrays (`float64[9]`) are Rust arrays (no length prefix), unbounded
//! sequences are `Vec`s.
//!
//! Each type also carries its rosbag2 `ros2msg` schema text (the `.msg` definition followed by
//! every dependency) and its Jazzy RIHS01 type hash, for writing bags.

use serde::{Deserialize, Serialize};

pub mod cdr;
mod fixed_array;
pub mod ros1;

/// Facts about one ROS 2 message type.
pub trait RosMessage: Serialize + for<'de> Deserialize<'de> {
    /// ROS package, e.g. `sensor_msgs`.
    const PACKAGE: &'static str;
    /// Type name inside the package, e.g. `JointState`.
    const NAME: &'static str;
    /// rosbag2 "ros2msg" schema text: the definition plus dependencies after `====` separators.
    const DEFINITION: &'static str;

    /// `pkg/msg/Type`, the name used in bags and by `ros2 topic`.
    fn ros_type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// `pkg::msg::dds_::Type_`, the name on the DDS wire.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }

    /// Jazzy RIHS01 type hash (`RIHS01_<hex>`), as computed by `rosbags`.
    fn rihs01() -> Option<&'static str> {
        rihs01(&Self::ros_type_name())
    }
}

const RIHS01_TABLE: &str = include_str!("../msg_defs/rihs01.txt");

/// Look up the RIHS01 hash of a `pkg/msg/Type` name among the types of this crate.
pub fn rihs01(ros_type_name: &str) -> Option<&'static str> {
    RIHS01_TABLE.lines().find_map(|line| {
        let (name, hash) = line.split_once(' ')?;
        (name == ros_type_name).then_some(hash)
    })
}

macro_rules! ros_message {
    ($ty:ty, $pkg:literal, $name:literal) => {
        impl $crate::RosMessage for $ty {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const DEFINITION: &'static str =
                include_str!(concat!("../msg_defs/", $pkg, "/", $name, ".msg"));
        }
    };
}

pub mod builtin_interfaces {
    use super::*;

    /// `builtin_interfaces/Time`. Kept as the raw wire pair so that stamps compare exactly.
    #[derive(
        Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
    )]
    pub struct Time {
        pub sec: i32,
        pub nanosec: u32,
    }

    impl Time {
        pub const ZERO: Time = Time { sec: 0, nanosec: 0 };

        /// From nanoseconds since the epoch; saturates at the `i32` seconds range.
        pub fn from_nanos(nanos: i64) -> Time {
            let sec = nanos.div_euclid(1_000_000_000);
            let nanosec = nanos.rem_euclid(1_000_000_000) as u32;
            match i32::try_from(sec) {
                Ok(sec) => Time { sec, nanosec },
                Err(_) if sec < 0 => Time {
                    sec: i32::MIN,
                    nanosec: 0,
                },
                Err(_) => Time {
                    sec: i32::MAX,
                    nanosec: 999_999_999,
                },
            }
        }

        /// Nanoseconds since the epoch. A `nanosec` field ≥ 1e9 (malformed) is still summed.
        pub fn as_nanos(&self) -> i64 {
            i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
        }

        /// Seconds as `f64`.
        pub fn as_secs_f64(&self) -> f64 {
            f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
        }
    }

    /// `builtin_interfaces/Duration`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
    pub struct Duration {
        pub sec: i32,
        pub nanosec: u32,
    }

    ros_message!(Time, "builtin_interfaces", "Time");
    ros_message!(Duration, "builtin_interfaces", "Duration");
}

pub mod std_msgs {
    use super::*;
    use crate::builtin_interfaces::Time;

    /// `std_msgs/Header`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct Header {
        pub stamp: Time,
        pub frame_id: std::string::String,
    }

    /// `std_msgs/String`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct String {
        pub data: std::string::String,
    }

    /// `std_msgs/MultiArrayDimension`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct MultiArrayDimension {
        pub label: std::string::String,
        pub size: u32,
        pub stride: u32,
    }

    /// `std_msgs/MultiArrayLayout`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct MultiArrayLayout {
        pub dim: Vec<MultiArrayDimension>,
        pub data_offset: u32,
    }

    impl MultiArrayLayout {
        /// A one-dimensional layout of `size` elements named `label`.
        pub fn vector(label: &str, size: usize) -> Self {
            let size = u32::try_from(size).unwrap_or(u32::MAX);
            MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: label.to_owned(),
                    size,
                    stride: size,
                }],
                data_offset: 0,
            }
        }
    }

    /// `std_msgs/Float64MultiArray`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct Float64MultiArray {
        pub layout: MultiArrayLayout,
        pub data: Vec<f64>,
    }

    /// `std_msgs/Float32MultiArray`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct Float32MultiArray {
        pub layout: MultiArrayLayout,
        pub data: Vec<f32>,
    }

    /// `std_msgs/Bool`. CDR encodes it as one byte, 0 or 1.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
    pub struct Bool {
        pub data: bool,
    }

    ros_message!(Header, "std_msgs", "Header");
    ros_message!(Bool, "std_msgs", "Bool");
    ros_message!(String, "std_msgs", "String");
    ros_message!(MultiArrayDimension, "std_msgs", "MultiArrayDimension");
    ros_message!(MultiArrayLayout, "std_msgs", "MultiArrayLayout");
    ros_message!(Float64MultiArray, "std_msgs", "Float64MultiArray");
    ros_message!(Float32MultiArray, "std_msgs", "Float32MultiArray");
}

pub mod geometry_msgs {
    use super::*;
    use crate::std_msgs::Header;

    /// `geometry_msgs/Vector3`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
    pub struct Vector3 {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    /// `geometry_msgs/Point`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
    pub struct Point {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }

    /// `geometry_msgs/Quaternion` (ROS order x, y, z, w). The `.msg` default is the identity.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Quaternion {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }

    impl Default for Quaternion {
        fn default() -> Self {
            Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }
        }
    }

    /// `geometry_msgs/Pose`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
    pub struct Pose {
        pub position: Point,
        pub orientation: Quaternion,
    }

    /// `geometry_msgs/PoseWithCovariance`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct PoseWithCovariance {
        pub pose: Pose,
        #[serde(with = "crate::fixed_array")]
        pub covariance: [f64; 36],
    }

    impl Default for PoseWithCovariance {
        fn default() -> Self {
            PoseWithCovariance {
                pose: Pose::default(),
                covariance: [0.0; 36],
            }
        }
    }

    /// `geometry_msgs/Twist`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
    pub struct Twist {
        pub linear: Vector3,
        pub angular: Vector3,
    }

    /// `geometry_msgs/TwistStamped`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct TwistStamped {
        pub header: Header,
        pub twist: Twist,
    }

    /// `geometry_msgs/TwistWithCovariance`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct TwistWithCovariance {
        pub twist: Twist,
        #[serde(with = "crate::fixed_array")]
        pub covariance: [f64; 36],
    }

    impl Default for TwistWithCovariance {
        fn default() -> Self {
            TwistWithCovariance {
                twist: Twist::default(),
                covariance: [0.0; 36],
            }
        }
    }

    /// `geometry_msgs/Wrench`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
    pub struct Wrench {
        pub force: Vector3,
        pub torque: Vector3,
    }

    /// `geometry_msgs/WrenchStamped`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct WrenchStamped {
        pub header: Header,
        pub wrench: Wrench,
    }

    ros_message!(Vector3, "geometry_msgs", "Vector3");
    ros_message!(Point, "geometry_msgs", "Point");
    ros_message!(Quaternion, "geometry_msgs", "Quaternion");
    ros_message!(Pose, "geometry_msgs", "Pose");
    ros_message!(PoseWithCovariance, "geometry_msgs", "PoseWithCovariance");
    ros_message!(Twist, "geometry_msgs", "Twist");
    ros_message!(TwistStamped, "geometry_msgs", "TwistStamped");
    ros_message!(TwistWithCovariance, "geometry_msgs", "TwistWithCovariance");
    ros_message!(Wrench, "geometry_msgs", "Wrench");
    ros_message!(WrenchStamped, "geometry_msgs", "WrenchStamped");
}

pub mod sensor_msgs {
    use super::*;
    use crate::geometry_msgs::{Quaternion, Vector3};
    use crate::std_msgs::Header;

    /// `sensor_msgs/JointState`. Arrays are parallel to `name`; any may be empty.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct JointState {
        pub header: Header,
        pub name: Vec<String>,
        pub position: Vec<f64>,
        pub velocity: Vec<f64>,
        pub effort: Vec<f64>,
    }

    /// `sensor_msgs/Imu`. Covariance element 0 = -1 means "not provided".
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct Imu {
        pub header: Header,
        pub orientation: Quaternion,
        pub orientation_covariance: [f64; 9],
        pub angular_velocity: Vector3,
        pub angular_velocity_covariance: [f64; 9],
        pub linear_acceleration: Vector3,
        pub linear_acceleration_covariance: [f64; 9],
    }

    impl Default for Imu {
        fn default() -> Self {
            Imu {
                header: Header::default(),
                orientation: Quaternion::default(),
                orientation_covariance: [0.0; 9],
                angular_velocity: Vector3::default(),
                angular_velocity_covariance: [0.0; 9],
                linear_acceleration: Vector3::default(),
                linear_acceleration_covariance: [0.0; 9],
            }
        }
    }

    ros_message!(JointState, "sensor_msgs", "JointState");
    ros_message!(Imu, "sensor_msgs", "Imu");
}

pub mod nav_msgs {
    use super::*;
    use crate::geometry_msgs::{PoseWithCovariance, TwistWithCovariance};
    use crate::std_msgs::Header;

    /// `nav_msgs/Odometry`.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct Odometry {
        pub header: Header,
        pub child_frame_id: String,
        pub pose: PoseWithCovariance,
        pub twist: TwistWithCovariance,
    }

    ros_message!(Odometry, "nav_msgs", "Odometry");
}

pub mod rosgraph_msgs {
    use super::*;
    use crate::builtin_interfaces::Time;

    /// `rosgraph_msgs/Clock`.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
    pub struct Clock {
        pub clock: Time,
    }

    ros_message!(Clock, "rosgraph_msgs", "Clock");
}

pub mod trajectory_msgs {
    use super::*;
    use crate::builtin_interfaces::Duration;
    use crate::std_msgs::Header;

    /// `trajectory_msgs/JointTrajectoryPoint`. Arrays are parallel to the trajectory's
    /// `joint_names`; any may be empty (a position controller reads `positions` only).
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct JointTrajectoryPoint {
        pub positions: Vec<f64>,
        pub velocities: Vec<f64>,
        pub accelerations: Vec<f64>,
        pub effort: Vec<f64>,
        pub time_from_start: Duration,
    }

    /// `trajectory_msgs/JointTrajectory`. A zero header stamp means "start now" to ros_control's
    /// JointTrajectoryController.
    #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
    pub struct JointTrajectory {
        pub header: Header,
        pub joint_names: Vec<String>,
        pub points: Vec<JointTrajectoryPoint>,
    }

    ros_message!(
        JointTrajectoryPoint,
        "trajectory_msgs",
        "JointTrajectoryPoint"
    );
    ros_message!(JointTrajectory, "trajectory_msgs", "JointTrajectory");
}

#[cfg(test)]
mod tests {
    use super::builtin_interfaces::Time;
    use super::*;

    #[test]
    fn time_nanos_round_trip() {
        for n in [
            0i64,
            1,
            999_999_999,
            1_000_000_000,
            -1,
            -1_000_000_001,
            1_700_000_000_123_456_789,
        ] {
            assert_eq!(Time::from_nanos(n).as_nanos(), n, "{n}");
        }
        assert_eq!(
            Time::from_nanos(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
        assert_eq!(Time::from_nanos(i64::MAX).sec, i32::MAX);
        assert_eq!(Time::from_nanos(i64::MIN).sec, i32::MIN);
        assert!(
            (Time {
                sec: 2,
                nanosec: 500_000_000
            }
            .as_secs_f64()
                - 2.5)
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn names_and_hashes() {
        assert_eq!(
            sensor_msgs::JointState::ros_type_name(),
            "sensor_msgs/msg/JointState"
        );
        assert_eq!(
            sensor_msgs::JointState::dds_type_name(),
            "sensor_msgs::msg::dds_::JointState_"
        );
        assert_eq!(
            sensor_msgs::JointState::rihs01(),
            Some("RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e")
        );
        assert_eq!(rihs01("nope/msg/Nope"), None);
        assert!(sensor_msgs::JointState::DEFINITION.starts_with("std_msgs/Header header\n"));
        assert!(sensor_msgs::JointState::DEFINITION.contains("\nMSG: builtin_interfaces/Time\n"));
        assert!(nav_msgs::Odometry::DEFINITION.contains("MSG: geometry_msgs/TwistWithCovariance"));
    }

    /// Every type of the crate has a hash in the table and a definition that is not empty.
    #[test]
    fn every_type_has_schema_and_hash() {
        fn check<M: RosMessage>() {
            assert!(M::rihs01().is_some(), "{}", M::ros_type_name());
            assert!(!M::DEFINITION.trim().is_empty(), "{}", M::ros_type_name());
        }
        check::<builtin_interfaces::Time>();
        check::<builtin_interfaces::Duration>();
        check::<std_msgs::Header>();
        check::<std_msgs::String>();
        check::<std_msgs::MultiArrayDimension>();
        check::<std_msgs::MultiArrayLayout>();
        check::<std_msgs::Float64MultiArray>();
        check::<std_msgs::Float32MultiArray>();
        check::<sensor_msgs::JointState>();
        check::<sensor_msgs::Imu>();
        check::<geometry_msgs::Vector3>();
        check::<geometry_msgs::Point>();
        check::<geometry_msgs::Quaternion>();
        check::<geometry_msgs::Pose>();
        check::<geometry_msgs::PoseWithCovariance>();
        check::<geometry_msgs::Twist>();
        check::<geometry_msgs::TwistStamped>();
        check::<geometry_msgs::TwistWithCovariance>();
        check::<geometry_msgs::Wrench>();
        check::<geometry_msgs::WrenchStamped>();
        check::<nav_msgs::Odometry>();
        check::<rosgraph_msgs::Clock>();
        check::<std_msgs::Bool>();
        check::<trajectory_msgs::JointTrajectoryPoint>();
        check::<trajectory_msgs::JointTrajectory>();
    }

    /// Hashes of the types added for PAL's interfaces, as published by ROS 2 Jazzy (`ros2
    /// interface` / rosbags 0.11.9).
    #[test]
    fn pal_interface_hashes() {
        assert_eq!(
            trajectory_msgs::JointTrajectory::rihs01(),
            Some("RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e")
        );
        assert_eq!(
            std_msgs::Bool::rihs01(),
            Some("RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9")
        );
        assert!(trajectory_msgs::JointTrajectory::DEFINITION
            .contains("MSG: trajectory_msgs/JointTrajectoryPoint\n"));
        assert!(trajectory_msgs::JointTrajectory::DEFINITION
            .contains("MSG: builtin_interfaces/Duration\n"));
    }
}
