//! Synthetic policies for tests and benchmarks (not used by the node itself).
//!
//! The contract here follows `docs/CONTRACT.md` with REEM-C's leg joints and limits; the weights
//! are random. Tests use it to exercise the loader with good and deliberately broken files
//! without depending on an exported policy.

#![allow(clippy::approx_constant)] // joint limits are data, not π fractions

use crate::core::contract::{Contract, Dense, Weights};
use safetensors::{tensor::TensorView, Dtype};
use serde_json::{json, Value};
use std::path::Path;

/// REEM-C leg joint names in policy order (test data only; the node reads them from the contract).
pub fn leg_joint_names() -> Vec<String> {
    ["left", "right"]
        .iter()
        .flat_map(|s| (1..=6).map(move |i| format!("leg_{s}_{i}_joint")))
        .collect()
}

/// A good `policy.json` as a JSON value.
pub fn contract_json() -> Value {
    // (lower, upper, default, action_scale) per joint, left leg; the right leg mirrors roll/yaw.
    let left = [
        (-0.785398, 0.523599, 0.0, 0.25),
        (-0.261799, 0.523599, 0.0, 0.25),
        (-1.745329, 0.785398, -0.45, 0.5),
        (0.0, 2.617994, 0.9, 0.6),
        (-1.308997, 0.785398, -0.45, 0.4),
        (-0.523599, 0.261799, 0.0, 0.25),
    ];
    let mut joints = Vec::new();
    for (side, names) in ["left", "right"].iter().zip([0, 1]) {
        for (i, (lo, hi, d, s)) in left.iter().enumerate() {
            let (lo, hi) = if names == 1 && matches!(i, 0 | 1 | 5) {
                (-hi, -lo)
            } else {
                (*lo, *hi)
            };
            joints.push(json!({
                "name": format!("leg_{side}_{}_joint", i + 1), "default": d, "lower": lo, "upper": hi,
                "action_scale": s, "kp": 1000.0, "kd": 20.0, "effort_limit": 127.0, "velocity_limit": 2.35
            }));
        }
    }
    json!({
        "format": "reemc-walk-policy",
        "format_version": 1,
        "name": "synthetic",
        "mjcf": {"file": "sim_bridge/sim_bridge/model/reemc.xml", "sha256": "0".repeat(64)},
        "control_period_s": 0.02,
        "joints": joints,
        "action": {"size": 12, "transform": "tanh_mean", "target": "default + action_scale * a, clamped"},
        "gait_clock": {"double_support_s": 0.1, "single_support_s": 0.4, "cycle_s": 1.0,
                       "phase": "…", "schedule": "…", "inputs": ["sin(2*pi*phi)", "cos(2*pi*phi)"]},
        "commands": {"names": ["vx", "vy", "yaw_rate"], "lower": [-0.3, -0.3, -0.5],
                     "upper": [1.0, 0.3, 0.5], "scale": [2.0, 2.0, 0.25]},
        "observation": {
            "size": 45,
            "segments": [
                {"name": "yaw_rate", "size": 1, "scale": [0.25]},
                {"name": "projected_gravity", "size": 3, "scale": [1.0]},
                {"name": "command", "size": 3, "scale": [2.0, 2.0, 0.25]},
                {"name": "joint_pos", "size": 12, "scale": [1.0], "offset": "default"},
                {"name": "joint_vel", "size": 12, "scale": [1.0]},
                {"name": "last_action", "size": 12, "scale": [1.0]},
                {"name": "clock", "size": 2, "scale": [1.0]}
            ],
            "normalizer": {"mean": "obs_mean", "std": "obs_std", "formula": "(obs - mean) / std"}
        },
        "network": {"input_size": 45, "hidden_sizes": [128, 128, 128, 128], "output_size": 12,
                    "activation": "silu",
                    "layers": ["hidden_0", "hidden_1", "hidden_2", "hidden_3", "hidden_4"]},
        "safety_hints": {"min_base_height_m": 0.7, "max_tilt_rad": 0.8}
    })
}

/// The validated synthetic contract.
pub fn synthetic_contract() -> Contract {
    Contract::from_json(
        &contract_json().to_string(),
        Path::new("synthetic/policy.json"),
    )
    .expect("synthetic contract is valid")
}

/// Deterministic pseudo-random numbers in [-1, 1).
#[derive(Debug, Clone)]
pub struct Lcg(pub u64);

