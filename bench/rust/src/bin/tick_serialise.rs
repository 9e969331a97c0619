//! A whole WALKING control tick of the node, including the CDR work the node's DDS layer does
//! around it (the library benches in policy_node stop at `tick`):
//!
//! * `tick`: `on_joint_state` + `on_imu` + `tick` (observation, MLP, targets, clamps, safety) —
//!   the same as `policy_node/examples/latency.rs`, measured again here as the reference;
//! * `tick_serialise`: + build the `/joint_commands` JointState and encode it to CDR;
//! * `decode_tick_serialise_all`: decode the incoming JointState and Imu CDR payloads, the tick,
//!   and encode every per-tick output (`/joint_commands`, `/policy/observation`, `/policy/action`).
//!
//! Each iteration is timed on its own. `tick_serialise --policy weights/random_init --n 200000 --out x.json`

use anyhow::{ensure, Result};
use clap::Parser;
use msgs::builtin_interfaces::Time;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::{Float32MultiArray, Header, MultiArrayLayout};
use policy_node::core::contract::Policy;
use policy_node::core::safety::Mode;
use policy_node::test_support::{walking_fixture, WalkingFixture};
use reemc_bench::{write_samples, Stats};
use serde_json::json;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    #[arg(long)]
    policy: PathBuf,
    #[arg(long, default_value_t = 200_000)]
    n: usize,
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    samples: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq)]
enum Variant {
    Tick,
    TickSerialise,
    Full,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let p = Policy::load(&a.policy)?;
    let out_names: Vec<String> = p.contract.joint_names().map(String::from).collect();
    let WalkingFixture {
        controller: mut ctl,
        joint_state: mut js,
        mut imu,
        mut now,
    } = walking_fixture(p);
    let mut bytes_out = 0usize;
    let mut results = serde_json::Map::new();
    let mut raw: Vec<(&str, Vec<u64>)> = Vec::new();
    for (label, v) in [
        ("tick", Variant::Tick),
        ("tick_serialise", Variant::TickSerialise),
        ("decode_tick_serialise_all", Variant::Full),
    ] {
        let mut t = Vec::with_capacity(a.n);
        for i in 0..a.n + 2000 {
            now += 0.02;
            let stamp = Time::from_nanos((now * 1e9).round() as i64);
            js.header.stamp = stamp;
            imu.header.stamp = stamp;
            js.position[0] = 0.01 * (i % 7) as f64;
            // the wire payloads the DDS layer would hand the node (encoded outside the timing)
            let (js_cdr, imu_cdr) = if v == Variant::Full {
                (msgs::cdr::to_payload(&js)?, msgs::cdr::to_payload(&imu)?)
            } else {
                (Vec::new(), Vec::new())
            };
            let t0 = Instant::now();
            if v == Variant::Full {
                let j: JointState = msgs::cdr::from_payload(black_box(&js_cdr))?;
                let m: Imu = msgs::cdr::from_payload(black_box(&imu_cdr))?;
                ctl.on_joint_state(&j, now)?;
                ctl.on_imu(&m, now)?;
            } else {
                ctl.on_joint_state(black_box(&js), now)?;
                ctl.on_imu(black_box(&imu), now)?;
            }
            let r = ctl.tick(now);
            if v != Variant::Tick {
                let targets = ctl.targets().unwrap_or(&[]);
                let cmd = JointState {
                    header: Header {
                        stamp,
                        frame_id: String::new(),
                    },
                    name: out_names.clone(),
                    position: targets.to_vec(),
                    velocity: vec![],
                    effort: vec![],
                };
                let b = msgs::cdr::to_payload(&cmd)?;
                bytes_out = b.len();
                black_box(b);
                if v == Variant::Full {
                    let obs = Float32MultiArray {
                        layout: MultiArrayLayout::vector("observation", ctl.observation().len()),
                        data: ctl.observation().to_vec(),
                    };
                    let act = Float32MultiArray {
                        layout: MultiArrayLayout::vector("action", ctl.action().len()),
                        data: ctl.action().to_vec(),
                    };
                    black_box(msgs::cdr::to_payload(&obs)?);
                    black_box(msgs::cdr::to_payload(&act)?);
                }
            } else {
                black_box(ctl.targets());
            }
            let dt = t0.elapsed().as_nanos() as u64;
            ensure!(r.mode == Mode::Walking, "left WALKING: {:?}", r.mode);
            if i >= 2000 {
                t.push(dt);
            }
        }
        let s = Stats::from_ns(&t);
        println!("{label:26}: {s}");
        results.insert(label.to_owned(), json!(s));
        raw.push((label, t));
    }
    let res = json!({"latency_us": results, "joint_commands_cdr_bytes": bytes_out});
    std::fs::write(&a.out, serde_json::to_string_pretty(&res)?)?;
    if let Some(s) = &a.samples {
        let sets: Vec<(&str, &[u64])> = raw.iter().map(|(k, v)| (*k, v.as_slice())).collect();
        write_samples(s, &sets)?;
    }
    Ok(())
}
