"""The ``excavator`` command line: --help everywhere, one-line errors for bad inputs, nothing overwritten.

Bad inputs never reach the ROS graph: each case fails during input checking, so these tests start no node.
"""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from excavator_ros.cli.main import build_parser, main
from excavator_ros.model import pipeline
from excavator_ros.model.config import default_config_path, load_config

CFG = load_config()
SUBCOMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)


def run_cli(*argv: str) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``excavator argv`` run in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:          # argparse: --help and usage errors
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def assert_one_line_error(code: int, err: str, *named: str) -> None:
    """Non-zero exit, exactly one stderr line ``excavator: error: ...`` naming every string of ``named``."""
    lines = err.splitlines()
    assert code != 0
    assert "Traceback" not in err
    assert len(lines) == 1, lines
    assert lines[0].startswith("excavator: error: "), lines[0]
    for text in named:
        assert text in lines[0], (text, lines[0])


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and mtime (to prove nothing was touched)."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def test_every_contract_subcommand_is_there() -> None:
    assert {"dig", "report", "study", "urdf", "bag-repair"} <= set(SUBCOMMANDS)


@pytest.mark.parametrize("command", [[], *([name] for name in SUBCOMMANDS)])
def test_help(command: list[str]) -> None:
    code, out, err = run_cli(*command, "--help")
    assert code == 0
    assert out.startswith("usage: excavator")
    assert err == ""
    if command:
        assert "--out" in out or "BAG_DIR" in out


