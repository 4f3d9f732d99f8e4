"""MCAP recordings with Foxglove's protobuf schemas, one file per clip (`<out>/<clip_id>.mcap`).

Topics (log and publish time = the frame's timestamp, frame index / fps, in nanoseconds):

| topic | schema | what |
|---|---|---|
| `/camera/source` | `foxglove.CompressedImage` (JPEG) | the human video frame |
| `/camera/composite` | `foxglove.CompressedImage` (JPEG) | the robot-composited frame |
| `/camera/calibration` | `foxglove.CameraCalibration` | K and the image size, frame `camera` |
| `/tf` | `foxglove.FrameTransform` | `world` -> `camera` (the camera pose), `camera` -> `gripper` (T_camera_gripper, on frames with a hand), and `gripper` -> `gripper_target` (the relative pose label, on frames with a valid label) |

Any MCAP reader with the protobuf decoder (`mcap-protobuf-support`) or Foxglove opens them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from embodiswap.robots.geometry import label_to_pose, quat_from_matrix
from embodiswap.storage.dataset import Dataset
from embodiswap.storage.export import common

CAMERA_POSE_ARRAYS = ("camera/pose", "hands/camera_pose", "annotations/camera_pose")


def _stamp(msg_ts, ns: int) -> None:
    msg_ts.seconds, msg_ts.nanos = ns // 1_000_000_000, ns % 1_000_000_000


def _jpeg(rgb: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise common.ExportError("JPEG encoding failed")
    return buf.tobytes()


def camera_poses(ds: Dataset, clip_id: str) -> tuple[np.ndarray, str]:
    """(T, 4, 4) T_world_camera of a clip and the array it came from (identity when none)."""
    clip = ds.clip(clip_id)
    for name in CAMERA_POSE_ARRAYS:
        if clip.has_array(name):
            return np.asarray(clip.read_array(name), dtype=np.float64), name
    return np.tile(np.eye(4), (clip.info.num_frames, 1, 1)), "identity (no camera pose in the clip)"


def write_clip(ds: Dataset, clip_id: str, path: Path, *, valid_only: bool = False, jpeg_quality: int = 90,
               progress: common.Progress | None = None) -> dict[str, Any]:
    """Write one clip as an MCAP file; returns its message counts per topic."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from mcap_protobuf.writer import Writer

    ep = common.read_episode(ds, clip_id, valid_only=valid_only)
    clip = ds.clip(clip_id)
    source = clip.read_array("source/rgb")[ep.source_index] if clip.has_array("source/rgb") else None
    T_world_camera, pose_from = camera_poses(ds, clip_id)
    T_world_camera = T_world_camera[ep.source_index]
    T_camera_gripper = ep.state.reshape(-1, 4, 4).astype(np.float64)
    posed = T_camera_gripper[:, 3, 3] == 1.0
    H, W = ep.frames.shape[1:3]
    K = ep.K
    P = np.hstack([K, np.zeros((3, 1))])
    counts: dict[str, int] = {}

    def tf(writer, parent: str, child: str, T: np.ndarray, ns: int) -> None:
        m = FrameTransform(parent_frame_id=parent, child_frame_id=child)
        _stamp(m.timestamp, ns)
        m.translation.x, m.translation.y, m.translation.z = (float(v) for v in T[:3, 3])
        q = quat_from_matrix(T[:3, :3])
        m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w = (float(v) for v in q)
        writer.write_message("/tf", m, log_time=ns, publish_time=ns)
        counts["/tf"] = counts.get("/tf", 0) + 1

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        writer = Writer(fh)
        for i in range(ep.length):
            ns = int(round(int(ep.source_index[i]) / ep.fps * 1e9))
            images = [("/camera/composite", ep.frames[i])] + ([("/camera/source", source[i])] if source is not None else [])
            for topic, rgb in images:
                m = CompressedImage(frame_id="camera", data=_jpeg(rgb, jpeg_quality), format="jpeg")
                _stamp(m.timestamp, ns)
                writer.write_message(topic, m, log_time=ns, publish_time=ns)
                counts[topic] = counts.get(topic, 0) + 1
            cal = CameraCalibration(frame_id="camera", width=int(W), height=int(H), distortion_model="plumb_bob",
                                    D=[0.0] * 5, K=K.reshape(-1).tolist(), R=np.eye(3).reshape(-1).tolist(), P=P.reshape(-1).tolist())
            _stamp(cal.timestamp, ns)
            writer.write_message("/camera/calibration", cal, log_time=ns, publish_time=ns)
            counts["/camera/calibration"] = counts.get("/camera/calibration", 0) + 1
            tf(writer, "world", "camera", T_world_camera[i], ns)
            if posed[i]:  # frames without a hand have no gripper pose
                tf(writer, "camera", "gripper", T_camera_gripper[i], ns)
            if ep.valid[i]:
                tf(writer, "gripper", "gripper_target", label_to_pose(ep.action_label[i].astype(np.float64)), ns)
            if progress is not None:
                progress.advance(1)
        writer.add_metadata("embodiswap", {"clip_id": clip_id, "action": ep.action, "fps": str(ep.fps), "camera_pose": pose_from,
                                           "source": str(ep.extra.get("source", "")), "hand": str(ep.extra.get("hand", "")),
                                           "valid_only": str(valid_only)})
        writer.finish()
    return {"frames": ep.length, "messages": counts}


def export(ds: Dataset, out: Path, clip_ids: list[str], *, valid_only: bool = False,
           progress: common.Progress | None = None) -> dict[str, Any]:
    """Write every clip as `<out>/<clip_id>.mcap` (`out` is a new folder)."""
    out.mkdir(parents=True)
    files, frames = {}, 0
    for cid in clip_ids:
        r = write_clip(ds, cid, out / f"{cid}.mcap", valid_only=valid_only, progress=progress)
        files[f"{cid}.mcap"] = r["messages"]
        frames += r["frames"]
    return {"episodes": len(clip_ids), "frames": frames, "files": files}
