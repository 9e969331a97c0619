//! MLP inference latency: the project's Rust MLP (`policy_node::core::mlp::Mlp::act`) against tract
//! (pure-Rust ONNX runtime) on the same network, exported to ONNX by `bench/export_onnx.py`.
//!
//! Both engines first run the policy's test vectors; outputs must match the training code's
//! expected actions within 1e-5, else the program exits non-zero before timing anything. Then
//! each call (one observation, batch 1) is timed on its own, in alternating blocks so that load
//! drift on a shared machine hits both engines alike.
//!
//! `mlp_engines --policy weights/random_init --onnx bench/results/policy.onnx --n 200000 --out x.json`

use anyhow::{bail, Context, Result};
use clap::Parser;
use policy_node::core::contract::{Policy, TestVectors};
use policy_node::core::mlp::Mlp;
use reemc_bench::{write_samples, Stats};
use serde_json::json;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;
use tract_onnx::prelude::*;

#[derive(Parser)]
struct Args {
    #[arg(long)]
    policy: PathBuf,
    #[arg(long)]
    onnx: PathBuf,
    /// timed calls per engine
    #[arg(long, default_value_t = 200_000)]
    n: usize,
    /// alternating blocks per engine
    #[arg(long, default_value_t = 10)]
    blocks: usize,
    #[arg(long)]
    out: PathBuf,
    /// raw per-call samples (ns), one JSON object of arrays
    #[arg(long)]
    samples: Option<PathBuf>,
}

struct Tract {
    state: TypedSimpleState,
    n_in: usize,
}

impl Tract {
    fn load(path: &std::path::Path, n_in: usize) -> Result<Tract> {
        let plan = tract_onnx::onnx()
            .model_for_path(path)?
            .with_input_fact(0, f32::fact([1, n_in]).into())?
            .into_optimized()?
            .into_runnable()?;
        Ok(Tract {
            state: plan.spawn()?,
            n_in,
        })
    }

    /// One inference: input slice → tensor → run → copy the output out (what a node would do).
    fn act(&mut self, obs: &[f32], out: &mut [f32]) -> Result<()> {
        let t = Tensor::from_shape(&[1, self.n_in], obs)?;
        let r = self.state.run(tvec!(t.into_tvalue()))?;
        out.copy_from_slice(r[0].try_as_plain_ram()?.as_slice::<f32>()?);
        Ok(())
    }
}

/// Reads every weight once (sum in 16 independent lanes × 8 accumulators, compiled for the
/// dispatched instruction set): the time to stream the network's bytes from where they live
/// between calls (L2 here), without any arithmetic to speak of. A measured memory floor.
struct Stream<'a> {
    w: &'a [f32],
}

impl pulp::WithSimd for Stream<'_> {
    type Output = f32;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f32 {
        let mut acc = [[0.0f32; 16]; 8];
        let mut chunks = self.w.chunks_exact(128);
        for c in &mut chunks {
            for (a, part) in acc.iter_mut().zip(c.chunks_exact(16)) {
                for (x, y) in a.iter_mut().zip(part) {
                    *x += *y;
                }
            }
        }
        let tail: f32 = chunks.remainder().iter().sum();
        acc.iter().flatten().sum::<f32>() + tail
    }
}

