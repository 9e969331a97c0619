"""--record renders offscreen (EGL) into a playable video."""

import os
import subprocess
import sys

import pytest

imageio = pytest.importorskip("imageio.v2")

SCRIPT = """
import sys
from pathlib import Path
from sim_bridge.cli import Recorder
from sim_bridge.sim import Sim
sim = Sim()
rec = Recorder(sim, Path(sys.argv[1]), fps=25.0, size="320x240")
for _ in range(50):
    sim.step_control_period()
    rec(sim)
rec.close()
print(rec.frames)
"""


def test_record_offscreen_video(tmp_path):
    out = tmp_path / "out.mp4"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    if r.returncode != 0 and ("EGL" in r.stderr or "gladLoadGL" in r.stderr):
        pytest.skip(f"no offscreen GL here: {r.stderr.strip().splitlines()[-1]}")
    assert r.returncode == 0, r.stderr
    assert int(r.stdout.split()[-1]) == 25  # 50 ticks at 50 Hz, one frame every 2
    reader = imageio.get_reader(str(out))
    frames = [f for f in reader]
    assert len(frames) == 25
    assert frames[0].shape == (240, 320, 3)
    assert frames[-1].mean() > 20  # a lit scene, not a black frame
