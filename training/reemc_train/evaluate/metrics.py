"""What an episode measured: tracking errors, contact against the clock, slip, drift."""

from __future__ import annotations

from typing import Any

import numpy as np

from reemc_train.evaluate.rollout import Trace

SETTLE_S = 2.0  # `err_*` leave out the first 2 s (start from standing); `err_*_full` do not


def tracking(
    t: np.ndarray, cmd: np.ndarray, vel: np.ndarray, since_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ticks judged: from `SETTLE_S` after `since_s`, all if none; mean |cmd - vel| per axis
    over them; the same over the whole run)."""
    keep = t >= since_s + SETTLE_S
    if keep.sum() == 0:
        keep = np.ones_like(t, bool)
    return keep, np.abs(cmd[keep] - vel[keep]).mean(axis=0), np.abs(cmd - vel).mean(axis=0)


def summarize(tr: Trace) -> dict[str, Any]:
    t = np.asarray(tr.t)
    cmd, vel = np.asarray(tr.cmd), np.asarray(tr.vel)
    contact, stance = np.asarray(tr.contact, bool), np.asarray(tr.stance, bool)
    fs = np.asarray(tr.foot_speed)
    cs = np.asarray(tr.contact_slip)
    base = np.asarray(tr.base)
    keep, err, err_full = tracking(t, cmd, vel)
    match = (contact[keep] == stance[keep]).mean(axis=0)
    loaded = max(contact[keep].sum(), 1)
    slip = float((cs[keep] * contact[keep]).sum() / loaded)
    site = float((fs[keep] * contact[keep]).sum() / loaded)
    # steps taken (a foot leaving the floor): at a zero command a robot that "stands" by
    # stepping on the spot shows here, not in its contact match alone
    judged = contact[keep]
    liftoffs = (judged[:-1] & ~judged[1:]).sum(axis=0)
    return {
        "command": cmd[0].tolist(),
        "fell": tr.fell,
        "fall_time_s": tr.fall_time,
        "fall_reasons": tr.fall_reasons,
        "duration_s": float(t[-1]) if len(t) else 0.0,
        "err_vx": float(err[0]),
        "err_vy": float(err[1]),
        "err_yaw": float(err[2]),
        "err_vx_full": float(err_full[0]),
        "err_vy_full": float(err_full[1]),
        "err_yaw_full": float(err_full[2]),
        "mean_vx": float(vel[keep, 0].mean()),
        "mean_vy": float(vel[keep, 1].mean()),
        "mean_yaw": float(vel[keep, 2].mean()),
        "contact_match_left": float(match[0]),
        "contact_match_right": float(match[1]),
        "contact_share_left": float(judged[:, 0].mean()),
        "contact_share_right": float(judged[:, 1].mean()),
        "liftoffs_left": int(liftoffs[0]),
        "liftoffs_right": int(liftoffs[1]),
        "stance_slip_m_s": slip,
        "stance_site_speed_m_s": site,
        "base_height_mean": float(base[keep, 2].mean()),
        "drift_xy_m": float(np.linalg.norm(base[-1, :2] - base[0, :2])),
        "max_excursion_xy_m": float(np.linalg.norm(base[:, :2] - base[0, :2], axis=1).max()),
        **self_contact(tr.leg_distance, tr.legs_touching, tr.sole_lateral),
    }


def self_contact(leg_distance: Any, legs_touching: Any, sole_lateral: Any) -> dict[str, Any]:
    """Whether the legs touched each other (every period of the run, the first 2 s included):
    periods with a left-right contact, the smallest distance between the legs, the smallest
    signed sideways sole separation, and `touched_itself` (a contact, or the soles crossed:
    a negative sideways separation, whatever the fore-aft offset)."""
    if len(leg_distance) == 0:  # nothing measured
        return {}
    touching = np.asarray(legs_touching) > 0
    min_sep = float(np.min(sole_lateral))
    return {
        "leg_contact_ticks": int(touching.sum()),
        "min_leg_distance_m": float(np.min(leg_distance)),
        "min_sole_lateral_m": min_sep,
        "feet_crossed": min_sep < 0.0,
        "touched_itself": bool(touching.any() or min_sep < 0.0),
    }