fn main() -> Result<()> {
    let a = Args::parse();
    let p = Policy::load(&a.policy).context("loading the policy")?;
    let tv = TestVectors::load(&a.policy.join("test_vectors.json"))?;
    let mut mlp = Mlp::new(&p.weights);
    let (n_in, n_out) = (mlp.input_size(), mlp.output_size());
    let mut tract = Tract::load(&a.onnx, n_in).context("loading the ONNX model into tract")?;

    // Same outputs before timing.
    let mut outs_mlp = Vec::new();
    let mut outs_tract = Vec::new();
    let (mut err_mlp, mut err_tract, mut err_between) = (0.0f32, 0.0f32, 0.0f32);
    for (obs, want) in tv.obs.iter().zip(&tv.action) {
        let (mut y1, mut y2) = (vec![0.0f32; n_out], vec![0.0f32; n_out]);
        mlp.act(obs, &mut y1);
        tract.act(obs, &mut y2)?;
        for i in 0..n_out {
            err_mlp = err_mlp.max((y1[i] - want[i]).abs());
            err_tract = err_tract.max((y2[i] - want[i]).abs());
            err_between = err_between.max((y1[i] - y2[i]).abs());
        }
        outs_mlp.push(y1);
        outs_tract.push(y2);
    }
    let tol = tv.tolerance.max(1e-5) as f32;
    if !(err_mlp <= tol && err_tract <= tol && err_between <= tol) {
        bail!("outputs disagree: rust mlp {err_mlp:.3e}, tract {err_tract:.3e}, between {err_between:.3e} (tolerance {tol})");
    }

    let obs: Vec<Vec<f32>> = tv.obs.clone();
    let mut out = vec![0.0f32; n_out];
    for i in 0..20_000 {
        mlp.act(black_box(&obs[i % obs.len()]), &mut out);
        tract.act(black_box(&obs[i % obs.len()]), &mut out)?;
    }
    let per_block = (a.n / a.blocks.max(1)).max(1);
    let (mut s_mlp, mut s_tract) = (Vec::with_capacity(a.n), Vec::with_capacity(a.n));
    let mut s_stream = Vec::with_capacity(a.n);
    let all_w: Vec<f32> = p
        .weights
        .layers
        .iter()
        .flat_map(|l| l.kernel.iter().copied())
        .collect();
    let arch = pulp::Arch::new();
    for _ in 0..a.blocks.max(1) {
        for _ in 0..per_block {
            let t0 = Instant::now();
            let r = arch.dispatch(Stream {
                w: black_box(&all_w),
            });
            s_stream.push(t0.elapsed().as_nanos() as u64);
            black_box(r);
        }
        for i in 0..per_block {
            let x = &obs[i % obs.len()];
            let t0 = Instant::now();
            mlp.act(black_box(x), &mut out);
            s_mlp.push(t0.elapsed().as_nanos() as u64);
            black_box(&out);
        }
        for i in 0..per_block {
            let x = &obs[i % obs.len()];
            let t0 = Instant::now();
            tract.act(black_box(x), &mut out)?;
            s_tract.push(t0.elapsed().as_nanos() as u64);
            black_box(&out);
        }
    }
    let macs: usize = p.weights.layers.iter().map(|l| l.inputs * l.outputs).sum();
    let st_mlp = Stats::from_ns(&s_mlp);
    let st_tract = Stats::from_ns(&s_tract);
    let st_stream = Stats::from_ns(&s_stream);
    println!(
        "weight streaming floor ({} kB): {st_stream}",
        all_w.len() * 4 / 1000
    );
    println!("rust mlp: {st_mlp}");
    println!("tract 0.23.10: {st_tract}");
    let res = json!({
        "macs": macs,
        "weight_bytes": macs * 4,
        "layers": p.weights.layers.iter().map(|l| [l.inputs, l.outputs]).collect::<Vec<_>>(),
        "dispatch": format!("{:?}", pulp::Arch::new()),
        "engines": {
            "rust_mlp": {"latency_us": st_mlp, "max_abs_err_vs_test_vectors": err_mlp, "outputs": outs_mlp},
            "tract": {"latency_us": st_tract, "max_abs_err_vs_test_vectors": err_tract,
                      "version": "tract-onnx 0.23.10", "outputs": outs_tract},
        },
        "max_abs_diff_rust_vs_tract": err_between,
        "weight_stream_floor_us": st_stream,
    });
    std::fs::write(&a.out, serde_json::to_string_pretty(&res)?)?;
    if let Some(s) = &a.samples {
        write_samples(s, &[("rust_mlp", &s_mlp), ("tract", &s_tract)])?;
    }
    Ok(())
}
