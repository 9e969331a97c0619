"""Shared pytest configuration for the cross-process tests."""

from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "needs_trained_policy: closed-loop walking checks; they FAIL (never skip) while "
        "weights/reemc_walk_v2 is missing. Deselect with -m 'not needs_trained_policy'.",
    )