impl Lcg {
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// Random weights shaped for `contract` (glorot-ish scale, so activations stay O(1)).
pub fn synthetic_weights(contract: &Contract, seed: u64) -> Weights {
    let mut g = Lcg(seed);
    let mut sizes = vec![contract.input_size];
    sizes.extend(&contract.hidden_sizes);
    sizes.push(contract.output_size);
    let layers = contract
        .layers
        .iter()
        .enumerate()
        .map(|(l, name)| {
            let (i, o) = (sizes[l], sizes[l + 1]);
            let s = (6.0 / (i + o) as f32).sqrt();
            Dense {
                name: name.clone(),
                inputs: i,
                outputs: o,
                kernel: (0..i * o).map(|_| g.next() * s).collect(),
                bias: (0..o).map(|_| g.next() * 0.05).collect(),
            }
        })
        .collect();
    Weights {
        obs_mean: (0..contract.input_size).map(|_| g.next() * 0.1).collect(),
        obs_std: (0..contract.input_size)
            .map(|_| 0.5 + g.next().abs())
            .collect(),
        layers,
    }
}

/// `(name, dtype, shape, little-endian bytes)` for every tensor of `w`.
pub fn tensors_of(w: &Weights) -> Vec<(String, Dtype, Vec<usize>, Vec<u8>)> {
    let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let mut out = vec![
        (
            "obs_mean".to_string(),
            Dtype::F32,
            vec![w.obs_mean.len()],
            le(&w.obs_mean),
        ),
        (
            "obs_std".to_string(),
            Dtype::F32,
            vec![w.obs_std.len()],
            le(&w.obs_std),
        ),
    ];
    for d in &w.layers {
        out.push((
            format!("{}.kernel", d.name),
            Dtype::F32,
            vec![d.inputs, d.outputs],
            le(&d.kernel),
        ));
        out.push((
            format!("{}.bias", d.name),
            Dtype::F32,
            vec![d.outputs],
            le(&d.bias),
        ));
    }
    out
}

/// Serialise tensors to safetensors bytes.
pub fn safetensors_bytes(tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                TensorView::new(*d, s.clone(), b).expect("consistent tensor"),
            )
        })
        .collect();
    safetensors::serialize(views, &None).expect("serialise safetensors")
}

/// Write `policy.json` and `policy.safetensors` into `dir`.
pub fn write_policy_dir(dir: &Path, json: &Value, safetensors: &[u8]) {
    std::fs::write(
        dir.join("policy.json"),
        serde_json::to_vec_pretty(json).unwrap(),
    )
    .unwrap();
    std::fs::write(dir.join("policy.safetensors"), safetensors).unwrap();
}

/// Write a complete good synthetic policy into `dir`.
pub fn write_synthetic_policy(dir: &Path, seed: u64) {
    let json = contract_json();
    let c = synthetic_contract();
    write_policy_dir(
        dir,
        &json,
        &safetensors_bytes(&tensors_of(&synthetic_weights(&c, seed))),
    );
}

/// What every tick benchmark drives: a controller already in WALKING and the sensor messages it
/// is fed. Joint names arrive reversed so the by-name reordering is part of the measured work;
/// the base is pitched slightly so the observation is not trivial; safety ramps are off so the
/// first ticks reach WALKING.
pub struct WalkingFixture {
    pub controller: crate::core::tick::Controller,
    pub joint_state: msgs::sensor_msgs::JointState,
    pub imu: msgs::sensor_msgs::Imu,
    /// controller time (s) of the last tick taken; the next one is `now + 0.02`
    pub now: f64,
}

pub fn walking_fixture(policy: crate::core::contract::Policy) -> WalkingFixture {
    use crate::core::safety::{Mode, SafetyParams};
    use msgs::geometry_msgs::Quaternion;
    use msgs::sensor_msgs::{Imu, JointState};

    let names: Vec<String> = policy
        .contract
        .joint_names()
        .rev()
        .map(String::from)
        .collect();
    let n = names.len();
    let joint_state = JointState {
        name: names,
        position: (0..n).map(|i| 0.01 * i as f64).collect(),
        velocity: vec![0.1; n],
        effort: vec![1.0; n],
        ..Default::default()
    };
    let imu = Imu {
        orientation: Quaternion {
            x: 0.0,
            y: 0.05,
            z: 0.0,
            w: 0.99875,
        },
        ..Default::default()
    };
    let params = SafetyParams {
        stand_ramp_s: 0.0,
        stand_settle_s: 0.0,
        stand_snap_rad: 0.0,
        ..SafetyParams::from_contract(&policy.contract)
    };
    let mut controller = crate::core::tick::Controller::new(
        policy,
        params,
        crate::core::command::CommandParams::default(),
    );
    let mut now = 0.0;
    for _ in 0..3 {
        controller.on_joint_state(&joint_state, now).unwrap();
        controller.on_imu(&imu, now).unwrap();
        controller.tick(now);
        now += 0.02;
    }
    assert_eq!(
        controller.mode(),
        Mode::Walking,
        "the fixture must reach WALKING"
    );
    WalkingFixture {
        controller,
        joint_state,
        imu,
        now,
    }
}

/// The synthetic contract with seeded weights, as a loaded policy.
pub fn synthetic_policy(seed: u64) -> crate::core::contract::Policy {
    let contract = synthetic_contract();
    let weights = synthetic_weights(&contract, seed);
    crate::core::contract::Policy { contract, weights }
}

/// Safety parameters for tick-by-tick tests: short ramps, no stand snap, auto walk.
pub fn quick_safety_params() -> crate::core::safety::SafetyParams {
    crate::core::safety::SafetyParams {
        sensor_timeout_s: 0.1,
        stand_ramp_s: 0.2,
        stand_settle_s: 0.1,
        stand_snap_rad: 0.0,
        auto_walk: true,
        max_tilt_rad: 0.8,
        min_base_height_m: 0.7,
        damping: crate::core::safety::DampingBehavior::Soften,
    }
}
