"""Fit latency and servo gain scales: simulated against recorded joint trajectories.

Three stages, each scipy's `least_squares` (trust-region reflective, bounded):
1. a coarse grid over latency x kp x kd (the cost is not convex in latency: a wrong start can
   settle a whole period off), the best point starting
2. the global fit of (latency, kp scale, kd scale), then
3. per joint kp and kd factors on top (with the latency free), kept only where the data pins
   them (1 sigma under `SUPPORTED_REL_SIGMA`).
Every Jacobian is forward differences, all perturbed models simulated in one batched rollout.
Uncertainties are 1 sigma from the Jacobian at the optimum, scaled by the residual variance.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from reemc_tools.identify.replay import Replay, ServoParams

FloatArray = npt.NDArray[np.float64]

LATENCY_BOUNDS_S = (0.0, 0.2)
SCALE_BOUNDS = (0.2, 3.0)
#: a per-joint factor counts as identified when its 1 sigma is below this (relative)
SUPPORTED_REL_SIGMA = 0.05
GRID_LATENCY_S = tuple(0.01 * i for i in range(0, 11))
GRID_KP = (0.5, 0.8, 1.2, 1.7)
GRID_KD = (0.6, 1.0, 1.5)


@dataclass(frozen=True)
class Estimate:
    value: float
    sigma: float


@dataclass(frozen=True)
class ServoFit:
    latency_s: Estimate
    kp_scale: Estimate
    kd_scale: Estimate
    #: per joint (name -> factor on top of the scale), with sigma and whether the data pins it
    joint_kp: dict[str, Estimate]
    joint_kd: dict[str, Estimate]
    joint_supported: dict[str, bool]
    rms_before_rad: float
    rms_after_rad: float
    rms_per_joint_rad: dict[str, float]
    n_samples: int
    n_windows: int
    params: ServoParams = field(default_factory=ServoParams)
    global_params: ServoParams = field(default_factory=ServoParams)


def _residual_fn(
    replay: Replay, to_params: Callable[[FloatArray], ServoParams]
) -> tuple[Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray]]:
    meas = replay.measured()

    def res_many(xs: Sequence[FloatArray]) -> list[FloatArray]:
        sims = replay.simulate([to_params(x) for x in xs])
        return [(s - meas).ravel() for s in sims]

    def fun(x: FloatArray) -> FloatArray:
        return res_many([x])[0]

    def jac(x: FloatArray) -> FloatArray:
        h = np.maximum(1e-3 * np.abs(x), 1e-4)
        xs = [x.copy()] + [x + h[i] * np.eye(len(x))[i] for i in range(len(x))]
        rs = res_many(xs)
        return np.stack([(rs[i + 1] - rs[0]) / h[i] for i in range(len(x))], axis=1)

    return fun, jac


def _sigmas(result: object, n_params: int) -> FloatArray:
    J = result.jac  # type: ignore[attr-defined]
    r = result.fun  # type: ignore[attr-defined]
    dof = max(len(r) - n_params, 1)
    s2 = float(r @ r) / dof
    try:
        cov = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        return np.full(n_params, np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def rms(replay: Replay, p: ServoParams) -> float:
    d = replay.simulate([p])[0] - replay.measured()
    return float(np.sqrt(np.mean(d**2)))


def grid_start(replay: Replay) -> ServoParams:
    """The best point of the coarse grid (all simulated in batches)."""
    cands = [
        ServoParams(latency_s=lat, kp_scale=kp, kd_scale=kd)
        for lat, kp, kd in itertools.product(GRID_LATENCY_S, GRID_KP, GRID_KD)
    ]
    meas = replay.measured()
    best, best_cost = cands[0], np.inf
    for i in range(0, len(cands), 12):
        batch = cands[i : i + 12]
        for p, s in zip(batch, replay.simulate(batch), strict=True):
            c = float(np.sum((s - meas) ** 2))
            if c < best_cost:
                best, best_cost = p, c
    return best


def fit_servos(replay: Replay, per_joint: bool = True) -> ServoFit:
    names = replay.joint_names
    nj = len(names)
    nominal = ServoParams()
    rms_before = rms(replay, nominal)
    start = grid_start(replay)

    # stage 2: one pair for every joint
    def g(x: FloatArray) -> ServoParams:
        return ServoParams(latency_s=float(x[0]), kp_scale=float(x[1]), kd_scale=float(x[2]))

    fun, jac = _residual_fn(replay, g)
    x0 = np.array([start.latency_s, start.kp_scale, start.kd_scale])
    lo = [LATENCY_BOUNDS_S[0], SCALE_BOUNDS[0], SCALE_BOUNDS[0]]
    hi = [LATENCY_BOUNDS_S[1], SCALE_BOUNDS[1], SCALE_BOUNDS[1]]
    r1 = least_squares(
        fun, x0, jac=jac, bounds=(lo, hi), x_scale=[0.01, 0.1, 0.1], method="trf", xtol=1e-8
    )
    s1 = _sigmas(r1, 3)
    glob = g(r1.x)
    params = glob
    joint_kp = {n: Estimate(1.0, float("nan")) for n in names}
    joint_kd = {n: Estimate(1.0, float("nan")) for n in names}
    supported = dict.fromkeys(names, False)
    lat = Estimate(float(r1.x[0]), float(s1[0]))

    if per_joint:
        # stage 3: latency and a factor per joint on top of the global pair
        def pj(x: FloatArray) -> ServoParams:
            return ServoParams(
                latency_s=float(x[0]),
                kp_scale=glob.kp_scale,
                kd_scale=glob.kd_scale,
                joint_kp=tuple(float(v) for v in x[1 : 1 + nj]),
                joint_kd=tuple(float(v) for v in x[1 + nj :]),
            )

        fun3, jac3 = _residual_fn(replay, pj)
        x0 = np.concatenate([[glob.latency_s], np.ones(2 * nj)])
        lo3 = [LATENCY_BOUNDS_S[0]] + [0.3] * (2 * nj)
        hi3 = [LATENCY_BOUNDS_S[1]] + [3.0] * (2 * nj)
        r3 = least_squares(
            fun3, x0, jac=jac3, bounds=(lo3, hi3), x_scale=[0.01] + [0.1] * (2 * nj), max_nfev=12
        )
        s3 = _sigmas(r3, 1 + 2 * nj)
        for i, n in enumerate(names):
            joint_kp[n] = Estimate(float(r3.x[1 + i]), float(s3[1 + i]))
            joint_kd[n] = Estimate(float(r3.x[1 + nj + i]), float(s3[1 + nj + i]))
            supported[n] = bool(
                s3[1 + i] < SUPPORTED_REL_SIGMA * r3.x[1 + i]
                and s3[1 + nj + i] < SUPPORTED_REL_SIGMA * r3.x[1 + nj + i]
            )
        params = pj(r3.x)
        lat = Estimate(float(r3.x[0]), float(s3[0]))

    d = replay.simulate([params])[0] - replay.measured()
    return ServoFit(
        latency_s=lat,
        kp_scale=Estimate(glob.kp_scale, float(s1[1])),
        kd_scale=Estimate(glob.kd_scale, float(s1[2])),
        joint_kp=joint_kp,
        joint_kd=joint_kd,
        joint_supported=supported,
        rms_before_rad=rms_before,
        rms_after_rad=float(np.sqrt(np.mean(d**2))),
        rms_per_joint_rad={n: float(np.sqrt(np.mean(d[:, i] ** 2))) for i, n in enumerate(names)},
        n_samples=int(d.size),
        n_windows=len(replay.windows),
        params=params,
        global_params=glob,
    )
