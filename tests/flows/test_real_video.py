"""Real egocentric input end to end with the embedded CPU backends (reduced size for the suite).

The HaWoR kitchen clip (30 frames at 480x270, HD1080 intrinsics as the prior) and the single
WiLoR egocentric photo: hands must be found, a composite written for every frame, and the robot
drawn inside the image where the hand was.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.inspect import recording_path

EXE = str(Path(sys.executable).parent / "embodiswap")


def _run(*args: str) -> dict:
    proc = subprocess.run([EXE, "run", *args, "--json"], capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout[proc.stdout.index("{"):])


def _check_robot_where_hand_was(clip) -> None:
    valid = clip.read_array("hands/valid")
    assert valid.any(), "no hand found in any frame"
    K = np.asarray(clip.info.K)
    W, H = clip.info.size
    comp = clip.read_array("composite/rgb")
    assert comp.shape == (clip.info.num_frames, H, W, 3)
    mask = clip.read_array("render/mask")
    T = clip.read_array("retarget/gripper_pose")
    ok = clip.read_array("ik/valid") & valid
    assert ok.any(), "the robot reached the hand in no frame"
    for t in np.flatnonzero(ok):
        assert mask[t].any(), f"frame {t}: no robot pixels"
        # the gripper (palm centre) projects inside the image, and robot pixels lie near it
        p = K @ T[t, :3, 3]
        u, v = p[:2] / p[2]
        assert 0 <= u < W and 0 <= v < H, f"frame {t}: gripper at ({u:.0f}, {v:.0f}) outside the image"
        ys, xs = np.nonzero(mask[t])
        assert np.min(np.hypot(xs - u, ys - v)) < 0.1 * W, f"frame {t}: robot drawn far from the hand"


@pytest.mark.slow
def test_real_kitchen_video(prefect_server, shared_data, tmp_path):
    out = tmp_path / "kitchen.zarr"
    summary = _run("--out", str(out), "--source", "video", "--video", str(shared_data / "video" / "hawor_kitchen_plate.mp4"),
                   "--intrinsics", str(shared_data / "camera" / "hd1080_intrinsics.json"), "--robot", "ur10_2f85",
                   "--frame-range", "0:30", "--size", "480x270", "--hand", "auto", "--action", "place")
    (cid, c), = summary["clips"].items()
    assert c["state"] == "done", c
    assert c["hand_detection_rate"] > 0
    clip = Dataset.open(out).clip(cid)
    assert clip.info.num_frames == 30 and clip.info.size == (480, 270)
    assert clip.attrs["depth_scene_occlusion"] is False  # no depth model: the robot is drawn in front
    _check_robot_where_hand_was(clip)
    assert recording_path(out, cid).stat().st_size > 10_000


def test_single_egocentric_photo(prefect_server, shared_data, tmp_path):
    out = tmp_path / "photo.zarr"
    summary = _run("--out", str(out), "--source", "video", "--video", str(shared_data / "images" / "wilor_ego_kitchen.jpg"),
                   "--fov-deg", "70", "--robot", "ur10_2f85", "--hand", "auto")
    (cid, c), = summary["clips"].items()
    assert c["state"] == "done", c
    clip = Dataset.open(out).clip(cid)
    assert clip.info.num_frames == 1
    assert clip.read_array("hands/valid")[0]
    assert clip.read_array("composite/rgb").shape == (1, 360, 480, 3)
