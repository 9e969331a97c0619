"""Turn bench/results/*.json into plots (PNG) and a Markdown summary with target verdicts.

python bench/report.py --results bench/results
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FMA_F32_PER_CYCLE = 16  # Zen 4: AVX-512 executed on two 256-bit FMA pipes = 16 f32 FMA/cycle


def load(d: Path, name: str) -> dict[str, Any] | None:
    p = d / name
    return json.loads(p.read_text()) if p.exists() else None


def samples_json(p: Path) -> dict[str, np.ndarray]:
    if not p.exists():
        return {}
    return {k: np.asarray(v, dtype=np.float64) for k, v in json.loads(p.read_text()).items()}


def samples_npz(p: Path) -> dict[str, np.ndarray]:
    if not p.exists():
        return {}
    with np.load(p) as z:
        return {k: np.asarray(z[k], dtype=np.float64) for k in z.files}


def hist(
    ax: Any,
    data: dict[str, np.ndarray],
    unit_div: float,
    xlabel: str,
    title: str,
    lines: dict[str, float] | None = None,
    clip_q: float = 99.9,
) -> None:
    allv = np.concatenate([v / unit_div for v in data.values() if v.size]) if data else np.ones(1)
    lo = max(float(np.min(allv)) * 0.8, 1e-3)
    hi = float(np.percentile(allv, clip_q)) * 1.5
    bins = np.logspace(np.log10(lo), np.log10(max(hi, lo * 10)), 120)
    for k, v in data.items():
        if v.size:
            x = v / unit_div
            ax.hist(
                x,
                bins=bins,
                histtype="step",
                lw=1.4,
                label=f"{k} (p50 {np.median(x):.3g}, p99 {np.percentile(x, 99):.3g})",
            )
    for k, x in (lines or {}).items():
        ax.axvline(x, ls="--", color="k", lw=1)
        ax.text(x, ax.get_ylim()[1] * 0.5, f" {k}", rotation=90, va="center", fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)


def verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("**met**" if ok else "**missed**")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--results", type=Path, default=Path("bench/results"))
    a = p.parse_args()
    d = a.results
    m = load(d, "machine.json") or {}
    out: list[str] = []
    targets: list[tuple[str, str, str]] = []
    w = out.append

    w(
        f"Run {m.get('date_utc', '?')} at commit {m.get('git_commit', '?')}: {m.get('cpu', '?')} "
        f"(family {m.get('cpu_family', '?')} model {m.get('cpu_model_id', '?')}, "
        f"{m.get('cpu_mhz', '?')} MHz reported), nproc {m.get('nproc')}, SIMD {', '.join(m.get('simd', []))}, "
        f"{m.get('rustc', '')}, Python {m.get('python', '')}, benchmarks run at nice {m.get('nice', '?')}."
    )
    w(
        f"Load average at start {m.get('loadavg')}; at end {m.get('loadavg_end', '?')}. "
        f"Other processes during the run: {m.get('other_load_note', 'see each section')}."
    )
    w("")

    # ---------------------------------------------------------------- MLP
    rust = load(d, "mlp_rust.json")
    py = load(d, "mlp_python.json")
    ex = load(d, "node_examples.json")
    if rust:
        macs = int(rust["macs"])
        mhz = float(m.get("cpu_mhz") or 0) or None
        floor_us = macs / FMA_F32_PER_CYCLE / mhz if mhz else None
        w("### MLP inference (45 → 4×128 SiLU → 12, f32, batch 1, per call)")
        w("")
        w(
            f"Arithmetic floor: {macs} multiply-adds ("
            + " + ".join(f"{i}·{o}" for i, o in rust["layers"])
            + f"), {macs * 4 / 1e3:.1f} kB of "
            f"weights read per call. Compute floor at {FMA_F32_PER_CYCLE} f32 FMA/cycle (Zen 4: AVX-512 on two "
            f"256-bit FMA pipes): "
            f"{macs / FMA_F32_PER_CYCLE:.0f} cycles"
            + (f" = **{floor_us:.2f} µs at {mhz:.0f} MHz**" if floor_us else "")
            + " (the boost clock is not visible inside this VM). The weights do not fit in L1 "
            "(32 KiB per core), so every call streams them from L2: the measured weight-streaming "
            "row below (one vectorised pass over the same bytes, no arithmetic) is the memory "
            "floor that actually binds on this CPU."
        )
        w("")
        w(
            "| engine | p50 µs | p90 | p99 | max | min | time ÷ Rust MLP (p50) | max abs err vs test vectors |"
        )
        w("|---|---|---|---|---|---|---|---|")
        r50 = rust["engines"]["rust_mlp"]["latency_us"]["p50"]
        rows: list[tuple[str, dict[str, Any], float]] = [
            (
                f"**policy_node Rust MLP** ({rust['dispatch'].split('(')[0]})",
                rust["engines"]["rust_mlp"]["latency_us"],
                rust["engines"]["rust_mlp"]["max_abs_err_vs_test_vectors"],
            ),
            (
                "tract 0.23.10 (Rust ONNX, optimised plan, state reused)",
                rust["engines"]["tract"]["latency_us"],
                rust["engines"]["tract"]["max_abs_err_vs_test_vectors"],
            ),
        ]
        if py:
            labels = {
                "onnxruntime_python_1thread": "ONNX Runtime {v} via Python, 1 thread",
                "onnxruntime_python_default": "ONNX Runtime {v} via Python, default threads",
                "jax_jit_cpu": "JAX {v} jit (Brax inference fn), CPU",
            }
            for k, e in py["engines"].items():
                rows.append(
                    (
                        labels.get(k, k).format(v=e["version"]),
                        e["latency_us"],
                        e["max_abs_err_vs_test_vectors"],
                    )
                )
        for name, s, err in rows:
            w(
                f"| {name} | {s['p50']:.2f} | {s['p90']:.2f} | {s['p99']:.2f} | {s['max']:.1f} | "
                f"{s['min']:.2f} | {s['p50'] / r50:.1f}× | {err:.1e} |"
            )
        if floor_us:
            w(f"| arithmetic floor | {floor_us:.2f} | | | | | {floor_us / r50:.2f}× | |")
        sf = rust.get("weight_stream_floor_us")
        if sf:
            w(
                f"| measured weight-streaming floor (read the {macs * 4 / 1e3:.0f} kB once, no math) | "
                f"{sf['p50']:.2f} | {sf['p90']:.2f} | {sf['p99']:.2f} | {sf['max']:.1f} | {sf['min']:.2f} | "
                f"{sf['p50'] / r50:.2f}× | |"
            )
        w("")
        w(
            f"All engines agree before timing: Rust vs tract max abs diff "
            f"{rust['max_abs_diff_rust_vs_tract']:.1e}; each ≤ 1e-5 from the training code's "
            "expected actions on the 64 test vectors (the run stops otherwise)."
        )
        if ex:
            le = ex["latency_example"]
            w("")
            w(
                f"policy_node's own latency example (`{le['command']}`, dispatch {le.get('dispatch', '?').split('(')[0]}):"
            )
            w("")
            w("| path | p50 µs | p90 | p99 | min |")
            w("|---|---|---|---|---|")
            for k, v in le["rows"].items():
                w(f"| {k} | {v['p50']:.2f} | {v['p90']:.2f} | {v['p99']:.2f} | {v['min']:.2f} |")
            if le.get("policies"):
                w("")
                w(
                    "Each shipped policy with its own network, side by side in the same run (ten"
                    " alternating blocks):"
                )
                w("")
                w("| policy | network | weights + biases | MLP p50 µs | p99 | tick p50 µs | p99 |")
                w("|---|---|---|---|---|---|---|")
                for k, v in le["policies"].items():
                    m, t = v["mlp"], v["tick"]
                    w(
                        f"| {k} | {v['shape']} | {v['weights_kb']:.1f} kB | {m['p50']:.2f} |"
                        f" {m['p99']:.2f} | {t['p50']:.2f} | {t['p99']:.2f} |"
                    )
            if "criterion" in ex:
                w("")
                w(
                    "Criterion (`cargo bench -p policy_node --bench tick`, batched means): "
                    + "; ".join(
                        f"`{k}` [{lo:.2f}, {mid:.2f}, {hi:.2f}] µs"
                        for k, (lo, mid, hi) in ex["criterion"]["us"].items()
                    )
                )
        w("")
        ort = [
            e["latency_us"]["p50"]
            for k, e in (py or {}).get("engines", {}).items()
            if k.startswith("onnxruntime")
        ]
        ort_best = min(ort) if ort else None
        t50 = rust["engines"]["tract"]["latency_us"]["p50"]
        targets += [
            ("MLP p50 ≤ 2 µs", f"{r50:.2f} µs", verdict(r50 <= 2.0)),
            (
                "MLP ≥ 10× faster than ONNX Runtime via Python (best config, p50)",
                f"{ort_best / r50:.1f}×" if ort_best else "n/a",
                verdict(ort_best / r50 >= 10 if ort_best else None),
            ),
            ("MLP faster than tract (p50)", f"{t50 / r50:.1f}× faster", verdict(r50 < t50)),
        ]
        data = samples_json(d / "mlp_rust.samples.json")
        data.update(samples_npz(d / "mlp_python.npz"))
        if data:
            fig, ax = plt.subplots(figsize=(9, 4.5))
            hist(
                ax,
                data,
                1e3,
                "µs per call",
                "MLP inference, per-call latency",
                {"arithmetic floor": floor_us} if floor_us else None,
            )
            fig.tight_layout()
            fig.savefig(d / "mlp_latency.png", dpi=110)
            plt.close(fig)
            w("![MLP latency histogram](bench/results/mlp_latency.png)")
            w("")

    # ---------------------------------------------------------------- tick
    tk = load(d, "tick.json")
    if tk:
        w("### Node tick (WALKING), per call")
        w("")
        w("| what | p50 µs | p90 | p99 | max | min |")
        w("|---|---|---|---|---|---|")
        names = {
            "tick": "`on_joint_state` + `on_imu` + `tick` (observation, MLP, clamps, safety)",
            "tick_serialise": "… + build `/joint_commands` and encode it to CDR "
            f"({tk['joint_commands_cdr_bytes']} B)",
            "decode_tick_serialise_all": "decode JointState + Imu CDR, tick, encode "
            "`/joint_commands` + `/policy/observation` + `/policy/action`",
        }
        for k in ("tick", "tick_serialise", "decode_tick_serialise_all"):
            s = tk["latency_us"][k]
            w(
                f"| {names.get(k, k)} | {s['p50']:.2f} | {s['p90']:.2f} | {s['p99']:.2f} | "
                f"{s['max']:.1f} | {s['min']:.2f} |"
            )
        w("")
        s = tk["latency_us"]["tick_serialise"]
        targets.append(
            (
                "Node tick incl. CDR serialisation p50 ≤ 5 µs",
                f"{s['p50']:.2f} µs (p99 {s['p99']:.2f})",
                verdict(s["p50"] <= 5.0),
            )
        )
        data = samples_json(d / "tick.samples.json")
        if data:
            fig, ax = plt.subplots(figsize=(9, 4.5))
            hist(ax, data, 1e3, "µs per tick", "Node tick, per-call latency")
            fig.tight_layout()
            fig.savefig(d / "tick_latency.png", dpi=110)
            plt.close(fig)
            w("![tick latency histogram](bench/results/tick_latency.png)")
            w("")

    # ---------------------------------------------------------------- e2e
    e = load(d, "e2e.json")
    if e:
        w("### End-to-end loop: bridge publishes tick k → responder → bridge holds the command")
        w("")
        w(
            f"Publisher: {e['publisher']}. {e['blocks']} alternating blocks of {e['ticks_per_block']} "
            "ticks per responder, each after a warm-up, back to back (lockstep)."
        )
        w("")
        w("| responder | p50 µs | p90 | p99 | p99.9 | max | lost |")
        w("|---|---|---|---|---|---|---|")
        lbl = {
            "policy_node": "policy_node --mode lockstep (RustDDS)",
            "dds_echo": "floor: dds_echo (RustDDS, same QoS, no computation)",
        }
        for k in ("dds_echo", "policy_node"):
            s = e["rtt_us"][k]
            w(
                f"| {lbl[k]} | {s['p50']:.0f} | {s['p90']:.0f} | {s['p99']:.0f} | {s['p999']:.0f} | "
                f"{s['max']:.0f} | {e['lost'][k]} |"
            )
        na = e["node_adds_us"]
        w(f"| **node adds** | **{na['p50']:+.0f}** | {na['p90']:+.0f} | {na['p99']:+.0f} | | | |")
        w("")
        cp = e.get("responder_cpu_us_per_tick")
        if cp and cp.get("policy_node") and cp.get("dds_echo"):
            w(
                f"CPU time of the responder process per tick (all threads, /proc schedstat): "
                f"policy_node {cp['policy_node']:.0f} µs, dds_echo {cp['dds_echo']:.0f} µs: "
                f"the node spends **{cp['policy_node'] - cp['dds_echo']:+.0f} µs** more CPU per tick "
                "(its tick, three more publications, the state topic), a load-independent view "
                "of what it adds."
            )
            w("")
        ld = e.get("load", {})
        w(
            f"Load during this part: load average {ld.get('loadavg_start')} → {ld.get('loadavg_end')}, "
            f"other processes {ld.get('other_processes_cores')} cores."
        )
        w("")
        targets.append(
            (
                "Node adds ≤ 50 µs to the DDS floor (p50)",
                f"{na['p50']:+.0f} µs (p99 {na['p99']:+.0f})",
                verdict(na["p50"] <= 50),
            )
        )
        data = samples_npz(d / "e2e.npz")
        if data:
            fig, ax = plt.subplots(figsize=(9, 4.5))
            hist(
                ax,
                {lbl[k]: v for k, v in data.items()},
                1e3,
                "µs round trip",
                "Sensors published → command received (bridge side)",
            )
            fig.tight_layout()
            fig.savefig(d / "e2e_latency.png", dpi=110)
            plt.close(fig)
            w("![e2e latency histogram](bench/results/e2e_latency.png)")
            w("")

    # ---------------------------------------------------------------- jitter
    j = load(d, "jitter.json")
    if j:
        w(f"### Real-time loop jitter ({1 / j['period_s']:.0f} Hz, {j['duration_s']:.0f} s)")
        w("")
        w("Period error = |Δt − period| between consecutive ticks.")
        w("")
        w("| loop | p50 µs | p90 | p99 | p99.9 | max | overruns (> 1 period late) | ticks |")
        w("|---|---|---|---|---|---|---|---|")
        s = j["period_error_us"]
        ls = j.get("node_loop_stats", {})
        w(
            f"| **policy_node realtime** (stamps of `/joint_commands`) | {s['p50']:.0f} | {s['p90']:.0f} | "
            f"{s['p99']:.0f} | {s['p999']:.0f} | {s['max']:.0f} | {ls.get('overruns', '?')} (node's own count; "
            f"{j['overruns_from_stamps']} from stamps) | {j['ticks']} |"
        )
        for k, lab in (
            ("sleep", "floor: absolute-deadline `thread::sleep` loop"),
            ("sleep_twin", "floor: the same loop again, half a period later (identical code)"),
            (
                "poll_then_sleep",
                "floor: `mio::Poll` until 1.5 ms before, then `thread::sleep` (the node's wait, without its work)",
            ),
            ("mio_poll", "floor: absolute-deadline `mio::Poll` loop (before 2026-12-15)"),
        ):
            f = j.get("floor", {}).get(k)
            if f:
                s2 = f["period_error_us"]
                w(
                    f"| {lab} | {s2['p50']:.0f} | {s2['p90']:.0f} | {s2['p99']:.0f} | {s2['p999']:.0f} | "
                    f"{s2['max']:.0f} | {f['overruns']} | {f['ticks']} |"
                )
        w("")
        r = j.get("node_over_floor")
        if r:
            w(
                f"Node / `thread::sleep` floor, same window: p50 {r['p50']:.2f}×, p99 {r['p99']:.2f}× "
                f"(target ≤ 1.25× both: {'met' if r['within_1.25x'] else 'missed'} in this run)."
            )
            tw = j.get("floor_twin_over_floor")
            if tw:
                w(
                    f"Identical loops, same window (twin / `thread::sleep` floor): p50 {tw['p50']:.2f}×, "
                    f"p99 {tw['p99']:.2f}×: the resolution of the ratio above in this run."
                )
            ph = j.get("floor_phase") or {}
            at = ((ph.get("floor") or {}).get("at_fraction_of_period")) or {}
            w(
                "Floor phase: "
                + (
                    "around the node's tick, its loops at "
                    + ", ".join(f"`{k}` {v:g}" for k, v in sorted(at.items()))
                    + " of a period after it."
                    if ph.get("asked") == "node"
                    else "free-running (the phase it started at)."
                )
            )
            w("")
        st = j.get("settings")
        if st:
            th = st.get("node_loop_thread") or {}
            nf = st.get("node_in_force") or {}
            w(
                f"Real-time settings in force: node loop {th.get('policy')} prio {th.get('rt_priority')} "
                f"nice {th.get('nice')} CPUs {th.get('cpus_allowed')}, memory locked "
                f"{nf.get('memory_locked')}, refused {nf.get('refused') or 'none'}; floor "
                f"{st.get('floor_in_force')} (nice {(st.get('floor_sleep_thread') or {}).get('nice')})."
            )
            w("")
        ld = j.get("load", {})
        w(
            f"Node mode at the end: {j.get('node_mode_at_end')}; node RSS {j.get('node_rss_kib')} KiB. "
            f"Load average {ld.get('loadavg_start')} → {ld.get('loadavg_end')}, other processes "
            f"{ld.get('other_processes_cores')} cores."
        )
        w("")
        targets.append(
            (
                "Real-time period error p99 ≤ 200 µs",
                f"{s['p99']:.0f} µs (max {s['max']:.0f}, overruns {ls.get('overruns', '?')})",
                verdict(s["p99"] <= 200),
            )
        )
        data: dict[str, np.ndarray] = {}
        if (d / "jitter.npy").exists():
            data["policy_node"] = np.load(d / "jitter.npy").astype(np.float64)
        fs = samples_json(d / "rt_floor.samples.json")
        data.update({k.replace("_period_err", " floor"): v for k, v in fs.items()})
        if data:
            fig, ax = plt.subplots(figsize=(9, 4.5))
            data = {k: np.maximum(v, 100.0) for k, v in data.items()}  # log axis: clip at 0.1 µs
            hist(
                ax,
                data,
                1e3,
                "|Δt − period| µs (clipped at 0.1)",
                "Real-time loop period error",
                {"target p99": 200.0},
            )
            fig.tight_layout()
            fig.savefig(d / "jitter.png", dpi=110)
            plt.close(fig)
            w("![jitter histogram](bench/results/jitter.png)")
            w("")

    # ---------------------------------------------------------------- lockstep
    lk = load(d, "lockstep.json")
    if lk:
        w(f"### Lockstep sim-in-the-loop ({lk['sim_seconds']:.0f} s of sim time per run)")
        w("")
        w(
            "| peer of `sim_bridge --lockstep` | × real time | ticks | wall s | timeouts | peer CPU µs/tick | bridge RSS MiB (max) | peer RSS MiB (max) |"
        )
        w("|---|---|---|---|---|---|---|---|")
        for k, lab in (
            ("dds_echo", "floor: dds_echo (RustDDS, no computation)"),
            ("policy_node", "**policy_node --mode lockstep**"),
        ):
            r = lk["runs"].get(k)
            if r:
                w(
                    f"| {lab} | {r['x_real_time']:.1f} | {r['ticks']} | {r['wall_time_s']:.1f} | "
                    f"{r['lockstep_timeouts']} | {r.get('peer_cpu_us_per_tick', float('nan')):.0f} | "
                    f"{r['bridge_rss_kib']['max'] / 1024:.0f} | "
                    f"{r[f'{k}_rss_kib']['max'] / 1024:.1f} |"
                )
        w("")
        w(
            "The two runs do not simulate the same motion: the echo holds the measured pose, the "
            "node drives the robot with a random policy (fall checks off), so contacts and "
            "physics cost differ; the peer's own CPU per tick is the like-for-like column."
        )
        w("")
        ld = lk.get("load", {})
        w(
            f"Load average {ld.get('loadavg_start')} → {ld.get('loadavg_end')}, other processes "
            f"{ld.get('other_processes_cores')} cores."
        )
        w("")
        r = lk["runs"].get("policy_node")
        if r:
            targets.append(
                (
                    "Lockstep ≥ 20× real time",
                    f"{r['x_real_time']:.1f}×",
                    verdict(r["x_real_time"] >= 20),
                )
            )
            targets.append(
                (
                    "Memory: node RSS / bridge RSS (lockstep run, max)",
                    f"{r['policy_node_rss_kib']['max'] / 1024:.1f} MiB / "
                    f"{r['bridge_rss_kib']['max'] / 1024:.0f} MiB",
                    "reported",
                )
            )

    # ---------------------------------------------------------------- training
    tr = load(d, "training.json")
    if tr:
        w("### Training throughput (env steps/s)")
        w("")
        w("| what | env steps/s | vs paper (RTX 4090) |")
        w("|---|---|---|")
        paper = tr["paper_rtx4090_steps_per_s"]
        lr = tr["live_run"]
        if lr.get("available"):
            w(
                f"| live CPU run `{lr['path']}` (PPO incl. updates), overall: {lr['env_steps']:,} steps in "
                f"{lr['wall_s'] / 60:.0f} min | {lr['overall_steps_per_s']:.0f} | "
                f"{lr['overall_steps_per_s'] / paper:.2f}× |"
            )
            w(
                f"| same run, median `sps` of the last 20 iterations (env share of the time "
                f"{lr['env_share_last20']:.0%}) | {lr['median_sps_last20']:.0f} | "
                f"{lr['median_sps_last20'] / paper:.2f}× |"
            )
        ne = tr.get("native_env_only")
        if ne:
            ld = ne["load"]
            w(
                f"| NativeEnv alone ({ne['num_envs']} envs, `mujoco.rollout` 2 threads + jitted MDP, "
                f"no PPO update), wall clock over {ne['seconds']:.0f} s while sharing the 2 cores "
                f"(other processes {ld['other_processes_cores']} cores) | "
                f"{ne['env_steps_per_s']:.0f} | {ne['env_steps_per_s'] / paper:.2f}× |"
            )
            if ne.get("env_steps_per_cpu_s"):
                w(
                    f"| same, env steps per CPU-second it got ({ne['cpu_s']:.1f} CPU-s in "
                    f"{ne['seconds']:.0f} s) | {ne['env_steps_per_cpu_s']:.0f} per CPU-s | |"
                )
        w(f"| paper: 200M steps in 56 min, one RTX 4090 (MJX) | {paper:.0f} | 1× |")
        w(f"| one H100 | not measured: {tr['gpu']} | |")
        w("")

    w("### Targets")
    w("")
    w("| target | measured | verdict |")
    w("|---|---|---|")
    for t in targets:
        w(f"| {t[0]} | {t[1]} | {t[2]} |")
    w("")
    (d / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
