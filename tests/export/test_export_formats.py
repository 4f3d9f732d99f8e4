"""Each export of the EPIC-layout dataset read back with the format's own reader:
pyarrow + PyAV for LeRobot (the fields LeRobot requires), mcap's reader with the protobuf
decoder (every message decoded), and zarr format 2 opened as diffusion_policy's ReplayBuffer does."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from embodiswap.flows.commands.export import export
from embodiswap.storage.dataset import Dataset
from embodiswap.storage.export.common import ExportError

EXE = str(Path(sys.executable).parent / "embodiswap")
LEROBOT_DEFAULT = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def _composites(ds_path: Path) -> dict[str, np.ndarray]:
    ds = Dataset.open(ds_path, "r")
    return {c: ds.clip(c).read_array("composite/rgb") for c in ds.clip_ids()}


def _decode_mp4(path: Path) -> tuple[list[np.ndarray], list[float]]:
    import av

    frames, times = [], []
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        for f in c.decode(s):
            frames.append(f.to_ndarray(format="rgb24"))
            times.append(float(f.pts * s.time_base))
    return frames, times


def _check_info(info: dict, version: str, n_eps: int, n_frames: int) -> None:
    assert info["codebase_version"] == version
    for key in ("fps", "features", "total_episodes", "total_frames", "total_tasks", "chunks_size", "data_path",
                "video_path", "robot_type", "splits"):
        assert key in info, key
    assert isinstance(info["fps"], int) and info["fps"] == 30
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (n_eps, n_frames, 2)
    f = info["features"]
    assert f["observation.image"]["dtype"] == "video" and f["observation.image"]["shape"] == [90, 160, 3]
    assert f["observation.state"]["shape"] == [16] and f["action"]["shape"] == [9]
    assert all(k in f for k in LEROBOT_DEFAULT)


def _check_rows(table, fps: int, lengths: list[int]) -> None:
    cols = table.column_names
    for k in ("observation.state", "action", *LEROBOT_DEFAULT):
        assert k in cols, k
    idx = table["index"].to_numpy()
    assert np.array_equal(idx, np.arange(sum(lengths)))  # contiguous global index
    ep = table["episode_index"].to_numpy()
    fi = table["frame_index"].to_numpy()
    ts = table["timestamp"].to_numpy()
    assert np.allclose(ts, fi / fps, atol=1e-6)
    for e, n in enumerate(lengths):
        assert np.array_equal(fi[ep == e], np.arange(n))
    state = np.stack(table["observation.state"].to_numpy(zero_copy_only=False))
    assert state.shape == (sum(lengths), 16) and state.dtype == np.float32
    assert np.isfinite(state).all()  # no NaN for frames without a hand (zeros, label_valid False)
    posed = state[:, 15] != 0
    assert np.allclose(state[posed, 15], 1.0)  # the 4x4 pose's last element
    assert not table["label_valid"].to_numpy(zero_copy_only=False)[~posed].any()


@pytest.fixture(scope="module")
def exports(epic_dataset, tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    ds, _, summary = epic_dataset
    assert summary["clip_states"]["done"] == 2 and sorted(summary["clips"]) == ["epic-P01_11_0", "epic-P01_11_1"]
    assert {c["action"] for c in summary["clips"].values()} == {"open", "place"}
    out = tmp_path_factory.mktemp("exports")
    return {fmt: (out / fmt, export(ds, fmt, out / fmt, show_progress=False))
            for fmt in ("lerobot-v3", "lerobot-v2.1", "mcap", "diffusion-policy")}


def test_lerobot_v3_reads_back(exports, epic_dataset):
    import pyarrow.parquet as pq

    root, s = exports["lerobot-v3"]
    comps = _composites(epic_dataset[0])
    lengths = [len(v) for v in comps.values()]
    info = json.loads((root / "meta/info.json").read_text())
    _check_info(info, "v3.0", 2, sum(lengths))
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    data = pq.read_table(root / info["data_path"].format(chunk_index=0, file_index=0))
    _check_rows(data, 30, lengths)
    eps = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    tasks = pq.read_table(root / "meta/tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["task"]  # lerobot reads the task strings as the index
    names = dict(zip(tasks["task_index"].to_pylist(), tasks["task"].to_pylist()))
    assert sorted(names.values()) == ["open", "place"]
    frames, times = _decode_mp4(root / info["video_path"].format(video_key="observation.image", chunk_index=0, file_index=0))
    assert len(frames) == sum(lengths) and frames[0].shape == (90, 160, 3)
    for e, (cid, comp) in zip(eps, comps.items()):
        assert (e["dataset_from_index"], e["dataset_to_index"]) == (sum(lengths[:e["episode_index"]]), sum(lengths[:e["episode_index"] + 1]))
        assert e["tasks"] == [names[data["task_index"].to_numpy()[e["dataset_from_index"]]]]
        t0 = e["videos/observation.image/from_timestamp"]
        for i in range(len(comp)):  # LeRobot's lookup: from_timestamp + timestamp, within 1e-4 s
            j = int(np.argmin(np.abs(np.asarray(times) - (t0 + i / 30))))
            assert abs(times[j] - (t0 + i / 30)) < 1e-4
            assert np.abs(frames[j].astype(int) - comp[i]).mean() < 8  # H.264 of the composite
        assert "stats/action/mean" in e
    stats = json.loads((root / "meta/stats.json").read_text())
    assert np.asarray(stats["observation.image"]["mean"]).shape == (3, 1, 1) and stats["action"]["count"] == [sum(lengths)]
    assert s["bytes_per_frame"] > 0


def test_lerobot_v21_reads_back(exports, epic_dataset):
    import pyarrow.parquet as pq

    root, _ = exports["lerobot-v2.1"]
    comps = _composites(epic_dataset[0])
    lengths = [len(v) for v in comps.values()]
    info = json.loads((root / "meta/info.json").read_text())
    _check_info(info, "v2.1", 2, sum(lengths))
    assert info["total_videos"] == 2 and info["total_chunks"] == 1
    tables = [pq.read_table(root / info["data_path"].format(episode_chunk=0, episode_index=e)) for e in range(2)]
    import pyarrow as pa

    _check_rows(pa.concat_tables(tables), 30, lengths)
    episodes = [json.loads(x) for x in (root / "meta/episodes.jsonl").read_text().splitlines()]
    tasks = [json.loads(x) for x in (root / "meta/tasks.jsonl").read_text().splitlines()]
    ep_stats = [json.loads(x) for x in (root / "meta/episodes_stats.jsonl").read_text().splitlines()]
    assert [e["length"] for e in episodes] == lengths and sorted(t["task"] for t in tasks) == ["open", "place"]
    assert all(set(s["stats"]) >= {"observation.image", "observation.state", "action", *LEROBOT_DEFAULT} for s in ep_stats)
    for e, comp in enumerate(comps.values()):
        frames, times = _decode_mp4(root / info["video_path"].format(episode_chunk=0, video_key="observation.image", episode_index=e))
        assert len(frames) == len(comp) and np.allclose(times, np.arange(len(comp)) / 30, atol=1e-4)
        assert np.abs(frames[-1].astype(int) - comp[-1]).mean() < 8


def test_mcap_every_message_decodes(exports, epic_dataset):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    import cv2

    root, s = exports["mcap"]
    ds = Dataset.open(epic_dataset[0], "r")
    for cid in ds.clip_ids():
        clip = ds.clip(cid)
        T = clip.info.num_frames
        proprio = clip.read_array("labels/proprio")
        counts: dict[str, int] = {}
        with open(root / f"{cid}.mcap", "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            schemas = {sch.name for sch in reader.get_summary().schemas.values()}
            assert schemas == {"foxglove.CompressedImage", "foxglove.CameraCalibration", "foxglove.FrameTransform"}
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                t = round(message.log_time / 1e9 * clip.info.fps)
                assert decoded.timestamp.seconds * 10**9 + decoded.timestamp.nanos == message.log_time
                if schema.name == "foxglove.CompressedImage":
                    img = cv2.imdecode(np.frombuffer(decoded.data, np.uint8), cv2.IMREAD_COLOR)
                    assert img.shape == (90, 160, 3) and decoded.format == "jpeg"
                elif schema.name == "foxglove.CameraCalibration":
                    assert np.allclose(np.asarray(decoded.K).reshape(3, 3), clip.info.K)
                elif decoded.child_frame_id == "gripper":
                    assert np.allclose([decoded.translation.x, decoded.translation.y, decoded.translation.z],
                                       proprio[t, :3, 3], atol=1e-6)
        with open(root / f"{cid}.mcap", "rb") as fh:
            meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}["embodiswap"]
        assert meta["clip_id"] == cid and meta["hand"] == clip.acting_hand  # the hand the robot replaced
        n_valid = int(clip.read_array("labels/valid").sum())
        assert counts["/camera/source"] == counts["/camera/composite"] == counts["/camera/calibration"] == T
        posed = int(np.isfinite(proprio[:, 3, 3]).sum())
        assert counts["/tf"] == T + posed + n_valid
    assert s["files"] and s["bytes_per_frame"] > 0


def test_diffusion_policy_replay_buffer_opens(exports, epic_dataset):
    import zarr

    root, _ = exports["diffusion-policy"]
    assert (root / ".zgroup").is_file() and (root / "data" / "img" / ".zarray").is_file()  # zarr format 2 on disk
    group = zarr.open(str(root), mode="r")  # ReplayBuffer.create_from_path: zarr.open(path, mode)
    assert "data" in group and "meta" in group
    ends = group["meta"]["episode_ends"][:]
    comps = _composites(epic_dataset[0])
    assert ends.tolist() == np.cumsum([len(v) for v in comps.values()]).tolist()
    n = int(ends[-1])
    for key in group["data"].keys():  # every data array is time-first with the same length
        assert group["data"][key].shape[0] == n
    img = group["data"]["img"]
    assert img.shape == (n, 90, 160, 3) and img.chunks[0] == 1
    assert np.array_equal(img[: ends[0]], list(comps.values())[0])  # lossless
    assert group["data"]["action"].shape == (n, 9) and group["data"]["state"].shape == (n, 16)


def test_valid_only_and_refusing_to_overwrite(exports, epic_dataset, tmp_path):
    ds = epic_dataset[0]
    d = Dataset.open(ds, "r")
    n_valid = {c: int(d.clip(c).read_array("labels/valid").sum()) for c in d.clip_ids()}
    if sum(n_valid.values()):
        s = export(ds, "diffusion-policy", tmp_path / "v", valid_only=True, show_progress=False)
        assert s["frames"] == sum(n_valid.values())
    else:
        with pytest.raises(ExportError, match="no clip .* can be exported"):
            export(ds, "diffusion-policy", tmp_path / "v", valid_only=True, show_progress=False)
    root, _ = exports["mcap"]
    proc = subprocess.run([EXE, "export", "--data", str(ds), "--format", "mcap", "--out", str(root)], capture_output=True, text=True)
    assert proc.returncode == 2 and "already exists" in proc.stderr and "--force" in proc.stderr
    before = sorted(p.name for p in root.iterdir())
    proc = subprocess.run([EXE, "export", "--data", str(ds), "--format", "mcap", "--out", str(root), "--force",
                           "--clips", "epic-P01_11_0"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "kB per frame" in proc.stdout and sorted(p.name for p in root.iterdir()) == ["epic-P01_11_0.mcap"] != before


def test_force_never_replaces_the_dataset_it_exports(epic_dataset, tmp_path):
    """`--out` naming the dataset itself, a folder inside it, or a folder that holds it is refused even
    with --force (it used to replace the dataset with the export); every file stays as it was."""
    ds = epic_dataset[0]
    files = {p: p.stat().st_mtime_ns for p in ds.rglob("*") if p.is_file()}
    for out in (ds, ds / "clips" / "x", ds.parent, ds / ".." / ds.name):
        with pytest.raises(ExportError, match="the dataset .* being exported"):
            export(ds, "mcap", out, force=True, show_progress=False)
    assert {p: p.stat().st_mtime_ns for p in ds.rglob("*") if p.is_file()} == files
