"""``colcon build`` of the package in a scratch workspace, with the venv's colcon."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a whole colcon build

ROOT = Path(__file__).resolve().parents[1]
#: What an ament_python package needs to build: its metadata and everything it installs.
PACKAGE_FILES = ("package.xml", "setup.py", "setup.cfg", "resource", "gaca_ros", "launch",
                 "config", "msg_schemas")


def test_colcon_builds_the_package_with_its_executables(tmp_path):
    colcon = Path(sys.executable).with_name("colcon")
    assert colcon.exists(), "colcon is pinned in requirements.lock; run scripts/setup.sh"
    source = tmp_path / "src" / "gaca_ros"
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        origin = ROOT / name
        if origin.is_dir():
            shutil.copytree(origin, source / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(origin, source / name)
    result = subprocess.run(
        [str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths",
         str(tmp_path / "src"), "--build-base", str(tmp_path / "build"), "--install-base",
         str(tmp_path / "install"), "--event-handlers", "console_direct-"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    install = tmp_path / "install" / "gaca_ros"
    for executable in ("robot", "fault_robot", "coordinator", "oracle", "fleet_robot",
                       "fleet_sim", "task_feeder", "fleet_observer"):
        assert (install / "lib" / "gaca_ros" / executable).is_file(), executable
    share = install / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "gaca_ros").is_file()
    assert (share / "gaca_ros" / "launch" / "fleet.launch.py").is_file()
    for config in ("robot", "fault_robot", "coordinator", "oracle"):
        assert (share / "gaca_ros" / "config" / f"{config}.yaml").is_file(), config
    assert (share / "gaca_ros" / "msg_schemas" / "state.v1.json").is_file()
    # the installed package finds the installed schemas and parameter files, not the
    # source tree's
    site = next((install / "lib").glob("python3*/site-packages"))
    probe = subprocess.run(
        [sys.executable, "-c", "import gaca_ros, gaca_ros.wire.codec as c, "
         "gaca_ros.ros.protocol.params as p; print(gaca_ros.__file__); "
         "print(c.default_codec().directory); print(p.config_dir())"],
        cwd=tmp_path, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=120)
    assert probe.returncode == 0, probe.stderr
    package_file, schemas, configs = probe.stdout.split()
    assert Path(package_file).is_relative_to(install)
    assert Path(schemas) == share / "gaca_ros" / "msg_schemas"
    assert Path(configs) == share / "gaca_ros" / "config"