def test_console_script_help_runs_as_installed() -> None:
    script = Path(sys.executable).with_name("excavator")
    result = subprocess.run([str(script), "dig", "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "--profile" in result.stdout and "--condition" in result.stdout


def test_no_subcommand_is_a_usage_error() -> None:
    code, _, err = run_cli()
    assert code == 2
    assert_one_line_error(code, err, "COMMAND")


def _bad_config(tmp_path: Path) -> Path:
    raw = yaml.safe_load(default_config_path().read_text())
    raw["cylinders"]["boom_cylinder"]["bore_m"] = -0.4
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _bad_path_file(tmp_path: Path) -> Path:
    path = tmp_path / "path.csv"
    path.write_text("t,x,z,pitch\n0,12,1,0\n0,12.5,1.2,0.1\n")     # t does not increase
    return path


def _far_path_file(tmp_path: Path) -> Path:
    reach = float(sum((CFG.links.boom.length_m, CFG.links.stick.length_m, CFG.links.bucket.length_m)))
    path = tmp_path / "far.csv"
    x0 = CFG.base.boom_foot_xz_m[0] + 2.0 * reach
    path.write_text(f"t,x,z,pitch\n0,{x0},1,0\n1,{x0 + 0.5},1.2,0.1\n")
    return path


@pytest.mark.parametrize("args, named", [
    (["dig", "--profile", "bogus", "--out", "OUT"], ["--profile", "bogus"]),
    (["dig", "--duration", "-1", "--out", "OUT"], ["--duration", "-1"]),
    (["dig", "--duration", "nan", "--out", "OUT"], ["--duration", "nan"]),
    (["dig", "--duration", "soon", "--out", "OUT"], ["--duration", "soon"]),
    (["dig", "--state-rate", "0", "--out", "OUT"], ["--state-rate", "0"]),
    (["dig", "--condition", "magic", "--out", "OUT"], ["--condition", "magic"]),
    (["dig", "--path", "p.csv", "--profile", "deep", "--out", "OUT"], ["--profile", "--path"]),
    (["dig"], ["--out"]),
    (["report", "--out", "OUT"], ["BAG"]),
    (["study", "--out", "OUT", "--extra"], ["--extra"]),
    (["frobnicate"], ["frobnicate"]),
])
def test_usage_errors_exit_2_with_one_line(args: list[str], named: list[str], tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, _, err = run_cli(*(str(out) if a == "OUT" else a for a in args))
    assert code == 2
    assert_one_line_error(code, err, *named)
    assert not out.exists()


@pytest.mark.parametrize("case", ["missing_config", "bad_config", "missing_path", "bad_path", "far_path",
                                  "missing_parent"])
def test_dig_input_errors_are_one_line_and_write_nothing(case: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["dig", "--duration", "2", "--out", str(out)]
    if case == "missing_config":
        args += ["--config", str(tmp_path / "nope.yaml")]
        named = ["--config", "nope.yaml"]
    elif case == "bad_config":
        args += ["--config", str(_bad_config(tmp_path))]
        named = ["--config", "cylinders.boom_cylinder.bore_m", "-0.4"]
    elif case == "missing_path":
        args = ["dig", "--path", str(tmp_path / "nope.csv"), "--out", str(out)]
        named = ["--path", "nope.csv"]
    elif case == "bad_path":
        args = ["dig", "--path", str(_bad_path_file(tmp_path)), "--out", str(out)]
        named = ["--path", "path.csv", "t[1]"]
    elif case == "far_path":
        args = ["dig", "--path", str(_far_path_file(tmp_path)), "--out", str(out)]
        named = ["--path", "far.csv", "reach"]
    else:
        out = tmp_path / "no" / "such" / "parent"
        args = ["dig", "--duration", "2", "--out", str(out)]
        named = ["--out", "does not exist"]
    code, _, err = run_cli(*args)
    assert code == 2
    assert_one_line_error(code, err, *named)
    assert not out.exists()


@pytest.mark.parametrize("command", [["dig", "--duration", "2"], ["study"], ["report", "BAG"]])
def test_existing_out_dir_is_refused_and_untouched(command: list[str], tmp_path: Path) -> None:
    out = tmp_path / "existing"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    before = snapshot(out)
    bag = tmp_path / "bag"
    bag.mkdir()
    argv = [str(bag) if a == "BAG" else a for a in command]
    code, _, err = run_cli(*argv, "--out", str(out))
    assert code == 2
    assert_one_line_error(code, err, "--out", str(out), "already exists")
    assert snapshot(out) == before


@pytest.fixture
def unwritable_parent(tmp_path: Path):
    """A folder nobody may create entries in: a read-only folder, or /proc for root (who ignores modes)."""
    if os.geteuid() == 0:
        yield Path("/proc")
        return
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    yield parent
    parent.chmod(0o700)


@pytest.mark.parametrize("command", [["dig", "--duration", "2"], ["report", "BAG"], ["study"],
                                     ["urdf"]])
def test_unwritable_out_is_one_line(command: list[str], unwritable_parent: Path, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    if "BAG" in command:
        from test_report import ARM, write_bag     # a readable bag, so the failure is the output folder
        write_bag(bag, pipeline.run_dig(ARM, "deep", 1.0, rate_hz=20.0))
    out = unwritable_parent / "excavator_test_out"
    code, _, err = run_cli(*(str(bag) if a == "BAG" else a for a in command), "--out", str(out))
    assert_one_line_error(code, err, "--out", str(out))
    assert not out.exists()


def test_report_of_a_missing_bag(tmp_path: Path) -> None:
    code, _, err = run_cli("report", str(tmp_path / "nobag"), "--out", str(tmp_path / "r"))
    assert_one_line_error(code, err, "BAG", "nobag", "no such directory")
    assert not (tmp_path / "r").exists()


def test_report_of_a_truncated_bag_suggests_repair(tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    bag.mkdir()
    (bag / "cut_0.mcap").write_bytes(b"\x89MCAP0\r\n\x01\x00\x00")          # a header cut short
    code, _, err = run_cli("report", str(bag), "--out", str(tmp_path / "r"))
    assert_one_line_error(code, err, "BAG", "cut", "bag-repair")
    assert not (tmp_path / "r").exists()


def test_bag_repair_of_a_missing_folder(tmp_path: Path) -> None:
    code, _, err = run_cli("bag-repair", str(tmp_path / "nobag"))
    assert_one_line_error(code, err, "BAG_DIR", "nobag")


def test_urdf_refuses_to_overwrite_unless_forced(tmp_path: Path) -> None:
    target = tmp_path / "arm.urdf"
    target.write_text("mine")
    code, _, err = run_cli("urdf", "--out", str(target))
    assert_one_line_error(code, err, "--out", "arm.urdf", "--force")
    assert target.read_text() == "mine"
    code, out, err = run_cli("urdf", "--out", str(target), "--force")
    assert code == 0, err
    from excavator_ros.model.urdf import urdf_from_config
    assert target.read_text() == urdf_from_config(CFG)


def test_urdf_bad_config(tmp_path: Path) -> None:
    target = tmp_path / "arm.urdf"
    code, _, err = run_cli("urdf", "--out", str(target), "--config", str(_bad_config(tmp_path)))
    assert_one_line_error(code, err, "--config", "bore_m")
    assert not target.exists()
