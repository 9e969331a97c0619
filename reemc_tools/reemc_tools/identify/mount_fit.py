"""The IMU's mount roll and pitch: gravity at rest against the legs' forward kinematics.

Standing still with both soles flat on the floor, the MJCF's forward kinematics of the measured
joint angles give gravity in `base_link` (`R_base_sole · (0, 0, -1)` for a level floor); the
IMU gives it in its own frame (`R_imu^T · (0, 0, -1)` from its orientation). The mount `R_m`
(IMU frame in base_link, ROS rpy) maps one onto the other. Gravity cannot show a rotation about
itself, so the mount's yaw is not observable and is held at the configured value.

A floor slope is fixed to the world, a mount error to the body: one standing measurement cannot
tell them apart (the floor is taken as level), two with the robot turned about 180 deg in yaw
between them can (the slope's effect changes sign, the mount's does not), and the fit then
solves for both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from sim_bridge.model import MODEL_PATH

from reemc_tools.identify.recording import IdentifyError

FloatArray = npt.NDArray[np.float64]

#: both soles flat on one plane: their orientations may differ by at most this (deg)
MAX_SOLE_MISMATCH_DEG = 1.0
#: two headings this close to 180 deg apart separate a floor slope from the mount
OPPOSITE_TOLERANCE_DEG = 30.0


@dataclass(frozen=True)
class RestSegment:
    """A still, standing stretch: joint angles (n, nj) and IMU quaternions w x y z (m, 4)."""

    t0: float
    t1: float
    q: FloatArray
    imu_quat_wxyz: FloatArray
    label: str = ""


@dataclass(frozen=True)
class MountFit:
    roll_deg: float
    pitch_deg: float
    yaw_deg: float  # held, not fitted
    roll_sigma_deg: float
    pitch_sigma_deg: float
    method: str  # "level floor assumed" or "floor slope separated (2 headings)"
    floor_roll_deg: float | None
    floor_pitch_deg: float | None
    headings_deg: tuple[float, ...]
    sole_mismatch_deg: float
    residual_deg: float
    n_samples: int


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """ROS fixed-axis rpy: R = Rz(yaw) Ry(pitch) Rx(roll) (the variant's and node's convention)."""
    return Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()


def quat_matrix(wxyz: FloatArray) -> FloatArray:
    w, x, y, z = wxyz
    return Rotation.from_quat([x, y, z, w]).as_matrix()


class SoleKinematics:
    """Sole orientations in base_link from joint angles: the MJCF's own forward kinematics."""

    def __init__(self, joint_names: Sequence[str], model_path: str = str(MODEL_PATH)) -> None:
        m = mujoco.MjModel.from_xml_path(model_path)
        self.m, self.d = m, mujoco.MjData(m)
        self.qadr = []
        for n in joint_names:
            j = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n))
            if j < 0:
                raise IdentifyError(f"joint {n!r} is not in the MJCF")
            self.qadr.append(int(m.jnt_qposadr[j]))
        self.soles = []
        for side in ("left", "right"):
            s = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{side}_sole"))
            if s < 0:
                raise IdentifyError(f"the MJCF has no site {side}_sole")
            self.soles.append(s)

    def soles_in_base(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        d = self.d
        d.qpos[:] = self.m.qpos0
        d.qpos[0:3] = 0.0
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.m, d)
        left, right = (d.site_xmat[s].reshape(3, 3).copy() for s in self.soles)
        return left, right


def _angle_deg(a: FloatArray, b: FloatArray) -> float:
    return math.degrees(Rotation.from_matrix(a.T @ b).magnitude())


