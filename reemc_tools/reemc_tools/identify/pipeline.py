"""The whole identification over loaded recordings (pure: no files).

Order matters: the mount comes first (standing rests), since the harness fit needs the base's
tilt, which the IMU gives only through its mount.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from reemc_tools.identify import segments
from reemc_tools.identify.mount_fit import (
    MountFit,
    SoleKinematics,
    fit_mount,
    quat_matrix,
    rpy_matrix,
)
from reemc_tools.identify.recording import IdentifyError, Recording
from reemc_tools.identify.replay import Replay, windows_over
from reemc_tools.identify.servo_fit import ServoFit, fit_servos

WINDOW_S = 3.0
BURN_IN_S = 0.6


@dataclass
class Outcome:
    ident: dict[str, Any]
    replay: Replay | None
    servo: ServoFit | None
    mount: MountFit | None


def identify(
    recs: Sequence[Recording],
    support: str | None = None,
    configured_mount_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    per_joint: bool = True,
) -> Outcome:
    if not recs:
        raise IdentifyError("no recording given")
    names = recs[0].joint_names
    notes: list[str] = []
    harness: list[tuple[Recording, segments.Excitation]] = []
    rests = []
    for r in recs:
        segments.check_finite(r)
        segments.check_modes(r)
        ex = segments.excitations(r, support)
        for e in ex:
            if e.support == "harness":
                harness.append((r, e))
            else:
                notes.append(
                    f"{r.source}: the excitation at t={e.t0:.1f} s was played standing on the "
                    "floor; the servo fit uses harness excitations only (feet off the ground, "
                    "base fixed), so it served the rest detection alone"
                )
        rests += segments.rests(r, support, ex)
    if not any(segments.excitations(r, support) for r in recs):
        raise IdentifyError(
            "no excitation in "
            + ", ".join(r.source for r in recs)
            + ": the node's /policy/state never reports excitation 'running' (play it with "
            "the operator request `excite`, robot STANDING, harness on)"
        )

    ident: dict[str, Any] = {
        "latency_s": None,
        "latency_sigma_s": None,
        "kp_scale": None,
        "kp_scale_sigma": None,
        "kd_scale": None,
        "kd_scale_sigma": None,
        "imu_rpy_deg": None,
        "imu_sigma_deg": None,
        "imu_mount_error_deg": None,
        "configured_imu_rpy_deg": list(configured_mount_deg),
        "sources": [r.source for r in recs],
    }
    mount: MountFit | None = None
    mount_rpy = configured_mount_deg
    if rests:
        mount = fit_mount(
            rests,
            SoleKinematics(names),
            yaw_deg=configured_mount_deg[2],
            guess_rpy_deg=(configured_mount_deg[0], configured_mount_deg[1]),
        )
        mount_rpy = (mount.roll_deg, mount.pitch_deg, configured_mount_deg[2])
        R_err = rpy_matrix(*np.radians(configured_mount_deg)).T @ rpy_matrix(*np.radians(mount_rpy))
        err = Rotation.from_matrix(R_err).as_euler("xyz", degrees=True)
        ident.update(
            imu_rpy_deg=[mount.roll_deg, mount.pitch_deg, None],
            imu_sigma_deg=[mount.roll_sigma_deg, mount.pitch_sigma_deg],
            imu_mount_error_deg=[float(err[0]), float(err[1])],
            imu_method=(
                f"IMU mount from gravity at rest against the forward kinematics, both soles "
                f"flat ({mount.n_samples} IMU samples, soles within "
                f"{mount.sole_mismatch_deg:.2f} deg of each other): {mount.method}"
            ),
            floor_slope_deg=(
                None
                if mount.floor_roll_deg is None
                else [mount.floor_roll_deg, mount.floor_pitch_deg]
            ),
        )
    else:
        notes.append(
            "no standing rest (STANDING still on both feet for "
            f"{segments.SETTLE_S + segments.MIN_REST_S:.0f} s): IMU mount not identified"
        )

    servo: ServoFit | None = None
    replay: Replay | None = None
    if harness:
        if len(harness) > 1:
            notes.append(f"{len(harness)} harness excitations; the first is fitted")
        r, e = harness[0]
        Rm = rpy_matrix(*np.radians(mount_rpy))
        sel = (r.imu.t >= e.t0) & (r.imu.t <= e.t1)
        tilt = Rotation.from_matrix(
            np.stack([quat_matrix(q) @ Rm.T for q in r.imu.quat_wxyz[sel]])
        ).mean()
        yaw = tilt.as_euler("ZYX")[0]
        base = (Rotation.from_euler("Z", -yaw) * tilt).as_quat()  # x y z w, yaw removed
        wins = windows_over(r.joints.t, e.t0, e.t1, WINDOW_S, BURN_IN_S)
        replay = Replay(
            r.joints, r.commands, names, wins, np.array([base[3], base[0], base[1], base[2]])
        )
        servo = fit_servos(replay, per_joint=per_joint)
        ident.update(
            latency_s=servo.latency_s.value,
            latency_sigma_s=servo.latency_s.sigma,
            kp_scale=servo.kp_scale.value,
            kp_scale_sigma=servo.kp_scale.sigma,
            kd_scale=servo.kd_scale.value,
            kd_scale_sigma=servo.kd_scale.sigma,
            joint_kp_scale={n: servo.kp_scale.value * v.value for n, v in servo.joint_kp.items()},
            joint_kd_scale={n: servo.kd_scale.value * v.value for n, v in servo.joint_kd.items()},
            joint_kp_sigma={
                n: _f(servo.kp_scale.value * v.sigma) for n, v in servo.joint_kp.items()
            },
            joint_kd_sigma={
                n: _f(servo.kd_scale.value * v.sigma) for n, v in servo.joint_kd.items()
            },
            joint_supported=servo.joint_supported,
            rms_before_rad=servo.rms_before_rad,
            rms_after_rad=servo.rms_after_rad,
            rms_per_joint_rad=servo.rms_per_joint_rad,
            n_windows=servo.n_windows,
            servo_method=(
                f"latency and servo gains by multiple shooting: {servo.n_windows} windows of "
                f"{WINDOW_S:g} s from the recorded joint state ({BURN_IN_S:g} s burn-in not "
                f"scored), harness (base fixed), {servo.n_samples} joint samples, "
                "scipy least_squares (grid start, global pair, then per joint)"
            ),
        )
    else:
        notes.append(
            "no harness excitation: latency and servo gains not identified (play `excite` with "
            "the robot hanging in its harness, feet off the ground)"
        )
    ident["notes"] = notes
    return Outcome(ident, replay, servo, mount)


def _f(x: float) -> float | None:
    return x if math.isfinite(x) else None
