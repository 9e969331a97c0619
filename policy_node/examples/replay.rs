//! Offline replay of a lockstep input sequence through the library, with the node's own
//! lockstep pieces: the controller clock on sensor stamps, the [`Inbox`] that feeds messages
//! in, and the [`Lockstep`] decision (used by `tests/test_node_dds.py` to check that the node
//! publishes the library's output). Reads JSON on stdin, writes one JSON line per answer on
//! stdout (`"repeated": true` for a re-sent tick answered again):
//! `{"policy_dir": "...", "params": ["name=value", ...],
//!   "steps": [{"stamp": [sec, nanosec], "cmd": [vx, vy, wz] | null,
//!              "names": [...], "position": [...], "velocity": [...],
//!              "orientation": [x, y, z, w], "gyro": [x, y, z]}, ...]}`

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::{Quaternion, Twist, Vector3};
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::runtime::builder;
use policy_node::runtime::clock::{ControllerClock, Source};
use policy_node::runtime::config::NodeConfig;
use policy_node::runtime::inbox::Inbox;
use policy_node::runtime::schedule::{Decision, Lockstep, SensorState};
use serde::Deserialize;
use std::io::Read;
use std::time::Instant;

#[derive(Deserialize)]
struct Input {
    policy_dir: String,
    params: Vec<String>,
    steps: Vec<Step>,
}

#[derive(Deserialize)]
struct Step {
    stamp: (i32, u32),
    cmd: Option<[f64; 3]>,
    names: Vec<String>,
    position: Vec<f64>,
    velocity: Vec<f64>,
    orientation: [f64; 4],
    gyro: [f64; 3],
}

fn main() -> anyhow::Result<()> {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text)?;
    let inp: Input = serde_json::from_str(&text)?;
    let mut cfg = NodeConfig {
        policy_dir: inp.policy_dir.clone(),
        ..Default::default()
    };
    for p in &inp.params {
        cfg.apply_override(p)?;
    }
    // as the node builds it: the one builder (robot model, IMU mount and its check, rate limit)
    let cwd = std::env::current_dir()?;
    let mut ctl = builder::build(&cfg, &cwd)?;
    // Lockstep time is the sensor stamps': the instants passed below do not matter.
    let at = Instant::now();
    let mut clock = ControllerClock::new(Source::SensorStamps, cfg.safety.sensor_timeout_s, at);
    let mut lockstep = Lockstep::new(cfg.safety.sensor_timeout_s);
    for s in &inp.steps {
        let stamp = Time {
            sec: s.stamp.0,
            nanosec: s.stamp.1,
        };
        let mut inbox = Inbox::new(&mut ctl, &mut clock, lockstep.answered());
        if let Some([x, y, wz]) = s.cmd {
            let mut twist = Twist::default();
            (twist.linear.x, twist.linear.y, twist.angular.z) = (x, y, wz);
            let _ = inbox.command(&twist, at);
        }
        let mut js = JointState {
            name: s.names.clone(),
            position: s.position.clone(),
            velocity: s.velocity.clone(),
            ..Default::default()
        };
        js.header.stamp = stamp;
        let [x, y, z, w] = s.orientation;
        let mut imu = Imu {
            orientation: Quaternion { x, y, z, w },
            ..Default::default()
        };
        imu.angular_velocity = Vector3 {
            x: s.gyro[0],
            y: s.gyro[1],
            z: s.gyro[2],
        };
        imu.header.stamp = stamp;
        let _ = inbox.joint_state(&js, at);
        let _ = inbox.imu(&imu, at);
        let seen = inbox.seen;
        let (stamp, report) = match lockstep.decide(SensorState::of(&ctl), seen) {
            Decision::Tick { now, stamp } => (stamp, Some(ctl.tick(now))),
            Decision::Repeat { stamp } => (stamp, None),
            Decision::Wait => continue,
        };
        let ran = report.as_ref().is_some_and(|r| r.policy_ran);
        let line = serde_json::json!({
            "stamp": [stamp.sec, stamp.nanosec],
            "mode": ctl.mode(),
            "targets": ctl.targets(),
            "policy_ran": ran,
            "repeated": report.is_none(),
            "action": if ran { Some(ctl.action()) } else { None },
            "observation": if ran { Some(ctl.observation()) } else { None },
        });
        println!("{line}");
    }
    Ok(())
}
