"""``make soak``'s module (gomp_ros.tools.soak): the upsampled and padded camera view, and a short run with
real processes, once with a reliable and once with a best-effort camera (its default).

The run's figures are printed, not asserted (they depend on the machine): the test checks that the soak
drives the node on its defaults (the node's subscription follows each camera's QoS, requests answered,
frames received, memory measured from all its processes) and prints its tables.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from gomp_ros.tools.soak import fit, upsample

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


def test_fit_pads_the_upsampled_view_with_invalid_pixels_and_moves_the_principal_point() -> None:
    img = np.arange(6, dtype="<f4").reshape(2, 3)
    depth = Image(height=2, width=3, encoding="32FC1", step=12, data=img.tobytes())
    info = CameraInfo(height=2, width=3, k=[10.0, 0, 1.0, 0, 10.0, 0.5, 0, 0, 1], p=[10.0, 0, 1.0, 0, 0, 10.0, 0.5,
                                                                                    0, 0, 0, 1, 0])
    big, info2 = fit(depth, info, 8, 5)  # 16:10 from 3:2: twice the size (6x4), one column/row of padding
    got = np.frombuffer(bytes(big.data), "<f4").reshape(5, 8)
    np.testing.assert_array_equal(got[0:4, 1:7], np.repeat(np.repeat(img, 2, 0), 2, 1))
    assert np.isnan(got[:, 0]).all() and np.isnan(got[:, 7]).all() and np.isnan(got[4]).all()
    assert (big.width, big.height, big.step) == (8, 5, 32) and (info2.width, info2.height) == (8, 5)
    k = np.array(info2.k).reshape(3, 3)
    np.testing.assert_allclose(k, [[20, 0, 2.5 + 1], [0, 20, 1.5], [0, 0, 1]])  # (padding: 1 left, 0 top)
    mm = Image(height=2, width=3, encoding="16UC1", step=6, data=np.ones((2, 3), "<u2").tobytes())
    padded, _ = fit(mm, CameraInfo(height=2, width=3, k=info.k, p=info.p), 3, 3)
    assert np.frombuffer(bytes(padded.data), "<u2").reshape(3, 3)[2].tolist() == [0, 0, 0]  # 0: invalid


def test_a_short_soak_drives_the_node_on_its_defaults_with_each_camera(tmp_path: Path) -> None:
    out = tmp_path / "figures.json"
    proc = subprocess.run([sys.executable, "-m", "gomp_ros.tools.soak", "--seconds", "8", "--warmup", "3",
                           "--out", str(tmp_path), "--json", str(out)],
                          capture_output=True, text=True, timeout=600, env=dict(os.environ), cwd=REPO,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode in (0, 1), proc.stdout[-3000:] + proc.stderr[-3000:]  # 1: a target missed
    assert proc.stdout.count("| requests") == 2 and "longest gap between frames" in proc.stdout, proc.stdout
    runs = json.loads(out.read_text())
    assert [f["camera"] for f in runs] == ["reliable", "best-effort"]
    for f, offered in zip(runs, ("reliable", "best_effort"), strict=True):
        # the node, started with the cell's params file and nothing else, took the camera's QoS
        assert f["subscription_qos"] == f"{offered}, volatile, keep last 1 (matched to the publishers)", f
        assert f["publishers_qos"] == f"/gomp_soak_camera ({offered}, volatile)", f
        assert f["requests"] > 0 and f["frames_sent"] > 0 and f["image"] == "640x480 32FC1"
        assert int(f["frames_received_while_planning"]) > 0, f  # from the node's /diagnostics
        assert f["memory_processes"] >= 3 and f["memory_end_mb"] > 100, f  # the node and its workers
        assert 50 < f["private_end_mb"] < f["memory_end_mb"], f  # (private: a part of each process's PSS)
        assert "stopping" in (tmp_path / f"node-{f['camera']}.log").read_text()  # stopped cleanly
