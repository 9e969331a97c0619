"""Read and validate an exported policy (docs/CONTRACT.md) and run it with numpy.

This is deliberately independent of Brax and JAX: evaluation and the tests run the exported files
the way a deployment would, so a mistake in the exporter cannot hide behind the training code.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.numpy import load_file

FORMAT = "reemc-walk-policy"
FORMAT_VERSION = 1
MAX_JSON_BYTES = 1 << 20
MAX_WEIGHTS_BYTES = 16 << 20


class ContractError(ValueError):
    pass


@dataclass(frozen=True)
class Policy:
    meta: dict[str, Any]
    tensors: dict[str, np.ndarray]
    joint_names: tuple[str, ...]
    default_q: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    action_scale: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]

    @property
    def control_period_s(self) -> float:
        return float(self.meta["control_period_s"])

    def action(self, obs: np.ndarray) -> np.ndarray:
        """a = tanh(loc) for one observation (45,) or a batch (n, 45); float32 like the node."""
        x = (np.asarray(obs, np.float32) - self.obs_mean) / self.obs_std
        for i, (k, b) in enumerate(self.layers):
            x = x @ k + b
            if i < len(self.layers) - 1:
                x = x / (1.0 + np.exp(-x))  # silu
        return np.tanh(x)

    def target(self, action: np.ndarray) -> np.ndarray:
        return np.clip(self.default_q + self.action_scale * action, self.lower, self.upper)


def _need(d: dict[str, Any], key: str, where: str) -> Any:
    if key not in d:
        raise ContractError(f"{where}: missing field '{key}'")
    return d[key]


def load_policy(
    folder: Path | str, robot_joints: list[str] | None = None, mjcf_sha256: str | None = None
) -> Policy:
    folder = Path(folder)
    pj, ps = folder / "policy.json", folder / "policy.safetensors"
    for f, limit in ((pj, MAX_JSON_BYTES), (ps, MAX_WEIGHTS_BYTES)):
        if not f.is_file():
            raise ContractError(f"{f}: file not found")
        if f.stat().st_size > limit:
            raise ContractError(f"{f}: {f.stat().st_size} bytes, more than the {limit} allowed")
    try:
        meta = json.loads(pj.read_text())
    except json.JSONDecodeError as e:
        raise ContractError(f"{pj}: not valid JSON ({e})") from e
    if meta.get("format") != FORMAT:
        raise ContractError(f"{pj}: format is {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ContractError(
            f"{pj}: format_version {meta.get('format_version')}, this reader knows {FORMAT_VERSION}"
        )
    joints = _need(meta, "joints", str(pj))
    names = tuple(_need(j, "name", "joints[]") for j in joints)
    if len(set(names)) != len(names):
        raise ContractError(
            f"{pj}: duplicate joint names {sorted(n for n in names if names.count(n) > 1)}"
        )
    if robot_joints is not None and set(names) != set(robot_joints):
        raise ContractError(
            f"joint set mismatch: policy has {sorted(set(names) - set(robot_joints))} the robot "
            f"lacks, robot has {sorted(set(robot_joints) - set(names))} the policy lacks"
        )
    if mjcf_sha256 is not None and meta["mjcf"]["sha256"] != mjcf_sha256:
        raise ContractError(
            f"MJCF mismatch: policy trained on {meta['mjcf']['sha256'][:12]}…, robot model is "
            f"{mjcf_sha256[:12]}…"
        )

    def arr(field: str) -> np.ndarray:
        return np.array(
            [float(_need(j, field, f"joint {j.get('name')}")) for j in joints], np.float32
        )

    default, lower, upper, scale = arr("default"), arr("lower"), arr("upper"), arr("action_scale")
    if not np.all(lower < upper) or not np.all((default >= lower) & (default <= upper)):
        raise ContractError(f"{pj}: joint limits inconsistent (lower < default < upper)")
    try:
        t = load_file(str(ps))
    except Exception as e:  # safetensors raises its own error types
        raise ContractError(f"{ps}: cannot read safetensors ({e})") from e
    obs = meta["observation"]
    seg_sum = sum(int(s["size"]) for s in obs["segments"])
    net = meta["network"]
    if seg_sum != obs["size"] or obs["size"] != net["input_size"]:
        raise ContractError(
            f"observation segments sum to {seg_sum}, size {obs['size']}, "
            f"network input {net['input_size']}"
        )
    sizes = [net["input_size"], *net["hidden_sizes"], net["output_size"]]
    if net["output_size"] != len(names):
        raise ContractError(f"network output {net['output_size']} != {len(names)} joints")
    layers = []
    for i, name in enumerate(net["layers"]):
        k, b = t.get(f"{name}.kernel"), t.get(f"{name}.bias")
        want_k, want_b = (sizes[i], sizes[i + 1]), (sizes[i + 1],)
        if k is None or b is None:
            raise ContractError(f"{ps}: tensor {name}.kernel/.bias missing")
        if k.shape != want_k or b.shape != want_b:
            raise ContractError(
                f"{ps}: {name} has shapes {k.shape}/{b.shape}, expected {want_k}/{want_b}"
            )
        if k.dtype != np.float32 or b.dtype != np.float32:
            raise ContractError(f"{ps}: {name} dtype {k.dtype}, expected float32")
        layers.append((k, b))
    mean, std = t.get("obs_mean"), t.get("obs_std")
    if mean is None or std is None or mean.shape != (seg_sum,) or std.shape != (seg_sum,):
        raise ContractError(f"{ps}: obs_mean/obs_std missing or not of shape ({seg_sum},)")
    for n, v in t.items():
        if not np.all(np.isfinite(v)):
            raise ContractError(f"{ps}: tensor {n} has non-finite values")
    if np.any(std <= 0):
        raise ContractError(f"{ps}: obs_std has non-positive entries")
    return Policy(meta, t, names, default, lower, upper, scale, mean, std, tuple(layers))
