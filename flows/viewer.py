"""Serve Rerun recordings to a browser: the web viewer from the rerun-sdk wheel, and the .rrd
files from a folder over HTTP with a CORS header (the viewer fetches them cross-origin)."""

from __future__ import annotations

import functools
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote


class _CORSHandler(SimpleHTTPRequestHandler):
    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def log_message(self, *args) -> None:  # quiet: this is a helper server, not the product
        pass


def serve_folder(folder: Path, host: str = "127.0.0.1", port: int = 0) -> ThreadingHTTPServer:
    """Serve `folder` read-only over HTTP (with CORS) in a daemon thread; returns the server."""
    handler = functools.partial(_CORSHandler, directory=str(folder))
    server = ThreadingHTTPServer((host, port), handler)
    threading.Thread(target=server.serve_forever, daemon=True, name="rrd-files").start()
    return server


def viewer_argv(host: str, port: int, placeholder_url: str) -> list[str]:
    """The Rerun binary of the rerun-sdk wheel serving only its web viewer on host:port.

    Given a URL to show, `--serve-web` hosts the viewer alone (no gRPC proxy port); pages pass
    their own `?url=`. The binary is run directly, not through the `rerun` Python wrapper, whose
    death would leave the binary holding the port; `rr.serve_web_viewer` would bind 0.0.0.0.
    """
    import rerun_cli

    exe = Path(rerun_cli.__file__).resolve().parent / "rerun"
    return [str(exe), "--serve-web", "--bind", host, "--web-viewer-port", str(port), placeholder_url]


def start_web_viewer(port: int, placeholder_url: str, host: str = "127.0.0.1"):
    """Start Rerun's web viewer (from the wheel, offline) bound to `host`; returns the process."""
    import subprocess

    return subprocess.Popen(viewer_argv(host, port, placeholder_url), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def viewer_url(viewer_port: int, rrd_url: str, host: str = "127.0.0.1") -> str:
    """The URL that opens `rrd_url` in the web viewer (WebGL: works without a GPU)."""
    return f"http://{host}:{viewer_port}/?url={quote(rrd_url, safe='')}&renderer=webgl"
