"""An automatic curriculum over the robustness box (`box_draw="adr"`), as ADR does (OpenAI et
al. 2019, "Solving Rubik's Cube with a robot hand"): each side of each box axis has a reach, the
share of the way from nominal to the training range's end that training currently draws. A
share of the physics variants probes one boundary (that axis exactly at its reach, the others
anywhere inside theirs); the episodes run there decide: a boundary where the policy survives
widens, one where it falls narrows. The rest of the variants draw every axis inside the current
reaches. Scenarios are `box_draw`'s signed positions, so the physics and the per-episode axes
follow them exactly as with the mixture.

Stateful and in numpy (the native backend's variants are drawn on the host); the state is saved
beside the checkpoint (`adr.json`) and resumed with it. Not available on the MJX route: Brax's
trainer draws its variants once, at the start.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from reemc_train import box_draw


@dataclasses.dataclass
class AdrSettings:
    start_reach: float = 0.5  # the inner half the box draw trained on
    min_reach: float = 0.1
    step: float = 0.1
    probe_prob: float = 0.5  # share of variants that probe a boundary
    trials: int = 64  # episodes at a boundary before it moves
    widen_at: float = 0.9  # survival share at or above which a boundary widens
    narrow_at: float = 0.6  # below which it narrows


class Curriculum:
    """Reaches per (axis, side), side 0 toward the low end, 1 toward the high end."""

    def __init__(self, settings: AdrSettings | None = None) -> None:
        self.s = settings or AdrSettings()
        n = len(box_draw.AXES)
        self.reach = np.full((n, 2), self.s.start_reach)
        self.ok = np.zeros((n, 2), np.int64)
        self.tried = np.zeros((n, 2), np.int64)
        self.moves = 0

    # ------------------------------------------------------------------------------------------
    def draw(
        self, n: int, rng: np.random.Generator, ranges: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """`n` scenarios and, per scenario, the boundary it probes (axis * 2 + side, -1 none).
        A side of zero length (latency below nominal 0, effort limits above the MJCF's) is
        never probed and never drawn."""
        lo, hi, nom = ranges[:, 0], ranges[:, 1], ranges[:, 2]
        has = np.stack([nom - lo > 0, hi - nom > 0], axis=1)  # (axes, 2)
        r_lo = np.where(has[:, 0], self.reach[:, 0], 0.0)
        r_hi = np.where(has[:, 1], self.reach[:, 1], 0.0)
        p = rng.uniform(-r_lo, r_hi, (n, len(box_draw.AXES)))
        probe = np.full(n, -1, np.int64)
        sides = np.flatnonzero(has.reshape(-1))
        for i in np.flatnonzero(rng.uniform(size=n) < self.s.probe_prob):
            b = int(rng.choice(sides))
            axis, side = divmod(b, 2)
            p[i, axis] = self.reach[axis, side] * (1.0 if side else -1.0)
            probe[i] = b
        return p.astype(np.float32), probe

    def record(self, probe: np.ndarray, fell: np.ndarray) -> None:
        """Episodes that ran wholly at a probed boundary: `probe` as `draw` gave it."""
        for b, f in zip(probe.tolist(), fell.tolist(), strict=True):
            if b < 0:
                continue
            axis, side = divmod(b, 2)
            self.tried[axis, side] += 1
            self.ok[axis, side] += int(not f)

    def update(self) -> list[str]:
        """Move each boundary with enough trials; what moved, for the log."""
        moved = []
        s = self.s
        for axis, side in zip(*np.nonzero(self.tried >= s.trials), strict=True):
            share = self.ok[axis, side] / self.tried[axis, side]
            old = self.reach[axis, side]
            if share >= s.widen_at:
                self.reach[axis, side] = min(1.0, old + s.step)
            elif share < s.narrow_at:
                self.reach[axis, side] = max(s.min_reach, old - s.step)
            self.ok[axis, side] = self.tried[axis, side] = 0
            if self.reach[axis, side] != old:
                self.moves += 1
                name = f"{box_draw.AXES[axis]}:{'lo' if side == 0 else 'hi'}"
                moved.append(f"{name} {old:.2f}->{self.reach[axis, side]:.2f} ({share:.0%})")
        return moved

    def metrics(self) -> dict[str, float]:
        return {
            f"adr/{a}_{'lo' if side == 0 else 'hi'}": float(self.reach[i, side])
            for i, a in enumerate(box_draw.AXES)
            for side in (0, 1)
        }

    # ------------------------------------------------------------------------------------------
    def to_json(self) -> dict[str, object]:
        return {
            "settings": dataclasses.asdict(self.s),
            "axes": list(box_draw.AXES),
            "reach": self.reach.tolist(),
            "ok": self.ok.tolist(),
            "tried": self.tried.tolist(),
            "moves": self.moves,
        }

    @classmethod
    def from_json(cls, d: dict[str, object]) -> Curriculum:
        if d.get("axes") != list(box_draw.AXES):
            raise ValueError(f"adr.json: axes {d.get('axes')} are not the box's {box_draw.AXES}")
        c = cls(AdrSettings(**d["settings"]))  # type: ignore[arg-type]
        c.reach = np.asarray(d["reach"], float)
        c.ok = np.asarray(d["ok"], np.int64)
        c.tried = np.asarray(d["tried"], np.int64)
        c.moves = int(d["moves"])  # type: ignore[call-overload]
        return c

    def save(self, path: Path) -> None:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> Curriculum:
        return cls.from_json(json.loads(path.read_text()))
