"""Shared pytest configuration for the cross-process tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

import _ros1


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "needs_trained_policy: closed-loop walking checks; they FAIL (never skip) while "
        "weights/reemc_walk_v2 is missing. Deselect with -m 'not needs_trained_policy'.",
    )


@pytest.fixture(scope="module")
def ros1_graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_ros1.Ros1Graph]:
    """A private network namespace with a Debian rosmaster up in it, one per test module
    (`_ros1.graph`): run test bodies in it with `ros1_graph.run_inner(module, inner)`."""
    with _ros1.graph(tmp_path_factory.mktemp("ros1")) as g:
        yield g
