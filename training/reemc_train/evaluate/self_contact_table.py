"""A Markdown table of a policy's self-contact reports (`reemc-eval --contact-grid --held-out`),
one row per report folder, for a README.

    python -m reemc_train.evaluate.self_contact_table weights/reemc_walk_v2/eval/self_contact/*
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def row(kind: str, d: dict[str, Any]) -> str:
    seed = f", seed {d['seed']}" if "seed" in d else ""
    return (
        f"| {d['mjcf'].rsplit('/', 1)[-1]}{' (cross-model)' if d['cross_model'] else ''} "
        f"| {kind}{seed} | {d['runs']} | {d['falls']} | {d['runs_leg_contact']} "
        f"| {d['runs_feet_crossed']} | {d['min_leg_distance_m']:+.3f} "
        f"| {d['min_sole_lateral_m']:+.3f} |"
    )


def table(folders: list[Path]) -> str:
    lines = [
        "| physics model | runs | n | fell | with a left-right leg contact | soles crossed "
        "| smallest leg distance (m) | smallest sole separation (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    sha = set()
    for f in folders:
        for name, kind in (("contact_grid.json", "63-command grid"), ("held_out.json", "held-out")):
            p = f / name
            if p.is_file():
                d = json.loads(p.read_text())
                sha.add(d["policy_safetensors_sha256"])
                lines.append(row(kind, d))
    lines.append("")
    lines.append(f"policy.safetensors sha256: {', '.join(sorted(sha))}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table([Path(a) for a in sys.argv[1:]]))
