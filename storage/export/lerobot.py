"""LeRobot datasets, v3.0 (current lerobot) and v2.1 (the layout openpi's pinned lerobot reads),
written with pyarrow and PyAV only (no dependency on lerobot).

Features of every frame: `observation.image` (the composite, as an H.264 video), `observation.state`
(16 float32: T_camera_gripper row-major, as `labels/proprio` stores it), `action` (9 float32: the
relative pose label), `label_valid` (bool), and LeRobot's own `timestamp` (= frame_index / fps),
`frame_index`, `episode_index`, `index` (contiguous over the dataset) and `task_index` (the task is
the action's name). One episode per clip; `fps` is the clips' (one integer rate).

v2.1: `meta/info.json`, `meta/episodes.jsonl`, `meta/episodes_stats.jsonl`, `meta/tasks.jsonl`,
`meta/stats.json`, one parquet per episode `data/chunk-000/episode_000000.parquet` and one mp4 per
episode `videos/chunk-000/observation.image/episode_000000.mp4`.

v3.0: episodes packed into `data/chunk-000/file-000.parquet` (a new file past 100 MB) and
`videos/observation.image/chunk-000/file-000.mp4` (past 200 MB; each episode's place in it is
`videos/observation.image/from_timestamp`..`to_timestamp`), `meta/episodes/chunk-000/file-000.parquet`
(per episode: tasks, length, `dataset_from_index`/`dataset_to_index`, file indices, stats),
`meta/tasks.parquet` (task strings as the pandas index, as lerobot writes it) and `meta/stats.json`.
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from embodiswap.storage.dataset import Dataset
from embodiswap.storage.export import common

IMAGE_KEY = "observation.image"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V3_EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"


def features(width: int, height: int, fps: int) -> dict[str, Any]:
    """The `features` of info.json (image shape with even sides: H.264 4:2:0 needs them)."""
    W, H = width + width % 2, height + height % 2
    return {
        IMAGE_KEY: {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channels"],
                    "info": {"video.height": H, "video.width": W, "video.codec": "h264", "video.pix_fmt": "yuv420p",
                             "video.is_depth_map": False, "video.fps": fps, "video.channels": 3, "has_audio": False}},
        "observation.state": {"dtype": "float32", "shape": [16], "names": common.STATE_NAMES},
        "action": {"dtype": "float32", "shape": [9], "names": common.ACTION_NAMES},
        "label_valid": {"dtype": "bool", "shape": [1], "names": None},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }


def _table(ep: common.Episode, episode_index: int, start_index: int, task_index: int, fps: int):
    import pyarrow as pa

    T = ep.length
    frame_index = np.arange(T, dtype=np.int64)
    return pa.table({
        "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(ep.state.reshape(-1), pa.float32()), 16),
        "action": pa.FixedSizeListArray.from_arrays(pa.array(ep.action_label.reshape(-1), pa.float32()), 9),
        "label_valid": pa.array(ep.valid, pa.bool_()),
        "timestamp": pa.array((frame_index / fps).astype(np.float32), pa.float32()),
        "frame_index": pa.array(frame_index, pa.int64()),
        "episode_index": pa.array(np.full(T, episode_index, np.int64), pa.int64()),
        "index": pa.array(np.arange(start_index, start_index + T, dtype=np.int64), pa.int64()),
        "task_index": pa.array(np.full(T, task_index, np.int64), pa.int64()),
    })


def episode_stats(ep: common.Episode, episode_index: int, start_index: int, task_index: int, fps: int) -> dict[str, dict]:
    """The per-episode statistics of every feature (images in [0, 1], per channel)."""
    T = ep.length
    fi = np.arange(T, dtype=np.float64)[:, None]
    return {
        IMAGE_KEY: common.image_stats(ep.frames),
        "observation.state": common.feature_stats(ep.state),
        "action": common.feature_stats(ep.action_label),
        "label_valid": common.feature_stats(ep.valid.astype(np.float64)[:, None]),
        "timestamp": common.feature_stats(fi / fps),
        "frame_index": common.feature_stats(fi),
        "episode_index": common.feature_stats(np.full((T, 1), episode_index, np.float64)),
        "index": common.feature_stats(fi + start_index),
        "task_index": common.feature_stats(np.full((T, 1), task_index, np.float64)),
    }


class VideoWriter:
    """H.264 mp4 of RGB frames at an integer rate, frame i at exactly i / fps (pts = i)."""

    def __init__(self, path: Path, width: int, height: int, fps: int, *, crf: int = 23) -> None:
        import av

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.frames, self.bytes = path, 0, 0
        self._W, self._H = width + width % 2, height + height % 2
        self._c = av.open(str(path), mode="w")
        self._s = self._c.add_stream("libx264", rate=Fraction(fps, 1))
        self._s.width, self._s.height, self._s.pix_fmt = self._W, self._H, "yuv420p"
        self._s.time_base = Fraction(1, fps)
        self._s.options = {"crf": str(crf), "preset": "veryfast", "g": str(2 * fps)}
        self._av = av

    def write(self, frames: np.ndarray) -> None:
        for f in frames:
            if f.shape[0] != self._H or f.shape[1] != self._W:
                f = np.pad(f, ((0, self._H - f.shape[0]), (0, self._W - f.shape[1]), (0, 0)))
            vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")
            vf.pts = self.frames
            self.frames += 1
            for p in self._s.encode(vf):
                self.bytes += p.size
                self._c.mux(p)

    def close(self) -> None:
        for p in self._s.encode():
            self.bytes += p.size
            self._c.mux(p)
        self._c.close()


def _info(version: str, robot: str, fps: int, feats: dict, n_eps: int, n_frames: int, n_tasks: int) -> dict[str, Any]:
    info = {"codebase_version": version, "robot_type": robot, "total_episodes": n_eps, "total_frames": n_frames,
            "total_tasks": n_tasks, "chunks_size": CHUNKS_SIZE, "fps": fps, "splits": {"train": f"0:{n_eps}"}, "features": feats}
    if version == "v2.1":
        info |= {"total_videos": n_eps, "total_chunks": (n_eps - 1) // CHUNKS_SIZE + 1 if n_eps else 0,
                 "data_path": V21_DATA_PATH, "video_path": V21_VIDEO_PATH}
    else:
        info |= {"data_files_size_in_mb": DATA_FILE_MB, "video_files_size_in_mb": VIDEO_FILE_MB,
                 "data_path": V3_DATA_PATH, "video_path": V3_VIDEO_PATH}
    return info


def _write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=4) + "\n")


def _write_jsonl(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def _tasks_parquet(path: Path, tasks: list[str]) -> None:
    """`meta/tasks.parquet` as pandas writes `DataFrame({"task_index": ...}, index=Index(tasks, name="task"))`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    table = table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def export(ds: Dataset, out: Path, clip_ids: list[str], *, version: str, valid_only: bool = False,
           progress: common.Progress | None = None) -> dict[str, Any]:
    """Write the clips as a LeRobot dataset at `out` (a new folder).

    Args:
        ds: the open dataset.
        out: the folder to create (must not exist).
        clip_ids: the clips, one episode each, in this order.
        version: "v3.0" or "v2.1".
        valid_only: keep only frames with a valid label.
        progress: advanced by the frames written.

    Returns:
        {"episodes", "frames", "tasks", "fps"}.
    """
    import pyarrow.parquet as pq

    if version not in ("v3.0", "v2.1"):
        raise common.ExportError(f"LeRobot version {version!r} is not v3.0 or v2.1")
    fps = common.common_fps(ds, clip_ids)
    W, H = common.frame_sizes(ds, clip_ids)
    feats = features(W, H, fps)
    robot = str(ds.attrs.get("robot", "unknown"))
    tasks: list[str] = []
    all_stats, ep_rows = [], []
    index = 0
    out.mkdir(parents=True)
    # v3.0 packing state
    data_file = video_file = 0
    writer = None  # pq.ParquetWriter of the current v3 data file
    data_bytes = 0
    video: VideoWriter | None = None
    video_t0 = 0.0
    for e, cid in enumerate(clip_ids):
        ep = common.read_episode(ds, cid, valid_only=valid_only)
        if ep.action not in tasks:
            tasks.append(ep.action)
        task_index = tasks.index(ep.action)
        table = _table(ep, e, index, task_index, fps)
        stats = episode_stats(ep, e, index, task_index, fps)
        all_stats.append(stats)
        if version == "v2.1":
            chunk = e // CHUNKS_SIZE
            path = out / V21_DATA_PATH.format(episode_chunk=chunk, episode_index=e)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
            vw = VideoWriter(out / V21_VIDEO_PATH.format(episode_chunk=chunk, video_key=IMAGE_KEY, episode_index=e), W, H, fps)
            vw.write(ep.frames)
            vw.close()
            ep_rows.append({"episode_index": e, "tasks": [ep.action], "length": ep.length, "clip_id": cid})
        else:
            if writer is not None and data_bytes > DATA_FILE_MB * 2**20:
                writer.close()
                writer, data_bytes, data_file = None, 0, data_file + 1
            if writer is None:
                path = out / V3_DATA_PATH.format(chunk_index=data_file // CHUNKS_SIZE, file_index=data_file % CHUNKS_SIZE)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, table.schema)
            writer.write_table(table)
            data_bytes += table.nbytes
            if video is not None and video.bytes > VIDEO_FILE_MB * 2**20:
                video.close()
                video, video_file = None, video_file + 1
            if video is None:
                video = VideoWriter(out / V3_VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=video_file // CHUNKS_SIZE,
                                                               file_index=video_file % CHUNKS_SIZE), W, H, fps)
            video_t0 = video.frames / fps
            video.write(ep.frames)
            row = {"episode_index": e, "tasks": [ep.action], "length": ep.length,
                   "data/chunk_index": data_file // CHUNKS_SIZE, "data/file_index": data_file % CHUNKS_SIZE,
                   "dataset_from_index": index, "dataset_to_index": index + ep.length,
                   f"videos/{IMAGE_KEY}/chunk_index": video_file // CHUNKS_SIZE, f"videos/{IMAGE_KEY}/file_index": video_file % CHUNKS_SIZE,
                   f"videos/{IMAGE_KEY}/from_timestamp": video_t0, f"videos/{IMAGE_KEY}/to_timestamp": video.frames / fps,
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            for feat, st in stats.items():
                for k, v in st.items():
                    row[f"stats/{feat}/{k}"] = v
            ep_rows.append(row)
        index += ep.length
        if progress is not None:
            progress.advance(ep.length)
    if writer is not None:
        writer.close()
    if video is not None:
        video.close()
    agg = common.aggregate_stats(all_stats)
    _write_json(out / "meta/info.json", _info(version, robot, fps, feats, len(clip_ids), index, len(tasks)))
    _write_json(out / "meta/stats.json", agg)
    if version == "v2.1":
        _write_jsonl(out / "meta/episodes.jsonl", ep_rows)
        _write_jsonl(out / "meta/episodes_stats.jsonl", [{"episode_index": i, "stats": s} for i, s in enumerate(all_stats)])
        _write_jsonl(out / "meta/tasks.jsonl", [{"task_index": i, "task": t} for i, t in enumerate(tasks)])
    else:
        import pyarrow as pa

        path = out / V3_EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(ep_rows), path)
        _tasks_parquet(out / "meta/tasks.parquet", tasks)
    (out / "meta/embodiswap.json").write_text(json.dumps(
        {"dataset": str(ds.path), "clips": clip_ids, "valid_only": valid_only,
         "state": "T_camera_gripper (4x4, row-major), metres", "action": "relative pose label: translation (m) + 6D rotation"},
        indent=1) + "\n")
    return {"episodes": len(clip_ids), "frames": index, "tasks": tasks, "fps": fps}
