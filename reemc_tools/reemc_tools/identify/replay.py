"""Replay recorded targets into the MJCF: the simulated joint trajectories a parameter set gives.

The model is the bridge's own: the project's MJCF in the harness the bridge hangs the robot in
(`sim_bridge.harness`), with the servo gains a `sim_bridge.variant.Variant` sets
(`apply_to_model`, the one place a variant becomes physics). Each window starts from the
recorded joint state (multiple shooting) and runs open loop on the recorded targets, delayed by
the latency in continuous seconds: a target that starts acting inside a physics step acts for
its share of that step (a latency on the physics grid plays exactly as the bridge plays it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_filter
from sim_bridge import harness
from sim_bridge.model import MODEL_PATH, STAND_KEY
from sim_bridge.variant import Variant

from reemc_tools.identify.recording import CommandSeries, IdentifyError, JointSeries

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ServoParams:
    """Latency (s) and gain scales: one pair for every leg joint, times a factor per joint."""

    latency_s: float = 0.0
    kp_scale: float = 1.0
    kd_scale: float = 1.0
    joint_kp: tuple[float, ...] = ()
    joint_kd: tuple[float, ...] = ()

    def variant(self, joint_names: Sequence[str]) -> Variant:
        per = ()
        if self.joint_kp or self.joint_kd:
            kp = self.joint_kp or (1.0,) * len(joint_names)
            kd = self.joint_kd or (1.0,) * len(joint_names)
            per = tuple((n, a, b) for n, a, b in zip(joint_names, kp, kd, strict=True))
        return Variant(
            name="fit", kp_scale=self.kp_scale, kd_scale=self.kd_scale, joint_gain_scale=per
        )


@dataclass(frozen=True)
class Window:
    """Samples i0..i1 (inclusive) of the joint series; residuals from `first` on."""

    i0: int
    i1: int
    first: int


def windows_over(
    t: FloatArray, start_s: float, end_s: float, length_s: float, burn_in_s: float
) -> list[Window]:
    """Windows of `length_s` covering [start_s, end_s] whose scored parts (after `burn_in_s`,
    while the start state's error decays) tile it without overlap."""
    out: list[Window] = []
    step = length_s - burn_in_s
    if step <= 0:
        raise ValueError("window length must exceed the burn-in")
    a = start_s
    while a + burn_in_s + 0.25 * step <= end_s:
        i0 = int(np.searchsorted(t, a))
        i1 = int(np.searchsorted(t, min(a + length_s, end_s), side="right")) - 1
        first = int(np.searchsorted(t, a + burn_in_s))
        if i1 > first > i0:
            out.append(Window(i0, i1, first))
        a += step
    return out


def smoothed_state(js: JointSeries, i: int, half_window: int = 4) -> tuple[FloatArray, FloatArray]:
    """Joint position and velocity at sample i from a local cubic fit of the positions
    (Savitzky-Golay): the start state of a window, less noisy than one raw sample."""
    lo, hi = max(0, i - half_window), min(len(js.t), i + half_window + 1)
    if hi - lo < 5:
        return js.q[i].copy(), js.qd[i].copy()
    seg = js.q[lo:hi]
    dt = float(np.median(np.diff(js.t[lo:hi])))
    n = hi - lo if (hi - lo) % 2 == 1 else hi - lo - 1
    seg = seg[:n]
    j = min(i - lo, n - 1)
    q = savgol_filter(seg, n, 3, axis=0, mode="interp")[j]
    qd = savgol_filter(seg, n, 3, deriv=1, delta=dt, axis=0, mode="interp")[j]
    return q, qd


class Replay:
    """Simulated joint positions at the recorded sample times of `windows`, per parameter set."""

    def __init__(
        self,
        joints: JointSeries,
        commands: CommandSeries,
        joint_names: Sequence[str],
        windows: Sequence[Window],
        base_quat_wxyz: FloatArray | None = None,
        model_path: str = str(MODEL_PATH),
    ) -> None:
        if not windows:
            raise IdentifyError("no replay window: the excitation holds too few samples")
        self.base = harness.harness_model(model_path)
        m = self.base
        self.dt = float(m.opt.timestep)
        names = [
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0]))
            for a in range(m.nu)
        ]
        if list(joint_names) != names:
            raise IdentifyError(f"joint order {list(joint_names)} is not the MJCF's {names}")
        self.joint_names = tuple(names)
        jids = [int(m.actuator_trnid[a, 0]) for a in range(m.nu)]
        self.qadr = np.array([m.jnt_qposadr[j] for j in jids])
        self.vadr = np.array([m.jnt_dofadr[j] for j in jids])
        self.js, self.cmd, self.windows = joints, commands, list(windows)
        quat = np.array([1.0, 0.0, 0.0, 0.0]) if base_quat_wxyz is None else base_quat_wxyz
        self.base_quat = quat / np.linalg.norm(quat)
        # the harness holds the base where the state puts it (height is irrelevant: no contact)
        self.base_pos = np.array([0.0, 0.0, 1.5])
        harness.hold(m, self.base_pos, self.base_quat)
        key = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY))
        d = mujoco.MjData(m)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._spec = spec
        self._qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        starts, self.nstep = [], []
        for w in self.windows:
            mujoco.mj_resetDataKeyframe(m, d, key)
            d.qpos[0:3], d.qpos[3:7] = self.base_pos, self.base_quat
            d.qvel[:] = 0.0
            q0, qd0 = smoothed_state(joints, w.i0)
            d.qpos[self.qadr], d.qvel[self.vadr] = q0, qd0
            d.time = 0.0
            st = np.empty(mujoco.mj_stateSize(m, spec))
            mujoco.mj_getState(m, d, st, spec)
            starts.append(st)
            self.nstep.append(math.ceil((joints.t[w.i1] - joints.t[w.i0]) / self.dt - 1e-9))
        self.initial = np.array(starts)
        self.max_step = max(self.nstep)
        self._datas = [mujoco.MjData(m) for _ in range(2)]

    # -- controls ---------------------------------------------------------------------------

    def controls(self, latency_s: float) -> FloatArray:
        """(windows, steps, nu): each physics step's mean target over the step."""
        tk = self.cmd.t + latency_s  # when target k starts acting
        u = self.cmd.targets
        seg = np.diff(tk)
        cum = np.concatenate([np.zeros((1, u.shape[1])), np.cumsum(u[:-1] * seg[:, None], axis=0)])

        def integral(t: FloatArray) -> FloatArray:
            k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 1)
            before = t < tk[0]  # before the first command: its target (the node held it)
            val = cum[k] + u[k] * (t - tk[k])[:, None]
            val[before] = u[0] * (t[before] - tk[0])[:, None]
            return val

        out = np.empty((len(self.windows), self.max_step, u.shape[1]))
        for i, w in enumerate(self.windows):
            t0 = self.js.t[w.i0]
            edges = t0 + self.dt * np.arange(self.max_step + 1)
            F = integral(edges)
            out[i] = np.diff(F, axis=0) / self.dt
        return out

    # -- simulation -------------------------------------------------------------------------

    def simulate(self, params: Sequence[ServoParams]) -> list[FloatArray]:
        """For each parameter set, the simulated positions at the scored samples of every window,
        stacked (samples, nu) in window order (the measured counterpart: `measured()`)."""
        nw = len(self.windows)
        models, ctrls = [], []
        for p in params:
            mp = p.variant(self.joint_names).apply_to_model(self.base)
            # apply_to_model's mj_setConst puts the weld back at qpos0: hold it here again
            harness.hold(mp, self.base_pos, self.base_quat)
            models += [mp] * nw
            ctrls.append(self.controls(p.latency_s))
        ctrl = np.concatenate(ctrls, axis=0)
        init = np.tile(self.initial, (len(params), 1))
        state, _ = mujoco.rollout.rollout(
            models, self._datas, init, ctrl, control_spec=mujoco.mjtState.mjSTATE_CTRL
        )
        qpos = state[:, :, self._qpos_at + self.qadr]  # (batch, steps, nu), after each step
        out = []
        for b in range(len(params)):
            parts = []
            for i, w in enumerate(self.windows):
                traj = qpos[b * nw + i]
                t0 = self.js.t[w.i0]
                ts = t0 + self.dt * np.arange(1, self.max_step + 1)
                tq = self.js.t[w.first : w.i1 + 1]
                parts.append(
                    np.stack([np.interp(tq, ts, traj[:, j]) for j in range(traj.shape[1])], 1)
                )
            out.append(np.concatenate(parts, axis=0))
        return out

    def measured(self) -> FloatArray:
        return np.concatenate([self.js.q[w.first : w.i1 + 1] for w in self.windows], axis=0)

    def sample_times(self) -> FloatArray:
        return np.concatenate([self.js.t[w.first : w.i1 + 1] for w in self.windows])
