"""Build MediaPipe's hand landmarker bundle (`hand_landmarker.task`) from a PyPI wheel.

mediapipe 1.2.x ships no hand model and nothing here may download weights at run time, so the
bundle is made once at set-up time (`make mediapipe-model`): `pip download --no-deps
mediapipe==0.10.21` (the last wheel that carries the hand models), take its two TFLite files
out and zip them under the names the 1.2.x `HandLandmarker` reads.

Usage:
    python -m embodiswap.models.hands.build_mediapipe_model [--out PATH] [--wheel FILE]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

WHEEL_VERSION = "0.10.21"
# member in the 0.10.21 wheel -> name inside the .task bundle
MEMBERS: dict[str, str] = {
    "mediapipe/modules/palm_detection/palm_detection_full.tflite": "hand_detector.tflite",
    "mediapipe/modules/hand_landmark/hand_landmark_full.tflite": "hand_landmarks_detector.tflite",
}
DEFAULT_OUT = Path(sys.prefix) / "share" / "embodiswap" / "hand_landmarker.task"


def download_wheel(dest: Path) -> Path:
    """`pip download --no-deps mediapipe==0.10.21` into `dest`; returns the wheel's path."""
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", f"mediapipe=={WHEEL_VERSION}", "-d", str(dest)]
    result = subprocess.run(cmd, capture_output=True, text=True)
    wheels = sorted(dest.glob(f"mediapipe-{WHEEL_VERSION}-*.whl"))
    if result.returncode != 0 or not wheels:
        raise RuntimeError(
            f"building the MediaPipe hand model: `{' '.join(cmd)}` failed (exit {result.returncode}):\n"
            f"{result.stderr.strip()}\nFix: make PyPI reachable, or download that wheel elsewhere and pass it "
            "with --wheel FILE"
        )
    return wheels[0]


def build_bundle(wheel: Path, out: Path) -> Path:
    """Zip the palm detector and landmark models of `wheel` into the bundle `out`."""
    with zipfile.ZipFile(wheel) as whl:
        missing = [m for m in MEMBERS if m not in whl.namelist()]
        if missing:
            raise RuntimeError(
                f"building the MediaPipe hand model: {wheel} has no {', '.join(missing)}; "
                f"use the mediapipe {WHEEL_VERSION} wheel"
            )
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".task.part")
        # the .task loader memory-maps members, so store them uncompressed
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as task:
            for member, name in MEMBERS.items():
                # a fixed date makes the bundle byte-identical on every build
                task.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), whl.read(member))
        tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"bundle to write (default {DEFAULT_OUT})")
    parser.add_argument("--wheel", type=Path, help=f"a local mediapipe {WHEEL_VERSION} wheel (default: pip download it)")
    parser.add_argument("--force", action="store_true", help="rebuild even if the bundle exists")
    args = parser.parse_args(argv)
    if args.out.is_file() and not args.force:
        print(f"{args.out} exists")
        return 0
    if args.wheel is not None:
        build_bundle(args.wheel, args.out)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            build_bundle(download_wheel(Path(tmp)), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
