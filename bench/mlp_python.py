"""MLP inference latency of the Python engines users would pick: ONNX Runtime and JAX (jit, CPU).

    python bench/mlp_python.py --policy weights/random_init --onnx bench/results/policy.onnx \
        --n 20000 --out bench/results/mlp_python.json

Every call is timed on its own (perf_counter_ns around one inference of one observation, the
node's situation: batch 1, input arriving as a numpy array, result back as numpy). Before any
timing, each engine's outputs on the policy's test vectors are compared with the training code's
expected actions (max abs error <= 1e-5) and written out for the cross-engine check.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from common import stats_us, write_json  # noqa: E402

TOL = 1e-5


def time_calls(fn: Callable[[np.ndarray], np.ndarray], obs: np.ndarray, n: int) -> np.ndarray:
    for i in range(min(2000, n)):
        fn(obs[i % len(obs)])
    out = np.empty(n, dtype=np.int64)
    pc = time.perf_counter_ns
    m = len(obs)
    for i in range(n):
        x = obs[i % m]
        t0 = pc()
        fn(x)
        out[i] = pc() - t0
    return out


def ort_engine(onnx_path: Path, threads: int) -> tuple[Callable[[np.ndarray], np.ndarray], str]:
    import onnxruntime as ort

    so = ort.SessionOptions()
    if threads > 0:
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])

    def run(x: np.ndarray) -> np.ndarray:
        return sess.run(["action"], {"obs": x.reshape(1, -1)})[0][0]

    return run, ort.__version__


def jax_engine(policy_dir: Path) -> tuple[Callable[[np.ndarray], np.ndarray], str]:
    """Brax's own deterministic inference function (what training evaluates), jitted, CPU."""
    import jax
    import jax.numpy as jnp
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import networks as ppo_networks
    from reemc_train.config import PPOConfig
    from reemc_train.networks import make_networks
    from safetensors.numpy import load_file

    c = json.loads((policy_dir / "policy.json").read_text())["network"]
    t = load_file(str(policy_dir / "policy.safetensors"))
    n_in, n_out = int(c["input_size"]), int(c["output_size"])
    cfg = PPOConfig(policy_hidden=tuple(c["hidden_sizes"]))
    net = make_networks(cfg, n_in, n_out)
    norm = running_statistics.init_state(specs.Array((n_in,), jnp.dtype("float32")))
    norm = norm.replace(mean=jnp.asarray(t["obs_mean"]), std=jnp.asarray(t["obs_std"]))
    params: dict[str, Any] = {}
    for i, name in enumerate(c["layers"]):
        k, b = t[f"{name}.kernel"], t[f"{name}.bias"]
        if i + 1 == len(
            c["layers"]
        ):  # the std half the exporter cut; deterministic mode ignores it
            k = np.concatenate([k, np.zeros_like(k)], axis=1)
            b = np.concatenate([b, np.zeros_like(b)])
        params[name] = {"kernel": jnp.asarray(k), "bias": jnp.asarray(b)}
    policy = ppo_networks.make_inference_fn(net)((norm, {"params": params}), deterministic=True)
    key = jax.random.PRNGKey(0)
    f = jax.jit(lambda x: policy(x[None, :], key)[0][0])

    def run(x: np.ndarray) -> np.ndarray:
        return np.asarray(f(x))

    return run, jax.__version__


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--policy", type=Path, required=True)
    p.add_argument("--onnx", type=Path, required=True)
    p.add_argument("--n", type=int, default=20000)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--samples", type=Path, help="write the raw per-call samples (.npz)")
    a = p.parse_args()

    tv = json.loads((a.policy / "test_vectors.json").read_text())
    obs = np.asarray(tv["obs"], dtype=np.float32)
    expected = np.asarray(tv["action"], dtype=np.float32)
    engines: dict[str, Callable[[], tuple[Callable[[np.ndarray], np.ndarray], str]]] = {
        "onnxruntime_python_1thread": lambda: ort_engine(a.onnx, 1),
        "onnxruntime_python_default": lambda: ort_engine(a.onnx, 0),
        "jax_jit_cpu": lambda: jax_engine(a.policy),
    }
    result: dict[str, Any] = {"n": a.n, "engines": {}}
    raw: dict[str, np.ndarray] = {}
    for name, make in engines.items():
        fn, version = make()
        outs = np.stack([fn(o) for o in obs])
        err = float(np.abs(outs - expected).max())
        if not err <= TOL:
            raise SystemExit(f"{name}: max abs error {err:.3g} vs the test vectors > {TOL}")
        samples = time_calls(fn, obs, a.n)
        raw[name] = samples
        result["engines"][name] = {
            "version": version,
            "max_abs_err_vs_test_vectors": err,
            "outputs": outs.tolist(),
            "latency_us": stats_us(samples),
        }
        s = result["engines"][name]["latency_us"]
        print(f"{name:28s} p50 {s['p50']:8.2f} us  p99 {s['p99']:8.2f} us  err {err:.2e}")
    write_json(a.out, result)
    if a.samples:
        np.savez_compressed(a.samples, **raw)


if __name__ == "__main__":
    main()
