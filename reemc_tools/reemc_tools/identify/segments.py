"""Which stretches of a recording the fits may use, and every reason to refuse one.

The node's /policy/state says when its excitation ran (`excitation.state` "running", then
"done"); joint and IMU samples say whether the robot stood still. A recording with a fall, a
walk, an aborted or missing excitation, too few samples or non-finite values is refused with a
message that names what is wrong.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from reemc_tools.identify.mount_fit import RestSegment
from reemc_tools.identify.recording import IdentifyError, Recording

#: the shortest excitation the servo fit accepts (s of samples)
MIN_EXCITATION_S = 4.0
#: the shortest standing rest the mount fit accepts (s), after `SETTLE_S` of held targets
MIN_REST_S = 3.0
SETTLE_S = 1.0
#: both soles loaded above this (N): standing on the floor; both below `HARNESS_MAX_N`: hanging
FLOOR_MIN_N = 50.0
HARNESS_MAX_N = 20.0
SUPPORTS = ("harness", "floor")


@dataclass(frozen=True)
class Excitation:
    t0: float
    t1: float
    support: str


def check_finite(rec: Recording) -> None:
    for label, t, arrays in (
        ("/joint_states", rec.joints.t, (rec.joints.q, rec.joints.qd)),
        ("IMU", rec.imu.t, (rec.imu.quat_wxyz,)),
        ("/joint_commands", rec.commands.t, (rec.commands.targets,)),
    ):
        if not np.all(np.isfinite(t)):
            raise IdentifyError(f"{rec.source}: {label} has non-finite stamps")
        for a in arrays:
            bad = ~np.all(np.isfinite(a.reshape(len(a), -1)), axis=1)
            if bad.any():
                i = int(np.argmax(bad))
                raise IdentifyError(
                    f"{rec.source}: {label} has non-finite samples ({int(bad.sum())}, the first "
                    f"at t={t[i]:.3f} s)"
                )


def check_modes(rec: Recording) -> None:
    """No fall, no walk anywhere in the recording."""
    if not rec.states:
        raise IdentifyError(
            f"{rec.source}: no /policy/state: the node's state (mode, excitation) is needed"
        )
    for s in rec.states:
        if s.mode == "WALKING":
            raise IdentifyError(
                f"{rec.source}: the robot was WALKING (t={rec.log_to_stamp(s.log_t):.2f} s): "
                "record the identification alone (STANDING and the excitation, no walk)"
            )
        if s.mode == "DAMPING" and s.reason in ("fall", "base_too_low"):
            raise IdentifyError(
                f"{rec.source}: the robot fell (DAMPING, {s.reason}, "
                f"t={rec.log_to_stamp(s.log_t):.2f} s): nothing in this recording is used"
            )


def excitations(rec: Recording, support: str | None) -> list[Excitation]:
    """Every completed excitation. Refuses an aborted one (a fault or stop ended it)."""
    out: list[Excitation] = []
    start: float | None = None
    for s in rec.states:
        st = (s.excitation or {}).get("state")
        if st == "running" and start is None:
            start = s.log_t
        elif start is not None and st != "running":
            if st != "done" or s.mode != "STANDING":
                raise IdentifyError(
                    f"{rec.source}: the excitation begun at "
                    f"t={rec.log_to_stamp(start):.2f} s did not complete (then {s.mode}, "
                    f"excitation {st!r}{', ' + s.reason if s.reason else ''})"
                )
            t0, t1 = rec.log_to_stamp(start), rec.log_to_stamp(s.log_t)
            out.append(Excitation(t0, t1, _support(rec, t0, t1, support)))
            start = None
    if start is not None:
        raise IdentifyError(
            f"{rec.source}: the excitation begun at t={rec.log_to_stamp(start):.2f} s never "
            "completed (the recording ends first)"
        )
    for e in out:
        n = int(np.sum((rec.joints.t >= e.t0) & (rec.joints.t <= e.t1)))
        dur = e.t1 - e.t0
        if dur < MIN_EXCITATION_S or n < 50:
            raise IdentifyError(
                f"{rec.source}: the excitation at t={e.t0:.2f} s is too short ({dur:.1f} s, "
                f"{n} joint samples; at least {MIN_EXCITATION_S} s)"
            )
        nc = int(np.sum((rec.commands.t >= e.t0) & (rec.commands.t <= e.t1)))
        if nc < 0.5 * n:
            raise IdentifyError(
                f"{rec.source}: only {nc} /joint_commands during the excitation at "
                f"t={e.t0:.2f} s for {n} joint samples: the commanded targets are missing"
            )
    return out


def _support(rec: Recording, t0: float, t1: float, given: str | None) -> str:
    if rec.feet is not None and len(rec.feet.t):
        sel = (rec.feet.t >= t0) & (rec.feet.t <= t1)
        if sel.any():
            fl = float(np.median(rec.feet.fz_left[sel]))
            fr = float(np.median(rec.feet.fz_right[sel]))
            if fl > FLOOR_MIN_N and fr > FLOOR_MIN_N:
                seen = "floor"
            elif abs(fl) < HARNESS_MAX_N and abs(fr) < HARNESS_MAX_N:
                seen = "harness"
            else:
                raise IdentifyError(
                    f"{rec.source}: at t={t0:.1f}-{t1:.1f} s the soles carry {fl:.0f} N and "
                    f"{fr:.0f} N: neither hanging free nor standing on both feet"
                )
            if given is not None and given != seen:
                raise IdentifyError(
                    f"{rec.source}: --support {given} but the foot sensors say {seen} "
                    f"({fl:.0f} N, {fr:.0f} N)"
                )
            return seen
    if given is None:
        raise IdentifyError(
            f"{rec.source}: cannot tell a harness from the floor: record /left_ankle_ft and "
            "/right_ankle_ft, or pass --support harness|floor"
        )
    return given


def rests(rec: Recording, support: str | None, excluded: Sequence[Excitation]) -> list[RestSegment]:
    """Standing still on the floor: STANDING, no excitation, targets held for SETTLE_S."""
    t = rec.joints.t
    ok = np.zeros(len(t), dtype=bool)
    # STANDING (from the states; each holds until the next)
    logs = np.array([s.log_t for s in rec.states])
    idx = np.clip(np.searchsorted(logs, rec.joints.log_t, side="right") - 1, 0, len(logs) - 1)
    standing = np.array(
        [
            rec.states[i].mode == "STANDING"
            and (rec.states[i].excitation or {}).get("state") != "running"
            and rec.joints.log_t[k] >= logs[0]
            for k, i in enumerate(idx)
        ]
    )
    ok = standing.copy()
    for e in excluded:
        ok &= ~((t >= e.t0 - 0.5) & (t <= e.t1 + SETTLE_S))
    # targets held: no command change within SETTLE_S before
    u = rec.commands.targets
    change = np.concatenate([[True], np.any(np.abs(np.diff(u, axis=0)) > 1e-9, axis=1)])
    t_change = rec.commands.t[change]
    last = np.searchsorted(t_change, t, side="right") - 1
    held = np.where(last >= 0, t - t_change[np.clip(last, 0, None)], -1.0)
    ok &= held >= SETTLE_S
    out: list[RestSegment] = []
    i = 0
    while i < len(t):
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(t) and ok[j + 1]:
            j += 1
        t0, t1 = float(t[i]), float(t[j])
        try:
            floor = t1 - t0 >= MIN_REST_S and _support(rec, t0, t1, support) == "floor"
        except IdentifyError:  # neither hanging nor standing (being lowered): not a rest
            floor = False
        if floor:
            sel = (rec.imu.t >= t0) & (rec.imu.t <= t1)
            out.append(
                RestSegment(
                    t0,
                    t1,
                    rec.joints.q[i : j + 1],
                    rec.imu.quat_wxyz[sel],
                    label=f"{rec.source} {t0:.1f}-{t1:.1f} s",
                )
            )
        i = j + 1
    return out
