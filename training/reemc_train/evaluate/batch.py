"""Many episodes at once: the robustness box's sweeps and the preflight's scenarios in plain
MuJoCo, fast enough to screen a checkpoint during training.

The same episode as `Evaluator.run` (the contract's network, the MDP's observation, the same
substep schedule and push rule), but every robot of the batch is stepped together by
`mujoco.rollout` on all cores and the MDP runs vmapped: a few hundred 12 s episodes take
minutes, not an hour. Per-step quantities that need a live `MjData` (contact-point slip, frames)
are the single-episode path's; here an episode reports falls and tracking.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout
from sim_bridge.model import STAND_KEY
from sim_bridge.scenario import heading_force
from sim_bridge.variant import Variant

from reemc_train import actuation, box_draw
from reemc_train.evaluate.metrics import self_contact, tracking
from reemc_train.evaluate.rollout import Evaluator, Push

Command = tuple[float, float, float] | Callable[[float], Sequence[float]]


@dataclass(frozen=True)
class Episode:
    """One run: a robot (`variant`), the command the policy gets (fixed, or a function of
    time), pushes; `reference` is what tracking is judged against (default: the command)."""

    variant: Variant = field(default_factory=Variant)
    command: Command = (0.0, 0.0, 0.0)
    pushes: tuple[Push, ...] = ()
    seed: int = 0
    label: str = ""
    reference: Command | None = None

    def command_at(self, t: float) -> np.ndarray:
        c = self.command(t) if callable(self.command) else self.command
        return np.asarray(c, np.float32)

    def reference_at(self, t: float) -> np.ndarray:
        r = self.reference if self.reference is not None else self.command
        return np.asarray(r(t) if callable(r) else r, np.float32)


@dataclass
class Outcome:
    """What one episode of a batch measured. `cmd` and `vel` per tick: heading-frame vx, vy and
    world yaw rate, commanded and measured (kept for plots)."""

    episode: Episode
    t: np.ndarray
    cmd: np.ndarray
    vel: np.ndarray
    base: np.ndarray
    fell: bool
    fall_time_s: float | None
    fall_reasons: list[str]
    walk_start_s: float = 0.0
    # per tick (`clearance.py`): the smallest left-right leg distance (m), the pairs touching,
    # the soles' signed sideways separation (m)
    leg_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    legs_touching: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    sole_lateral: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> dict[str, Any]:
        """Falls and mean tracking errors, from `SETTLE_S` after the policy started (start from
        standing) and over the whole run (`*_full`), as `metrics.summarize` reports them."""
        keep, err, full = tracking(self.t, self.cmd, self.vel, self.walk_start_s)
        return {
            "label": self.episode.label,
            "variant": self.episode.variant.name,
            "command": self.cmd[0].tolist(),
            "fell": self.fell,
            "fall_time_s": self.fall_time_s,
            "fall_reasons": self.fall_reasons,
            "duration_s": float(self.t[-1]) if len(self.t) else 0.0,
            "err_vx": float(err[0]),
            "err_vy": float(err[1]),
            "err_yaw": float(err[2]),
            "err_max": float(err.max()),
            "err_vx_full": float(full[0]),
            "err_vy_full": float(full[1]),
            "err_yaw_full": float(full[2]),
            "mean_vx": float(self.vel[keep, 0].mean()),
            "mean_vy": float(self.vel[keep, 1].mean()),
            "mean_yaw": float(self.vel[keep, 2].mean()),
            "base_height_mean": float(self.base[keep, 2].mean()),
            **self_contact(self.leg_distance, self.legs_touching, self.sole_lateral),
        }


def _initial(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """The standing keyframe's FULLPHYSICS state (time 0) and sensordata, for this robot."""
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(
        model, d, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY)
    )
    mujoco.mj_forward(model, d)
    return np.concatenate([[0.0], d.qpos, d.qvel]), d.sensordata.copy()


class _PushSchedule:
    """Each push's world force, fixed at its onset from the base's heading then (as the
    single-episode path and the bridge do)."""

    def __init__(self, episodes: Sequence[Episode], nbody: int) -> None:
        self.episodes = episodes
        self.nbody = nbody
        self.world: dict[tuple[int, int], np.ndarray] = {}

    def forces(self, t0: float, dt: float, sub: int, state: np.ndarray, qpos0: int) -> np.ndarray:
        """xfrc_applied per substep of the period starting at t0: (n, sub, nbody * 6)."""
        out = np.zeros((len(self.episodes), sub, self.nbody * 6))
        for i, e in enumerate(self.episodes):
            for j, p in enumerate(e.pushes):
                for s in range(sub):
                    ts = t0 + s * dt
                    if not p.start_s <= ts < p.start_s + p.duration_s:
                        continue
                    if (i, j) not in self.world:
                        quat = state[i, qpos0 + 3 : qpos0 + 7]
                        self.world[(i, j)] = heading_force(quat, p.force_xy)[:2]
                    out[i, s, 6:8] += self.world[(i, j)]  # body 1 (base_link), force x, y
        return out


