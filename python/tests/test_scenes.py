"""Scenes from Python: the same run as the command line's, the same errors."""

import filecmp
import pathlib

import pytest

import fleet

from conftest import EXAMPLES, SCENES, run_cli

# A small fleet with the fixed expert (the learner's bytes are compared in test_gym.py).
SMALL = {"fleet.robots": 8, "fleet.humans": 2, "agent": "Expert((noise: 0.8))"}


def test_a_scene_run_from_python_is_the_command_lines_run_byte_for_byte(tmp_path, fleet_bin):
    py_dir, cli_dir = tmp_path / "py", tmp_path / "cli"
    summary = fleet.run(
        SCENES / "navigation.ron", steps=60, seed=3, overrides=SMALL, out=py_dir, trace=True, signals=True, quiet=True
    )
    cli = run_cli(
        fleet_bin, "run", str(SCENES / "navigation.ron"), "--steps", "60", "--seed", "3",
        "--set", "fleet.robots=8", "--set", "fleet.humans=2", "--set", "agent=Expert((noise: 0.8))", "--out", str(cli_dir), "--trace",
        "--signals", "--quiet",
    )
    assert cli.returncode == 0, cli.stderr
    assert summary["dir"] == str(py_dir)
    for name in ["scene.ron", "metrics.csv", "trace.jsonl", "human_data.bin", "signals.bin"]:
        assert filecmp.cmp(py_dir / name, cli_dir / name, shallow=False), name
    rows = (py_dir / "metrics.csv").read_text().splitlines()
    assert len(rows) == 61
    # The summary is the run's own: its last row.
    last = rows[-1].split(",")
    assert summary["successes"] == int(last[1])
    assert summary["human_actions"] == int(last[5])


def test_a_scene_error_names_the_file_line_and_field(tmp_path):
    scene = tmp_path / "typo.ron"
    text = (SCENES / "navigation.ron").read_text().replace("min_teleop:", "min_telop:", 1)
    scene.write_text(text)
    with pytest.raises(fleet.SceneError) as raised:
        fleet.run(scene, out=tmp_path / "out", quiet=True)
    error = raised.value
    line = next(k for k, l in enumerate(text.splitlines(), 1) if "min_telop" in l)
    assert error.file == str(scene)
    assert error.line == line
    assert error.column is not None and error.column > 0
    assert "min_telop" in str(error) and "(did you mean `min_teleop`?)" in str(error)
    assert isinstance(error, fleet.FleetError)
    assert not (tmp_path / "out").exists()


def test_an_override_error_names_its_field(tmp_path):
    with pytest.raises(fleet.SceneError) as raised:
        fleet.check(SCENES / "navigation.ron", overrides={"fleet.humans": 1000})
    assert "humans" in str(raised.value)
    # A misspelt field: named as the caller wrote it, the nearest field suggested, and the
    # exception the package's own.
    with pytest.raises(fleet.SceneError) as typo:
        fleet.check(SCENES / "navigation.ron", overrides={"fleet.humns": 5})
    assert str(typo.value).startswith('overrides["fleet.humns"]: field `fleet.humns`:'), str(typo.value)
    assert "(did you mean `humans`?)" in str(typo.value)
    assert "--set" not in str(typo.value)
    assert typo.value.field == "fleet.humns" and typo.value.file is None
    assert type(typo.value).__module__ == "fleet" and type(typo.value).__name__ == "SceneError"
    with pytest.raises(fleet.SceneError) as missing:
        fleet.check(tmp_path / "missing.ron")
    assert missing.value.file == str(tmp_path / "missing.ron")
    assert missing.value.line is None


def test_check_gives_the_resolved_scene_and_eval_the_report():
    text = fleet.check(SCENES / "navigation.ron", overrides={"fleet.humans": 3})
    assert "humans: 3" in text
    report = fleet.eval(SCENES / "navigation.ron", policy="supervisor", episodes=10)
    assert report["episodes"] == 10
    assert 0.0 <= report["success_rate"] <= 1.0
    assert report["successes"] == round(report["success_rate"] * 10)


def test_a_sweep_from_python_runs_its_cells_with_the_packages_command(tmp_path):
    report = fleet.sweep(SCENES / "sweeps" / "smoke.ron", jobs=2, out=tmp_path / "out", quiet=True)
    assert (report["ran"], report["skipped"]) == (8, 0)
    assert (pathlib.Path(report["dir"]) / "aggregate.csv").is_file()
    again = fleet.sweep(SCENES / "sweeps" / "smoke.ron", jobs=2, out=tmp_path / "out", quiet=True)
    assert (again["ran"], again["skipped"]) == (0, 8)


def test_the_packages_fleet_command_is_the_command_line_with_the_python_parts():
    import os
    import subprocess
    import sys

    command = os.path.join(os.path.dirname(sys.executable), "fleet")
    ok = subprocess.run([command, "check", str(SCENES / "navigation.ron")], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.startswith("ok: "), ok.stderr
    # It knows the Python environment, and says how to give it one.
    python = subprocess.run([command, "check", str(EXAMPLES / "gym_cartpole.ron")], capture_output=True, text=True)
    assert python.returncode == 1
    assert "environment.name" in python.stderr and "fleet.run(scene, environment=" in python.stderr
    usage = subprocess.run([command, "runn"], capture_output=True, text=True)
    assert usage.returncode == 2
