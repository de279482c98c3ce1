"""``make soak``'s module (gomp_ros.tools.soak): the upsampled camera view, and a short run with real processes.

The run's figures are printed, not asserted (they depend on the machine): the test checks that the soak
drives the node (requests answered, frames received, memory measured from all its processes) and prints
its table.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from gomp_ros.tools.soak import upsample

REPO = Path(__file__).resolve().parents[2]


def test_upsample_repeats_pixels_and_scales_the_camera_matrix_about_pixel_centres() -> None:
    img = np.arange(6, dtype="<f4").reshape(2, 3)
    depth = Image(height=2, width=3, encoding="32FC1", step=12, data=img.tobytes())
    info = CameraInfo(height=2, width=3, k=[10.0, 0, 1.0, 0, 10.0, 0.5, 0, 0, 1], p=[10.0, 0, 1.0, 0, 0, 10.0, 0.5,
                                                                                    0, 0, 0, 1, 0])
    big, info2 = upsample(depth, info, 2)
    got = np.frombuffer(bytes(big.data), "<f4").reshape(4, 6)
    np.testing.assert_array_equal(got, np.repeat(np.repeat(img, 2, 0), 2, 1))
    assert (big.width, big.height, big.step) == (6, 4, 24) and (info2.width, info2.height) == (6, 4)
    k = np.array(info2.k).reshape(3, 3)
    # pixel centre u of the small image is at 2u + 0.5 in the big one: the same ray
    np.testing.assert_allclose(k, [[20, 0, 2.5], [0, 20, 1.5], [0, 0, 1]])
    np.testing.assert_allclose(np.array(info2.p).reshape(3, 4)[:, :3], k)


def test_a_short_soak_drives_the_node_and_prints_its_table(tmp_path: Path) -> None:
    out = tmp_path / "figures.json"
    proc = subprocess.run([sys.executable, "-m", "gomp_ros.tools.soak", "--seconds", "12", "--warmup", "4",
                           "--out", str(tmp_path), "--json", str(out)],
                          capture_output=True, text=True, timeout=400, env=dict(os.environ), cwd=REPO,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode in (0, 1), proc.stdout[-3000:] + proc.stderr[-3000:]  # 1: a target missed
    assert "| requests" in proc.stdout and "longest gap between frames" in proc.stdout, proc.stdout
    f = json.loads(out.read_text())
    assert f["requests"] > 0 and f["frames_sent"] > 0
    assert int(f["frames_received"]) > 0, f  # from the node's /diagnostics
    assert f["memory_processes"] >= 3 and f["memory_end_mb"] > 100, f  # the node and its workers
    assert "stopping" in (tmp_path / "node.log").read_text()  # stopped cleanly
