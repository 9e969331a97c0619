from __future__ import annotations

import pytest

from reemc_train.robot import Robot, load_robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot()
