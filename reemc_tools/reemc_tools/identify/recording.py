"""What a bag holds for the identification, as plain arrays (no bag I/O in here).

`Recording` is built by `bagio.load` from a rosbag2 and by tests directly. Times are seconds on
the robot's sensor clock (header stamps of /joint_states); each command carries the stamp of the
sensor sample it answered (`reference_times`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class IdentifyError(ValueError):
    """Input the identification cannot use; the message names what is missing or wrong."""


@dataclass(frozen=True)
class JointSeries:
    """Joint samples in the model's joint order: t (n,), q and qd (n, nj)."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    log_t: FloatArray  # the recorder's receive time (s), for matching against commands


@dataclass(frozen=True)
class ImuSeries:
    """IMU samples as the IMU reports them (its own frame): quaternion w x y z, gyro, accel."""

    t: FloatArray
    quat_wxyz: FloatArray
    gyro: FloatArray
    acc: FloatArray
    frame_id: str = ""


@dataclass(frozen=True)
class CommandSeries:
    """Position targets in the model's joint order. `t` is the sensor stamp each answered."""

    t: FloatArray
    targets: FloatArray


@dataclass(frozen=True)
class StateSample:
    """One /policy/state payload, at the recorder's log time `log_t` (s, the joint series'
    log clock) and the node's `time_s`."""

    log_t: float
    mode: str
    excitation: dict[str, Any] | None
    reason: str | None = None


@dataclass(frozen=True)
class FootLoad:
    """Vertical sole forces (N), for harness / floor detection."""

    t: FloatArray
    fz_left: FloatArray
    fz_right: FloatArray


@dataclass(frozen=True)
class Recording:
    source: str
    joint_names: tuple[str, ...]
    joints: JointSeries
    imu: ImuSeries
    commands: CommandSeries
    states: tuple[StateSample, ...]
    feet: FootLoad | None = None
    #: the bridge's latched /sim/variant (a simulated robot): for the self-test's comparison
    #: only, never used by the fit
    sim_variant: dict[str, Any] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def log_to_stamp(self, log_t: float) -> float:
        """The joint stamp of the sample logged nearest before `log_t` (a state's time)."""
        i = int(np.searchsorted(self.joints.log_t, log_t, side="right")) - 1
        i = min(max(i, 0), len(self.joints.t) - 1)
        return float(self.joints.t[i])


def reference_times(
    cmd_stamps: FloatArray, cmd_log_t: FloatArray, js_stamps: FloatArray, js_log_t: FloatArray
) -> FloatArray:
    """The sensor stamp each command answered.

    A command stamped with a joint sample's exact stamp (lockstep; PAL's trajectories in
    lockstep) answered that sample. Otherwise (a real-time node stamps its tick's wall time)
    it answered the newest joint sample the recorder had logged before the command: the latency
    fitted then includes the node's own compute and transport."""
    exact = set(np.round(js_stamps * 1e9).astype(np.int64).tolist())
    out = np.empty(len(cmd_stamps))
    for k, (s, lt) in enumerate(zip(cmd_stamps, cmd_log_t, strict=True)):
        if round(float(s) * 1e9) in exact:
            out[k] = s
        else:
            i = int(np.searchsorted(js_log_t, lt, side="right")) - 1
            out[k] = js_stamps[max(i, 0)]
    return out
