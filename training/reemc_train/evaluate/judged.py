"""What every evaluation report records of what it judged: the weights' sha256 and the robot
model the physics ran, named as the repository names them (never a machine's path)."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from reemc_train.evaluate.rollout import Evaluator
from reemc_train.export import REPO_ROOT


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def repo_relative(path: Path) -> str:
    """A path inside the repository as the repository names it; outside, its file name."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return Path(path).name


def judged(policy: Path, ev: Evaluator) -> dict[str, Any]:
    """What every report records of what it judged: the weights' sha256 and the model the
    physics ran (repository-relative, never a machine's path)."""
    return {
        "policy": repo_relative(policy),
        "policy_safetensors_sha256": file_sha256(policy / "policy.safetensors"),
        "mjcf": repo_relative(ev.mjcf),
        "mjcf_sha256": ev.robot.mjcf_sha256,
        "cross_model": ev.cross_model,
    }