def run_batch(
    ev: Evaluator,
    episodes: Sequence[Episode],
    duration_s: float,
    nthread: int = 2,
    stand_s: float = 0.0,
) -> list[Outcome]:
    """Run every episode for `duration_s` (or until it falls) from the standing keyframe. The
    first `stand_s` hold the default pose, as the node's STANDING does before the policy; the
    policy's clock and memory start after it."""
    r, n = ev.robot, len(episodes)
    sub, dt = r.control_substeps, r.control_period_s
    noisy = any(e.variant.noise_scale > 0.0 for e in episodes)
    cfg = replace(
        ev.cfg,
        dr=replace(ev.cfg.dr, enabled=noisy, push_velocity=0.0),
        cmd_resample_s=1e6,
        cmd_change_s=None,
    )
    reset, step, observe = ev._fns(cfg)
    vreset, vstep, vobserve = jax.vmap(reset), jax.vmap(step), jax.vmap(observe)
    for e in episodes:
        e.variant.validate(r.model)
    models = [e.variant.apply_to_model(r.model) for e in episodes]
    lat = np.array([e.variant.latency_substeps(r.model.opt.timestep, dt) for e in episodes])
    bias = np.stack([ev._observation_bias(e.variant) for e in episodes])

    def start_policy(state: np.ndarray, sens: np.ndarray, t: float) -> tuple[Any, np.ndarray]:
        """The MDP's memory from this state, as at an episode's (or WALKING's) start."""
        ms, _ = vreset(
            jnp.asarray(state),
            jnp.asarray(sens),
            jnp.stack([jax.random.PRNGKey(e.seed) for e in episodes]),
            jnp.asarray(np.stack([e.command_at(t) for e in episodes])),
            jnp.zeros((n, len(box_draw.AXES)), jnp.float32),  # a variant follows no DR draw
        )
        ms = ms._replace(
            imu_quat=jnp.asarray(np.stack([e.variant.imu_quat() for e in episodes]), jnp.float32),
            noise_scale=jnp.asarray([e.variant.noise_scale for e in episodes], jnp.float32),
        )
        return ms, np.asarray(vobserve(jnp.asarray(state), jnp.asarray(sens), ms)) + bias

    init = [_initial(m) for m in models]
    state = np.stack([s for s, _ in init])
    ms, obs = start_policy(state, np.stack([s for _, s in init]), 0.0)
    history = np.tile(r.default_q, (n, actuation.history_depth(int(lat.max()), sub), 1))
    roller = rollout.Rollout(nthread=nthread)
    datas = [mujoco.MjData(r.model) for _ in range(max(nthread, 1))]
    spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    pushes = _PushSchedule(episodes, r.model.nbody)
    st = np.zeros((n, sub, state.shape[1]))
    sd = np.zeros((n, sub, r.model.nsensordata))
    ticks = int(round(duration_s / dt))
    stand_ticks = int(round(stand_s / dt))
    t_log, ref_log, vel_log, base_log = [], [], [], []
    clear_log: list[np.ndarray] = []  # (n, 3) per tick: distance, pairs touching, sole lateral
    nq = r.model.nq
    alive = np.ones(n, bool)
    fall_t: list[float | None] = [None] * n
    reasons: list[list[str]] = [[] for _ in range(n)]
    qpos0 = ev.lay.qpos0
    for k in range(ticks):
        t = k * dt
        standing = k < stand_ticks
        if k == stand_ticks > 0:
            ms, obs = start_policy(state, sd[:, -1], t)
        action = ev.policy.action(obs)
        target = np.tile(r.default_q, (n, 1)) if standing else ev.policy.target(action)
        history = actuation.push_target(history, target, np)
        ctrl = actuation.substep_targets(history, lat, sub, np)
        xfrc = pushes.forces(t, r.model.opt.timestep, sub, state, qpos0)
        roller.rollout(
            models,
            datas,
            state,
            np.concatenate([ctrl, xfrc], axis=-1),
            control_spec=spec,
            nstep=sub,
            state=st,
            sensordata=sd,
            skip_checks=True,
        )
        state = st[:, -1].copy()
        state[:, 0] = 0.0  # time is not part of the MDP (the single-episode path reads 0 too)
        ref_now = np.stack([e.reference_at(t) for e in episodes])
        nxt = np.stack([e.command_at(t + dt) for e in episodes])
        out, ex = vstep(
            jnp.asarray(state), jnp.asarray(sd[:, -1]), ms, jnp.asarray(action), jnp.asarray(nxt)
        )
        if not standing:
            ms, obs = out.ms, np.asarray(out.obs) + bias
        ex = jax.device_get(ex)
        t_log.append(t + dt)
        ref_log.append(ref_now)
        vel_log.append(np.asarray(ex["vel"]))
        base_log.append(state[:, qpos0 : qpos0 + 3].copy())
        cl = [ev.clearance.measure(state[i, qpos0 : qpos0 + nq]) for i in range(n)]
        clear_log.append(
            np.array([(c.min_distance_m, c.pairs_touching, c.sole_lateral_m) for c in cl])
        )
        fell = np.asarray(ex["fell"]) & alive
        for i in np.flatnonzero(fell):
            fall_t[i] = t + dt
            reasons[i] = [name for name, v in ex["reasons"].items() if bool(v[i])]
        alive &= ~fell
        if not alive.any():
            break
    T = np.asarray(t_log)
    C, V, B, L = (np.stack(x, axis=1) for x in (ref_log, vel_log, base_log, clear_log))
    outs = []
    for i, e in enumerate(episodes):
        m = T <= (fall_t[i] if fall_t[i] is not None else np.inf)
        fell_i = fall_t[i] is not None
        outs.append(
            Outcome(
                e,
                T[m],
                C[i, m],
                V[i, m],
                B[i, m],
                fell_i,
                fall_t[i],
                reasons[i],
                stand_s,
                L[i, m, 0],
                L[i, m, 1].astype(int),
                L[i, m, 2],
            )
        )
    return outs
