//! Per-call latency percentiles of the MLP and of a whole WALKING tick (timing each call on
//! its own, so the median stays meaningful on a loaded machine where batch means are not).
//!
//! `cargo run --release -p policy_node --example latency [-- N [POLICY_DIR ...]]`
//!
//! With policy folders (e.g. `weights/reemc_walk_v1 weights/reemc_walk_v2`), each one's MLP
//! (dispatched) and WALKING tick are also timed side by side: the policies take turns in ten
//! blocks, so a load that comes and goes lands on all of them alike.

use policy_node::core::contract::Policy;
use policy_node::core::mlp::Mlp;
use policy_node::core::safety::Mode;
use policy_node::test_support::{walking_fixture, WalkingFixture};
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

fn pct(mut v: Vec<u64>) -> String {
    v.sort_unstable();
    let p = |q: f64| v[((v.len() - 1) as f64 * q) as usize] as f64 / 1000.0;
    format!(
        "p50 {:.2} µs  p90 {:.2}  p99 {:.2}  min {:.2}  (n={})",
        p(0.5),
        p(0.9),
        p(0.99),
        p(0.0),
        v.len()
    )
}

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(200_000);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/random_init");
    let p = Policy::load(&dir)?;
    println!("cpu dispatch: {:?}", pulp::Arch::new());

    let mut archs = vec![("dispatched", pulp::Arch::new())];
    #[cfg(target_arch = "x86_64")]
    if let Some(v3) = pulp::x86::V3::try_new() {
        archs.push(("AVX2 (V3)", pulp::x86::Arch::V3(v3)));
    }
    archs.push(("scalar/SSE2", pulp::Arch::Scalar));
    for (label, arch) in archs {
        let mut mlp = Mlp::new(&p.weights).with_arch(arch);
        let obs: Vec<f32> = (0..mlp.input_size())
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let mut out = vec![0.0f32; mlp.output_size()];
        for _ in 0..10_000 {
            mlp.act(black_box(&obs), &mut out);
        }
        let mut t = Vec::with_capacity(n);
        for _ in 0..n {
            let t0 = Instant::now();
            mlp.act(black_box(&obs), &mut out);
            t.push(t0.elapsed().as_nanos() as u64);
            black_box(&out);
        }
        println!("mlp  ({label:11}): {}", pct(t));
    }

    let WalkingFixture {
        controller: mut ctl,
        joint_state: mut js,
        imu,
        mut now,
    } = walking_fixture(p);
    let mut t = Vec::with_capacity(n);
    for i in 0..n + 1000 {
        now += 0.02;
        js.position[0] = 0.01 * (i % 7) as f64;
        let t0 = Instant::now();
        ctl.on_joint_state(black_box(&js), now).unwrap();
        ctl.on_imu(black_box(&imu), now).unwrap();
        let r = ctl.tick(now);
        black_box(ctl.targets());
        let dt = t0.elapsed().as_nanos() as u64;
        if i >= 1000 {
            assert_eq!(r.mode, Mode::Walking);
            t.push(dt);
        }
    }
    println!("tick (on_joint_state + on_imu + tick, WALKING): {}", pct(t));

    let dirs: Vec<String> = std::env::args().skip(2).collect();
    if !dirs.is_empty() {
        side_by_side(&dirs, n)?;
    }
    Ok(())
}

/// One policy under test: its MLP, a WALKING controller, and the samples of each.
struct Subject {
    name: String,
    shape: String,
    weight_kb: f64,
    mlp: Mlp,
    fixture: WalkingFixture,
    mlp_ns: Vec<u64>,
    tick_ns: Vec<u64>,
}

fn side_by_side(dirs: &[String], n: usize) -> anyhow::Result<()> {
    let mut subjects = Vec::new();
    for d in dirs {
        let dir = Path::new(d);
        let p = Policy::load(dir).map_err(|e| anyhow::anyhow!("{d}: {e}"))?;
        let mlp = Mlp::new(&p.weights);
        let layers = mlp.layers();
        let hidden: Vec<String> = layers[..layers.len() - 1]
            .iter()
            .map(|l| l.w.nrows().to_string())
            .collect();
        let floats: usize = layers.iter().map(|l| l.w.len() + l.b.len()).sum();
        subjects.push(Subject {
            name: dir
                .file_name()
                .map_or_else(|| d.clone(), |s| s.to_string_lossy().into_owned()),
            shape: format!(
                "{}-{}-{}",
                mlp.input_size(),
                hidden.join("x"),
                mlp.output_size()
            ),
            weight_kb: (floats * 4) as f64 / 1000.0,
            mlp,
            fixture: walking_fixture(p),
            mlp_ns: Vec::with_capacity(n),
            tick_ns: Vec::with_capacity(n),
        });
    }
    let block = (n / 10).max(1);
    for round in 0..11 {
        for s in subjects.iter_mut() {
            let obs: Vec<f32> = (0..s.mlp.input_size())
                .map(|i| (i as f32 * 0.37).sin())
                .collect();
            let mut out = vec![0.0f32; s.mlp.output_size()];
            let f = &mut s.fixture;
            for i in 0..block {
                let t0 = Instant::now();
                s.mlp.act(black_box(&obs), &mut out);
                let dt_mlp = t0.elapsed().as_nanos() as u64;
                black_box(&out);
                f.now += 0.02;
                f.joint_state.position[0] = 0.01 * (i % 7) as f64;
                let t0 = Instant::now();
                f.controller
                    .on_joint_state(black_box(&f.joint_state), f.now)?;
                f.controller.on_imu(black_box(&f.imu), f.now)?;
                let r = f.controller.tick(f.now);
                black_box(f.controller.targets());
                let dt_tick = t0.elapsed().as_nanos() as u64;
                anyhow::ensure!(r.mode == Mode::Walking, "{}: left WALKING", s.name);
                if round > 0 {
                    // round 0 warms each one up
                    s.mlp_ns.push(dt_mlp);
                    s.tick_ns.push(dt_tick);
                }
            }
        }
    }
    for s in subjects {
        println!(
            "policy {} ({}, {:.1} kB) mlp: {}",
            s.name,
            s.shape,
            s.weight_kb,
            pct(s.mlp_ns)
        );
        println!(
            "policy {} ({}, {:.1} kB) tick: {}",
            s.name,
            s.shape,
            s.weight_kb,
            pct(s.tick_ns)
        );
    }
    Ok(())
}
