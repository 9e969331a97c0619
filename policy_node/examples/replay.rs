//! Offline replay of a lockstep input sequence through the library, exactly as the node's
//! lockstep loop feeds it (used by `tests/test_node_dds.py` to check that the node publishes the
//! library's output). Reads JSON on stdin, writes one JSON line per tick on stdout:
//! `{"policy_dir": "...", "params": ["name=value", ...],
//!   "steps": [{"stamp": [sec, nanosec], "cmd": [vx, vy, wz] | null,
//!              "names": [...], "position": [...], "velocity": [...],
//!              "orientation": [x, y, z, w], "gyro": [x, y, z]}, ...]}`

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::{Quaternion, Vector3};
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::config::NodeConfig;
use policy_node::contract::Policy;
use policy_node::tick::Controller;
use serde::Deserialize;
use std::io::Read;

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
    let policy = Policy::load(std::path::Path::new(&inp.policy_dir))?;
    let safety = cfg.safety(&policy.contract);
    let mut ctl = Controller::new(policy, safety, cfg.command());
    let mut lock_now = 0.0f64;
    for s in &inp.steps {
        let stamp = Time {
            sec: s.stamp.0,
            nanosec: s.stamp.1,
        };
        let t = stamp.as_secs_f64();
        if let Some(c) = s.cmd {
            let _ = ctl.on_command(c, lock_now);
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
        lock_now = lock_now.max(t);
        let _ = ctl.on_joint_state(&js, t);
        let _ = ctl.on_imu(&imu, t);
        let r = ctl.tick(t);
        let line = serde_json::json!({
            "stamp": [stamp.sec, stamp.nanosec],
            "mode": r.mode,
            "targets": ctl.targets(),
            "policy_ran": r.policy_ran,
            "action": if r.policy_ran { Some(ctl.action()) } else { None },
            "observation": if r.policy_ran { Some(ctl.observation()) } else { None },
        });
        println!("{line}");
    }
    Ok(())
}
