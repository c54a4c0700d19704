"""README's "From Python": every Python block runs on its own, as a reader would paste it, from
a fresh directory that holds only the checkout's scenes and examples."""

import os
import re
import subprocess
import sys

import pytest

from conftest import REPO


def blocks():
    text = (REPO / "README.md").read_text()
    section = text.split("\n## From Python\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_section_has_its_blocks():
    assert len(blocks()) >= 4, "the scene, Gymnasium, own-loop and results blocks"


@pytest.mark.parametrize("k", range(len(blocks())))
def test_each_block_runs_alone_in_a_fresh_directory(tmp_path, k, fleet_bin):
    code = blocks()[k]
    assert "import fleet" in code, f"block {k} imports fleet itself:\n{code}"
    (tmp_path / "scenes").symlink_to(REPO / "scenes")
    (tmp_path / "python").mkdir()
    (tmp_path / "python" / "examples").symlink_to(REPO / "python" / "examples")
    env = dict(os.environ, PATH=os.pathsep.join([os.path.dirname(fleet_bin), os.environ.get("PATH", "")]))
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, f"block {k}:\n{code}\n{done.stderr[-3000:]}"
    # What it wrote is its own: nothing outside runs/ (and the links).
    written = sorted(p.name for p in tmp_path.iterdir())
    assert set(written) <= {"scenes", "python", "runs"}, written
