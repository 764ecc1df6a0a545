"""The supervisor's processes: a node whose parent dies gets the death signal it was given.

A robot started by the simulated fleet sat in an epoch's computation when the sim was
killed at teardown; SIGTERM reaches Python only between callbacks, and the robot outlived
its test by 30 minutes. The sim now starts its robots with SIGKILL as their death signal.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

#: A node that takes SIGTERM as a node busy in a callback does: noted, not acted on.
STUBBORN = textwrap.dedent("""
    import signal, time
    from pathlib import Path
    signal.signal(signal.SIGTERM, lambda *_: Path("terminated").touch())
    Path("ready").touch()
    while True:
        time.sleep(0.05)
""")

#: Starts the stubborn node through the supervisor, says its pid, and waits to be killed.
PARENT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from gaca_ros.ros.runner.fleet_mode import ModeSpec
    from gaca_ros.ros.runner.supervise import start_node

    class Here:
        def command(self, argv):
            return list(argv), ()

    run_dir = Path(sys.argv[1])
    child = start_node(ModeSpec("stubborn", "stubborn", {}, module_name="stubborn"),
                       run_dir=run_dir, env={"PYTHONPATH": str(run_dir)}, isolation_=Here(),
                       death_signal=int(sys.argv[2]))
    print(child.popen.pid, flush=True)
    while True:
        time.sleep(1)
""")


def _gone(pid: int) -> bool:
    """Dead: no such process, or a zombie nobody reaped (an orphan in a container)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.parametrize("death_signal", [signal.SIGTERM, signal.SIGKILL])
def test_a_node_gets_its_death_signal_when_its_parent_dies(tmp_path, wait_until,
                                                            death_signal):
    (tmp_path / "stubborn.py").write_text(STUBBORN)
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path), str(death_signal)],
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        wait_until(lambda: (tmp_path / "ready").exists(), what="the node to start")
        parent.kill()
        parent.wait()
        if death_signal == signal.SIGKILL:
            wait_until(lambda: _gone(child), what="the node to die with its parent")
        else:  # delivered, and a node that does not act on it lives on
            wait_until(lambda: (tmp_path / "terminated").exists(), what="the SIGTERM")
            assert not _gone(child)
    finally:
        if not _gone(child):
            os.kill(child, signal.SIGKILL)
