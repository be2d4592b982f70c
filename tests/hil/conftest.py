"""Fixtures shared by the HIL tests."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest


def _in_two_threads(run: Callable[[str], object], timeout_s: float = 120.0) -> dict[str, object]:
    """``run(role)`` for the firmware and the plant at once, each in its own thread (as two processes would
    run them); the results by role (a role whose thread raised or hung is missing)."""
    out: dict[str, object] = {}

    def target(role: str) -> None:
        out[role] = run(role)

    threads = [threading.Thread(target=target, args=(role,)) for role in ("firmware", "plant")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=timeout_s)
    return out


@pytest.fixture
def in_two_threads() -> Callable[..., dict[str, object]]:
    """The two nodes of a run, one thread each: ``in_two_threads(lambda role: ...)`` -> results by role."""
    return _in_two_threads
