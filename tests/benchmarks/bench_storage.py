"""Image codecs of the dataset: bytes, write and read time per frame, PSNR (`make bench`).

Two sets of 640x480 frames: a PyBullet TinyRenderer scene seen from a moving camera (what the
synthetic source and the robot renders look like) and real egocentric frames decoded from
../shared/data/video/hawor_kitchen_plate.mp4. Each codec writes the frames through
`Clip.write_array` and reads them back through `Clip.read_array`; beside them, the same frames
as one JPEG (q90) or PNG file each through OpenCV, the usual alternative. Ratios are against
the JPEG files, measured in the same process.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from embodiswap.storage.codecs import parse_codec
from embodiswap.storage.dataset import ClipAttrs, Dataset

W, H = 640, 480
FRAMES = 24
CODECS = ["zstd", "png", "jpegxl:lossless", "jpeg:90", "jpeg:95", "avif:80", "jpegxl:90"]
REPEATS = 3  # best of three: the machine is shared


def synthetic_frames(n: int = FRAMES, with_depth: bool = False):
    """(n, H, W, 3) uint8 renders of a table scene from pybullet_data, camera moving; with
    ``with_depth`` also (n, H, W) float32 depth in metres and the (n, H, W) bool mask of the teddy."""
    import pybullet as pb
    import pybullet_data

    from embodiswap.robots.camera import PinholeCamera, look_at, render

    client = pb.connect(pb.DIRECT)
    try:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        pb.loadURDF("plane.urdf", physicsClientId=client)
        pb.loadURDF("table/table.urdf", [0, 0, 0], physicsClientId=client)
        pb.loadURDF("tray/traybox.urdf", [0.15, 0.1, 0.63], globalScaling=0.6, physicsClientId=client)
        pb.loadURDF("duck_vhacd.urdf", [-0.2, 0.05, 0.65], globalScaling=1.2, physicsClientId=client)
        teddy = pb.loadURDF("teddy_vhacd.urdf", [0.05, -0.2, 0.65], globalScaling=2.0, physicsClientId=client)
        for i, colour in enumerate([(0.8, 0.2, 0.2, 1), (0.2, 0.6, 0.3, 1), (0.2, 0.3, 0.8, 1)]):
            body = pb.loadURDF("cube_small.urdf", [-0.1 + 0.1 * i, 0.2, 0.65], globalScaling=1.5, physicsClientId=client)
            pb.changeVisualShape(body, -1, rgbaColor=colour, physicsClientId=client)
        camera = PinholeCamera.from_fov(W, H, 65.0)
        frames, depths, masks = [], [], []
        for t in range(n):
            eye = [0.05 * np.sin(t / 6), -0.55 + 0.01 * t, 1.15 + 0.02 * np.cos(t / 5)]
            rgb, depth, seg = render(client, camera, look_at(eye, [0.0, 0.05, 0.63]), shadow=True, light_direction=(0.4, -0.3, 1.0))
            frames.append(rgb)
            depths.append(depth)
            masks.append((seg & ((1 << 24) - 1)) == teddy)
        if with_depth:
            return np.stack(frames), np.stack(depths).astype(np.float32), np.stack(masks)
        return np.stack(frames)
    finally:
        pb.disconnect(client)


def real_frames(video: Path, n: int = FRAMES) -> np.ndarray:
    """(n, H, W, 3) uint8 frames spread over the clip, resized with area interpolation."""
    import av
    import cv2

    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        total = stream.frames or 121
        keep = set(np.linspace(0, total - 1, n).round().astype(int).tolist())
        frames = [
            cv2.resize(frame.to_ndarray(format="rgb24"), (W, H), interpolation=cv2.INTER_AREA)
            for i, frame in enumerate(container.decode(stream))
            if i in keep
        ]
    return np.stack(frames[:n])


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def best_time(fn, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure_codec(root: Path, frames: np.ndarray, spec: str, chunk_frames: int | None = None) -> dict:
    n = len(frames)
    ds = Dataset.create(root / f"{spec.replace(':', '_')}-{chunk_frames}.zarr", image_codec=spec)
    K = [[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]]
    clip = ds.create_clip("c0", ClipAttrs(source="bench", action="open", hand="right", fps=30, K=K, size=(W, H), num_frames=n))
    write_s = best_time(lambda: clip.write_array("source/rgb", frames, chunk_frames=chunk_frames))
    read_s = best_time(lambda: clip.read_array("source/rgb"))
    picks = np.random.default_rng(0).integers(0, n, 8)
    one_s = best_time(lambda: [clip.read_array("source/rgb", slice(i, i + 1)) for i in picks]) / len(picks)
    back = clip.read_array("source/rgb")
    folder = ds.path / "clips/c0/source/rgb"
    return {
        "name": spec if chunk_frames is None else f"{spec} x{chunk_frames}",
        "bytes": folder_bytes(folder) / n,
        "write_ms": 1e3 * write_s / n,
        "read_ms": 1e3 * read_s / n,
        "one_ms": 1e3 * one_s,
        "psnr": min(psnr(a, b) for a, b in zip(frames, back)),
        "chunk": clip.array_info("source/rgb")["chunks"][0],
        "files": sum(1 for p in folder.iterdir() if p.name != "zarr.json"),
    }


def measure_files(root: Path, frames: np.ndarray, ext: str) -> dict:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, 90] if ext == "jpg" else []
    folder = root / f"files-{ext}"
    folder.mkdir()
    paths = [folder / f"{i:05d}.{ext}" for i in range(len(frames))]

    def write():
        for path, frame in zip(paths, frames):
            ok, buf = cv2.imencode(f".{ext}", frame, params)
            path.write_bytes(buf.tobytes())

    def read():
        return [cv2.imdecode(np.frombuffer(p.read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED) for p in paths]

    write_s = best_time(write)
    read_s = best_time(read)
    back = read()
    n = len(frames)
    return {
        "name": f"cv2 {ext.upper().replace('JPG', 'JPEG')} files" + (" q90" if ext == "jpg" else ""),
        "bytes": folder_bytes(folder) / n,
        "write_ms": 1e3 * write_s / n,
        "read_ms": 1e3 * read_s / n,
        "one_ms": 1e3 * read_s / n,
        "psnr": min(psnr(a, b) for a, b in zip(frames, back)),
        "chunk": 1,
        "files": n,
    }


def print_table(title: str, frames: np.ndarray, rows: list[dict], baseline: dict) -> None:
    raw = frames[0].nbytes
    print(f"\n{title}: {len(frames)} frames {W}x{H}, raw {raw / 1e3:.0f} kB/frame; '/base' columns are ratios to {baseline['name']}")
    print(f"{'codec':22s} {'kB/frame':>9s} {'x raw':>6s} {'/base':>6s} {'write ms':>9s} {'/base':>6s} {'read ms':>8s} "
          f"{'/base':>6s} {'1-frame ms':>10s} {'PSNR dB':>8s} {'chunk':>5s} {'files':>5s}")
    for r in rows:
        p = "lossless" if r["psnr"] == float("inf") else f"{r['psnr']:.1f}"
        print(
            f"{r['name']:22s} {r['bytes'] / 1e3:9.1f} {raw / r['bytes']:6.1f} {r['bytes'] / baseline['bytes']:6.2f} "
            f"{r['write_ms']:9.2f} {r['write_ms'] / baseline['write_ms']:6.2f} {r['read_ms']:8.2f} "
            f"{r['read_ms'] / baseline['read_ms']:6.2f} {r['one_ms']:10.2f} {p:>8s} {r['chunk']:5d} {r['files']:5d}"
        )


@pytest.mark.parametrize("kind", ["synthetic", "real"])
def test_bench_image_codecs(tmp_path, shared_data, kind):
    frames = synthetic_frames() if kind == "synthetic" else real_frames(shared_data / "video/hawor_kitchen_plate.mp4")
    assert frames.shape == (FRAMES, H, W, 3)
    rows = [measure_codec(tmp_path, frames, spec) for spec in CODECS]
    files = [measure_files(tmp_path, frames, "jpg"), measure_files(tmp_path, frames, "png")]
    print_table(f"{kind} frames", frames, rows + files, files[0])
    for row in rows:  # the numbers must at least be sane: lossless is exact, lossy is close
        assert row["psnr"] == float("inf") or (parse_codec(row["name"]).lossy and row["psnr"] > 30)


def test_bench_image_chunking(tmp_path, shared_data):
    frames = real_frames(shared_data / "video/hawor_kitchen_plate.mp4")
    rows = [measure_codec(tmp_path, frames, "jpeg:90", chunk_frames=k) for k in (1, 2, 4, 8, 24)]
    print_table("real frames, jpeg:90 by frames per chunk", frames, rows, rows[0])


def test_bench_depth_and_masks(tmp_path):
    """Rendered depth (float32, metres) and a body-like mask with the default codec (zstd,
    byte-shuffled for multi-byte dtypes) against plain zstd of the same bytes."""
    import numcodecs

    _, depth, mask = synthetic_frames(with_depth=True)
    n = len(depth)
    ds = Dataset.create(tmp_path / "d.zarr")
    K = [[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]]
    clip = ds.create_clip("c0", ClipAttrs(source="bench", action="open", hand="right", fps=30, K=K, size=(W, H), num_frames=n))
    print(f"\nrendered depth and mask, {n} frames {W}x{H}; mask covers {mask.mean():.1%} of the pixels")
    print(f"{'array':18s} {'raw kB/frame':>12s} {'stored kB/frame':>15s} {'x raw':>7s} {'plain zstd x raw':>16s} {'write ms':>9s} {'read ms':>8s}")
    for name, data in (("annotations/depth", depth), ("annotations/mask", mask)):
        write_s = best_time(lambda: clip.write_array(name, data))
        read_s = best_time(lambda: clip.read_array(name))
        assert np.array_equal(clip.read_array(name), data)
        stored = folder_bytes(ds.path / "clips/c0" / name) / n
        plain = len(numcodecs.Zstd(level=3).encode(data.tobytes())) / n
        raw = data[0].nbytes
        print(f"{name:18s} {raw / 1e3:12.1f} {stored / 1e3:15.2f} {raw / stored:7.1f} {raw / plain:16.1f} "
              f"{1e3 * write_s / n:9.2f} {1e3 * read_s / n:8.2f}")
