//! Criterion benchmarks: the MLP alone, and a whole WALKING tick (JointState + Imu ingestion,
//! observation, MLP, target post-processing and guards). Uses weights/random_init when present
//! (same shapes as any exported policy), else a synthetic policy of the contract's shapes.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use policy_node::core::contract::Policy;
use policy_node::core::mlp::Mlp;
use policy_node::test_support::{
    synthetic_contract, synthetic_weights, walking_fixture, WalkingFixture,
};
use std::path::Path;
use std::time::Duration;

fn policy() -> Policy {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/random_init");
    Policy::load(&dir).unwrap_or_else(|_| {
        let c = synthetic_contract();
        let w = synthetic_weights(&c, 1);
        Policy {
            contract: c,
            weights: w,
        }
    })
}

fn bench(c: &mut Criterion) {
    let p = policy();
    let mut mlp = Mlp::new(&p.weights);
    let obs: Vec<f32> = (0..mlp.input_size())
        .map(|i| (i as f32 * 0.37).sin())
        .collect();
    let mut out = vec![0.0f32; mlp.output_size()];
    c.bench_function("mlp_act_45_128x4_12", |b| {
        b.iter(|| {
            mlp.act(black_box(&obs), &mut out);
            black_box(&out);
        })
    });

    let WalkingFixture {
        controller: mut ctl,
        joint_state: mut js,
        mut imu,
        now: mut t,
    } = walking_fixture(p);
    c.bench_function("tick_walking_full", |b| {
        b.iter(|| {
            t += 0.02;
            js.header.stamp = msgs::builtin_interfaces::Time::from_nanos((t * 1e9) as i64);
            imu.header.stamp = js.header.stamp;
            ctl.on_joint_state(black_box(&js), t).unwrap();
            ctl.on_imu(black_box(&imu), t).unwrap();
            let r = ctl.tick(t);
            black_box(ctl.targets());
            r
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4)).sample_size(60);
    targets = bench
}
criterion_main!(benches);
