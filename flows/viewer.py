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


def start_web_viewer(port: int = 0) -> int:
    """Start Rerun's web viewer (served from the wheel, offline); returns its port."""
    import socket

    import rerun as rr

    if port == 0:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
    rr.serve_web_viewer(web_port=port, open_browser=False)
    return port


def viewer_url(viewer_port: int, rrd_url: str, host: str = "127.0.0.1") -> str:
    """The URL that opens `rrd_url` in the web viewer (WebGL: works without a GPU)."""
    return f"http://{host}:{viewer_port}/?url={quote(rrd_url, safe='')}&renderer=webgl"
