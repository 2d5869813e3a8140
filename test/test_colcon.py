"""The package builds as an ament_python package with colcon and installs its executables and data.

Builds into a temporary workspace (nothing is written to the source tree), then runs the installed
`excavator --help` and checks that the installed copy of the package finds the installed config through
the ament index.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "excavator_ros"
BUILD_TIMEOUT_S = 600


def console_scripts() -> list:
    text = (REPO / "setup.py").read_text()
    return re.findall(r"'(\w+) = excavator_ros\.[\w.]+:main'", text)


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    work = tmp_path_factory.mktemp("colcon_ws")
    colcon = Path(sys.executable).with_name("colcon")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="91")
    cmd = [str(colcon), "--log-base", str(work / "log"), "build", "--base-paths", str(REPO),
           "--build-base", str(work / "build"), "--install-base", str(work / "install"),
           "--event-handlers", "console_direct-"]
    done = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert done.returncode == 0, done.stdout + done.stderr
    return work / "install"


def _installed_env(install: Path) -> dict:
    site = next((install / PACKAGE / "lib").glob("python3*/site-packages"))
    return dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(install / PACKAGE),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="91")


@pytest.mark.slow
def test_data_files_are_installed(install):
    share = install / PACKAGE / "share" / PACKAGE
    for rel in ("package.xml", "config/excavator.yaml", "urdf/excavator.urdf"):
        assert (share / rel).is_file(), rel
    assert (share / "config/excavator.yaml").read_text() == (REPO / "config/excavator.yaml").read_text()


@pytest.mark.slow
def test_every_console_script_is_installed_for_ros2_run(install):
    scripts = console_scripts()
    assert "excavator" in scripts
    for name in scripts:
        assert (install / PACKAGE / "lib" / PACKAGE / name).is_file(), name


@pytest.mark.slow
def test_installed_cli_runs(install):
    exe = install / PACKAGE / "lib" / PACKAGE / "excavator"
    done = subprocess.run([str(exe), "--help"], env=_installed_env(install), cwd=install, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "usage" in done.stdout.lower()


@pytest.mark.slow
def test_installed_package_finds_installed_config(install):
    code = ("import excavator_ros, excavator_ros.model.config as c;"
            "print(excavator_ros.__file__); print(c.default_config_path()); print(c.default_urdf_path())")
    done = subprocess.run([sys.executable, "-c", code], env=_installed_env(install), cwd=install,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    module, config, urdf = done.stdout.split()
    assert str(install) in module
    assert Path(config) == install / PACKAGE / "share" / PACKAGE / "config" / "excavator.yaml"
    assert Path(urdf) == install / PACKAGE / "share" / PACKAGE / "urdf" / "excavator.urdf"
