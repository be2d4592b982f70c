"""Fixtures shared by the HIL tests."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest


def _in_two_threads(run: Callable[[str], object], timeout_s: float = 120.0) -> dict[str, object]:
    """``run(role)`` for the firmware and the plant at once, each in its own thread (as two processes would
    run them); the results by role. An exception in a thread is raised here; a thread still running after
    ``timeout_s`` fails the test (the threads are daemons: a hung one does not keep pytest alive)."""
    out: dict[str, object] = {}
    errors: list[BaseException] = []

    def target(role: str) -> None:
        try:
            out[role] = run(role)
        except BaseException as exc:  # re-raised in the test's thread below
            errors.append(exc)

    threads = [threading.Thread(target=target, args=(role,), daemon=True) for role in ("firmware", "plant")]
    for t in threads:
        t.start()
    end = time.monotonic() + timeout_s
    for t in threads:
        t.join(timeout=max(0.0, end - time.monotonic()))
    if errors:
        raise errors[0]
    hung = [t.name for t in threads if t.is_alive()]
    assert not hung, f"node threads still running after {timeout_s} s: {hung}"
    return out


@pytest.fixture
def in_two_threads() -> Callable[..., dict[str, object]]:
    """The two nodes of a run, one thread each: ``in_two_threads(lambda role: ...)`` -> results by role."""
    return _in_two_threads
