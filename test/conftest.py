"""Shared test fixtures.

DDS must never leave this machine, also when ``pytest`` is started from a plain shell: before
any test module is imported, the whole session moves into a private network namespace with
only loopback (or, without the privilege, pins ROS discovery to loopback); every process a
test starts inherits that. Tests that talk DDS lease their own ``ROS_DOMAIN_ID`` so
concurrent sessions on one machine never hear each other.

Property tests (hypothesis) draw the same examples on every run, so a verdict repeats (a
random draw failed a fresh clone's run once, on a counterexample to a test written two
sessions before); ``HYPOTHESIS_PROFILE=explore`` draws new ones on every run, to hunt for defects.
"""

from __future__ import annotations

import os
import signal
import tempfile
import time
from typing import Callable, Iterator

import pytest
from hypothesis import settings

from gaca_ros.ros.runner.domain import DomainLease
from gaca_ros.ros.runner.netns import isolate_current_thread

_ISOLATION: str | None = None

settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


def pytest_configure(config: pytest.Config) -> None:
    global _ISOLATION
    _ISOLATION = isolate_current_thread()
    os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="gaca-test-roslog-"))
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        # started as a background job (``cmd &``, nohup from a script): the shell ignores
        # SIGINT there, and every process a test starts would inherit that, so the tests of
        # Ctrl-C would press a key nobody listens to
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_report_header(config: pytest.Config) -> str:
    return f"DDS isolation: {_ISOLATION}"


@pytest.fixture(scope="session")
def ros_domain_id() -> Iterator[int]:
    """A ROS domain id no other session on this machine uses while this one runs."""
    with DomainLease() as lease:
        yield lease.domain_id


@pytest.fixture
def ros_context(ros_domain_id: int) -> Iterator[object]:
    """A private, initialised rclpy context on the session's domain; shut down after."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


#: Upper bound on any wait in the tests: a hang guard, never a performance assertion (a
#: test that needs it has failed; this machine's speed swings 2x, so it is generous).
HANG_GUARD = 120.0


def _wait_until(done: Callable[[], object], *, step: Callable[[], object] | None = None,
                what: str = "the condition", seconds: float = HANG_GUARD) -> None:
    """Call ``step`` (default: sleep 50 ms) until ``done()`` is true; fail after ``seconds``."""
    deadline = time.monotonic() + seconds
    while not done():
        assert time.monotonic() < deadline, f"gave up waiting for {what} after {seconds} s"
        if step is None:
            time.sleep(0.05)
        else:
            step()


@pytest.fixture
def hang_guard() -> float:
    """Seconds a whole fleet run or a subprocess may take before the test fails as hung."""
    return HANG_GUARD


@pytest.fixture
def wait_until() -> Callable[..., None]:
    """Wait on a condition with a deadline (see ``_wait_until``), never a fixed sleep."""
    return _wait_until