def fit_mount(
    segments: Sequence[RestSegment],
    kin: SoleKinematics,
    yaw_deg: float = 0.0,
    guess_rpy_deg: tuple[float, float] | None = None,
) -> MountFit:
    if not segments:
        raise IdentifyError("no standing rest to take gravity from")
    down = np.array([0.0, 0.0, -1.0])
    g_sole, g_imu, seg_of, mismatch = [], [], [], 0.0
    for k, s in enumerate(segments):
        # FK at the segment's mean joint angles (still: the angles hardly change)
        left, right = kin.soles_in_base(np.mean(s.q, axis=0))
        mis = _angle_deg(left, right)
        mismatch = max(mismatch, mis)
        if mis > MAX_SOLE_MISMATCH_DEG:
            raise IdentifyError(
                f"standing rest {s.label or k} ({s.t0:.1f}-{s.t1:.1f} s): the soles are "
                f"{mis:.2f} deg apart in the forward kinematics (> {MAX_SOLE_MISMATCH_DEG}), "
                "so they are not both flat on one floor"
            )
        r_bs = Rotation.from_matrix(np.stack([left, right])).mean().as_matrix()
        for qi in s.imu_quat_wxyz:
            g_sole.append(r_bs)
            g_imu.append(quat_matrix(qi).T @ down)
            seg_of.append(k)
    R_bs = np.array(g_sole)
    gi = np.array(g_imu)
    seg = np.array(seg_of)
    yaw = math.radians(yaw_deg)

    def residual(x: FloatArray, headings: FloatArray | None) -> FloatArray:
        Rm = rpy_matrix(x[0], x[1], yaw)
        if headings is None:
            g_s = np.tile(down, (len(gi), 1))
        else:
            Rf = rpy_matrix(x[2], x[3], 0.0)
            g_w = Rf.T @ down  # gravity in the floor's frame
            g_s = np.stack([rz(-h) @ g_w for h in headings[seg]])
        g_b = np.einsum("nij,nj->ni", R_bs, g_s)
        return (np.einsum("ij,nj->ni", Rm, gi) - g_b).ravel()

    # gravity cannot see a turn about itself, so (r, p) and (r + pi, pi - p) with a half turn
    # of yaw fit alike: search near the configured mount only (within 45 deg)
    g0 = np.radians(guess_rpy_deg if guess_rpy_deg is not None else (0.0, 0.0))
    span = math.radians(45.0)
    best = least_squares(residual, g0, args=(None,), bounds=(g0 - span, g0 + span))
    Rm = rpy_matrix(best.x[0], best.x[1], yaw)
    # each segment's heading: the yaw of base_link = R_imu R_m^T
    headings = []
    for s in segments:
        R = quat_matrix(s.imu_quat_wxyz[len(s.imu_quat_wxyz) // 2]) @ Rm.T
        headings.append(math.atan2(R[1, 0], R[0, 0]))
    h = np.array(headings)
    opposite = any(
        abs(abs(_wrap(h[i] - h[j])) - math.pi) < math.radians(OPPOSITE_TOLERANCE_DEG)
        for i in range(len(h))
        for j in range(i)
    )
    floor: tuple[float, float] | None = None
    if opposite:
        x0 = np.concatenate([best.x, [0.0, 0.0]])
        lo = np.concatenate([g0 - span, [-span, -span]])
        best = least_squares(residual, x0, args=(h,), bounds=(lo, -lo + 2 * np.r_[g0, 0, 0]))
        floor = (math.degrees(best.x[2]), math.degrees(best.x[3]))
        method = (
            f"floor slope separated: {len(segments)} standing measurements, headings "
            + ", ".join(f"{math.degrees(x):.0f}" for x in h)
            + " deg"
        )
    else:
        method = (
            "level floor assumed: one heading only (a floor slope would read as mount error; "
            "record a second standing rest with the robot turned 180 deg to separate them)"
        )
    n = len(best.x)
    J, r = best.jac, best.fun
    s2 = float(r @ r) / max(len(r) - n, 1)
    try:
        sig = np.sqrt(np.clip(np.diag(np.linalg.inv(J.T @ J) * s2), 0.0, None))
    except np.linalg.LinAlgError:
        sig = np.full(n, np.inf)
    roll, pitch = (math.degrees(_wrap(v)) for v in best.x[:2])
    return MountFit(
        roll_deg=roll,
        pitch_deg=pitch,
        yaw_deg=yaw_deg,
        roll_sigma_deg=math.degrees(sig[0]),
        pitch_sigma_deg=math.degrees(sig[1]),
        method=method,
        floor_roll_deg=floor[0] if floor else None,
        floor_pitch_deg=floor[1] if floor else None,
        headings_deg=tuple(math.degrees(x) for x in h),
        sole_mismatch_deg=mismatch,
        residual_deg=math.degrees(math.sqrt(2 * best.cost / max(len(gi), 1))),
        n_samples=len(gi),
    )


def rz(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
