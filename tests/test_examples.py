"""The examples run as a user would run them."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script,args", [
    ("access_gate.py", ["--duration", "150"]),
    ("overtake_scene.py", ["--duration", "3", "--video", "{tmp}/o.mp4"]),
    ("speed_control_on_highway_v0.py", []),
    ("mass_assignment_on_intersection_v0.py", []),
    ("access_gate_on_intersection_v0.py", []),
    ("record_roundabout_v0.py", ["--video", "{tmp}/r.mp4", "--duration", "3"]),
])
def test_example_runs(tmp_path, script, args):
    args = [a.format(tmp=tmp_path) for a in args]
    out = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True,
                         text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip()
