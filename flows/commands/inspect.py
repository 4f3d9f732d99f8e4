"""`embodiswap inspect`: open a clip's Rerun recording (or serve it to a browser)."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

from embodiswap.flows.cli_models import port_type


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="the dataset (.zarr) or a recording (.rrd)")
    parser.add_argument("--clip", help="the clip id (default: the first clip with a recording)")
    parser.add_argument("--serve", action="store_true", help="serve the web viewer and print its URL instead of opening the native viewer")
    parser.add_argument("--port", type=port_type(allow_free=True), default=0, help="web viewer port with --serve (default: a free one)")


def _clip_ids(path: Path) -> list[str] | None:
    """The dataset's clip ids, or None where `path` is not a dataset that opens."""
    from embodiswap.storage.dataset import Dataset, DatasetError

    try:
        return sorted(Dataset.open(path, "r").clip_ids())
    except (DatasetError, OSError, ValueError):
        return None


def find_recording(path: Path, clip: str | None) -> Path:
    from embodiswap.tasks.inspect import recording_path

    if path.suffix == ".rrd" and path.is_file():
        return path
    if clip:
        rrd = recording_path(path, clip)
        if not rrd.is_file():
            known = _clip_ids(path)
            if known is not None and clip not in known:
                raise SystemExit(f"embodiswap inspect: {path} has no clip {clip!r}; its clips: {', '.join(known) or 'none'} "
                                 f"(embodiswap info {path})")
            raise SystemExit(f"embodiswap inspect: clip {clip} of {path} has no recording at {rrd}; run `embodiswap run --out {path} ...` (its inspect step writes it)")
        return rrd
    folder = recording_path(path, "x").parent
    found = sorted(folder.glob("*.rrd")) if folder.is_dir() else []
    if not found:
        raise SystemExit(f"embodiswap inspect: no recordings in {folder}; run `embodiswap run --out {path} ...` first")
    return found[0]


def run(args: argparse.Namespace) -> int:
    rrd = find_recording(Path(args.path), args.clip)
    if not args.serve:
        exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
        print(f"opening {rrd} in the Rerun viewer (use --serve on a machine without a display)")
        return subprocess.call([exe, str(rrd)])
    from embodiswap.flows.viewer import serve_folder, start_web_viewer, viewer_url

    import socket

    files = serve_folder(rrd.parent)
    rrd_url = f"http://127.0.0.1:{files.server_address[1]}/{rrd.name}"
    port = args.port
    if port == 0:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
    viewer = start_web_viewer(port, rrd_url)
    print(f"Rerun web viewer: {viewer_url(port, rrd_url)}", flush=True)
    print("Ctrl-C to stop", flush=True)
    try:
        while viewer.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.terminate()
        viewer.wait(timeout=10)
        files.shutdown()
    return 0
