"""Ctrl-C stops a run from Python after the step under way, as a KeyboardInterrupt — also a run
whose parts are all Rust's, which never calls into Python while it steps."""

import signal
import subprocess
import sys
import time

from conftest import REPO

SCRIPT = """
import fleet
over = {{"agent": "Expert((noise: 0.5))", "fleet.robots": 10, "fleet.humans": 2}}
fleet.run({scene!r}, steps=1000000, overrides=over, out={out!r}, quiet=True)
"""


def test_ctrl_c_stops_the_run_and_keeps_its_steps(tmp_path):
    out = tmp_path / "run"
    script = SCRIPT.format(scene=str(REPO / "scenes" / "navigation.ron"), out=str(out))
    child = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    metrics = tmp_path / "run.incomplete" / "metrics.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not metrics.exists() or metrics.stat().st_size < 2000):
        time.sleep(0.1)
    child.send_signal(signal.SIGINT)
    _, stderr = child.communicate(timeout=60)
    assert child.returncode != 0
    assert "KeyboardInterrupt" in stderr
    assert not out.exists()
    assert len(metrics.read_text().splitlines()) > 10
