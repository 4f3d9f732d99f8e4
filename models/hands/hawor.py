"""HaWoR hands and camera poses, the paper's hand model (an adapter; user-installed repository).

HaWoR (github.com/ThunderVVV/HaWoR) is not a Python package: the user clones it, installs its
requirements, downloads its checkpoints and the MANO hand model, and points `repo_dir` at the
checkout (it is put on the import path, as HaWoR's own scripts expect to run from there).

What runs: HaWoR's hand detector (its YOLO `detector.pt`) finds the dominant hand's box per
frame (gaps inside the track interpolated, as HaWoR does); `HAWOR.inference` regresses MANO
parameters over 16-frame windows with the video's focal length and principal point; HaWoR's
MANO layer gives the 21 joints in camera coordinates, in OpenPose/MANO order (HaWoR's MANO
wrapper, like HaMeR's, appends the five fingertips and reorders to OpenPose). The 2D keypoints
are those joints projected with K. Camera poses come from HaWoR's SLAM stage
(`scripts/hawor_slam.py`, DROID-SLAM + Metric3D) when its output file is given as `slam_file`;
otherwise they are identity.

HaWoR reads frames from image files, so the frames are written as JPEGs into `work_dir`
(a folder the user gives; nothing else is written).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np

from embodiswap.models.optional import MissingDependencyError, present, require
from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.weights import MissingWeightsError, require_weights

WHAT = "the HaWoR hand backend"
REPO = "github.com/ThunderVVV/HaWoR"
INSTALL = (
    f"git clone --recursive https://{REPO}, install its requirements (README 'Installation'), run its "
    "scripts/download_models.sh for weights/hawor/checkpoints/hawor.ckpt, weights/hawor/model_config.yaml and "
    "weights/external/detector.pt, and put MANO_RIGHT.pkl (and MANO_LEFT.pkl) from the MANO site "
    "(mano.is.tue.mpg.de, 'Models & Code', after registering) into _DATA/data/mano/ of the checkout; then pass "
    "repo_dir=PATH_OF_THE_CHECKOUT"
)


def interpolate_boxes(boxes: np.ndarray, found: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill the frames between the first and last detection by linear interpolation.

    Args:
        boxes: (T, 5) x0, y0, x1, y1, confidence; rows where `found` is False are ignored.
        found: (T,) bool.

    Returns:
        boxes (T, 5) and valid (T,): True from the first to the last detection.
    """
    T = len(found)
    idx = np.flatnonzero(found)
    valid = np.zeros(T, bool)
    out = np.zeros_like(boxes, dtype=np.float64)
    if len(idx) == 0:
        return out, valid
    valid[idx[0] : idx[-1] + 1] = True
    t = np.arange(T)
    for c in range(boxes.shape[1]):
        out[:, c] = np.interp(t, idx, boxes[idx, c])
    out[~valid] = 0
    return out, valid


def project(points_3d: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 2) pixels of (..., 3) camera-frame points."""
    z = np.maximum(points_3d[..., 2:3], 1e-6)
    return (points_3d[..., :2] / z) * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])


class HaWoRHands:
    """The dominant hand's 21 keypoints (and camera poses) by HaWoR.

    Args:
        repo_dir: the HaWoR checkout, with its weights and MANO files in place.
        work_dir: a folder for the frames HaWoR reads (JPEG files, one folder per clip).
        checkpoint: the HaWoR checkpoint; default weights/hawor/checkpoints/hawor.ckpt in repo_dir.
        detector: HaWoR's hand detector; default weights/external/detector.pt in repo_dir.
        slam_file: HaWoR's SLAM output for this clip (.npz from scripts/hawor_slam.py) for the
            camera poses; None gives identity poses.
        detection_threshold: the detector's confidence threshold.
        device: torch device.
    """

    def __init__(
        self,
        repo_dir: str | None = None,
        work_dir: str | None = None,
        checkpoint: str | None = None,
        detector: str | None = None,
        slam_file: str | None = None,
        detection_threshold: float = 0.2,
        device: str = "cuda",
    ) -> None:
        repo, self.checkpoint, self.detector, self.slam_file = self.check_ready(
            repo_dir=repo_dir, work_dir=work_dir, checkpoint=checkpoint, detector=detector, slam_file=slam_file)
        self.work_dir = Path(work_dir)
        self.torch = require("torch", what=WHAT)
        require("ultralytics", what=WHAT)
        if str(repo) not in sys.path:  # HaWoR's modules import each other from the checkout's root
            sys.path.insert(0, str(repo))
        try:
            hawor_model = importlib.import_module("lib.models.hawor")
            configs = importlib.import_module("hawor.configs")
            self.process = importlib.import_module("hawor.utils.process")
            self.rotation = importlib.import_module("hawor.utils.rotation")
        except ImportError as exc:
            raise MissingDependencyError(f"{WHAT}: the HaWoR checkout at {str(repo)!r} does not import ({exc}). {INSTALL}") from exc
        cfg = configs.get_config(str(self.checkpoint.parent.parent / "model_config.yaml"), update_cachedir=True)
        if cfg.MODEL.BACKBONE.TYPE == "vit" and "BBOX_SHAPE" not in cfg.MODEL:
            cfg.defrost()
            cfg.MODEL.BBOX_SHAPE = [192, 256]  # as HaWoR's demo sets it for the ViT backbone
            cfg.freeze()
        self.device = self.torch.device(device)
        self.model = hawor_model.HAWOR.load_from_checkpoint(str(self.checkpoint), strict=False, cfg=cfg).to(self.device).eval()
        from ultralytics import YOLO

        self.yolo = YOLO(str(self.detector))
        self.detection_threshold = float(detection_threshold)

    @classmethod
    def check_ready(cls, *, repo_dir: str | None, work_dir: str | None, checkpoint: str | None, detector: str | None,
                    slam_file: str | None):
        """What the constructor checks before it loads anything, without loading: the HaWoR checkout,
        its checkpoint (with its model_config.yaml), the detector, MANO's right hand, the SLAM file
        where given, the work folder setting, and the torch and ultralytics packages (found, not
        imported). Returns (checkout, checkpoint, detector, SLAM file or None).
        `embodiswap run` calls it before anything is written (`models.registry.backend_problem`)."""
        if not repo_dir or not (Path(repo_dir) / "lib" / "models" / "hawor.py").is_file():
            given = "none given" if not repo_dir else f"{str(repo_dir)!r} has no lib/models/hawor.py"
            raise MissingDependencyError(f"{WHAT} needs a HaWoR checkout in the setting 'repo_dir' ({given}). To get it: {INSTALL}")
        repo = Path(repo_dir).resolve()
        ckpt = require_weights(checkpoint or repo / "weights/hawor/checkpoints/hawor.ckpt", what=WHAT, setting="checkpoint", source=INSTALL)
        require_weights(ckpt.parent.parent / "model_config.yaml", what=WHAT, setting="checkpoint (its ../../model_config.yaml)", source=INSTALL)
        det = require_weights(detector or repo / "weights/external/detector.pt", what=WHAT, setting="detector", source=INSTALL)
        require_weights(repo / "_DATA/data/mano/MANO_RIGHT.pkl", what=WHAT, setting="repo_dir (_DATA/data/mano/MANO_RIGHT.pkl)", source=INSTALL)
        slam = require_weights(slam_file, what=WHAT, setting="slam_file", source=INSTALL) if slam_file else None
        if not work_dir:
            raise ValueError(f"{WHAT} needs a folder for the frame files HaWoR reads in the setting 'work_dir'")
        present("torch", what=WHAT)
        present("ultralytics", what=WHAT)
        return repo, ckpt, det, slam

    def frame_files(self, clip: ClipFrames) -> list[str]:
        import cv2

        folder = self.work_dir / clip.clip_id
        folder.mkdir(parents=True, exist_ok=True)
        files = []
        for t, frame in enumerate(np.asarray(clip.rgb, np.uint8)):
            path = folder / f"{t:06d}.jpg"
            cv2.imwrite(str(path), frame[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
            files.append(str(path))
        return files

    def detect(self, files: list[str], hand: str | None) -> tuple[str, np.ndarray, np.ndarray]:
        """The dominant hand, its (T, 5) boxes and (T,) detected flags (HaWoR's classes: 0 left, 1 right)."""
        T = len(files)
        boxes = {c: np.zeros((T, 5)) for c in (0, 1)}
        found = {c: np.zeros(T, bool) for c in (0, 1)}
        for t, f in enumerate(files):
            r = self.yolo(f, conf=self.detection_threshold, verbose=False)[0].boxes
            xyxy, conf, cls = r.xyxy.cpu().numpy(), r.conf.cpu().numpy(), r.cls.cpu().numpy().astype(int)
            for c in (0, 1):
                k = np.flatnonzero(cls == c)
                if len(k):
                    best = k[np.argmax(conf[k])]
                    boxes[c][t] = (*xyxy[best], conf[best])
                    found[c][t] = True
        c = {"left": 0, "right": 1}.get(hand or "", int(found[1].sum() >= found[0].sum()))
        return ("left", "right")[c], boxes[c], found[c]

    def camera_poses(self, T: int) -> np.ndarray:
        poses = np.tile(np.eye(4), (T, 1, 1))
        if self.slam_file is None:
            return poses
        custom = importlib.import_module("lib.eval_utils.custom_utils")
        R_c2w, t_c2w, _, _ = custom.load_slam_cam(str(self.slam_file))
        R_c2w, t_c2w = np.asarray(R_c2w, np.float64), np.asarray(t_c2w, np.float64)
        if len(R_c2w) != T:
            raise ValueError(f"{WHAT}: slam_file {str(self.slam_file)!r} has {len(R_c2w)} poses, the clip {T} frames")
        poses[:, :3, :3], poses[:, :3, 3] = R_c2w, t_c2w.reshape(T, 3)
        return poses

    def __call__(self, clip: ClipFrames) -> HandTrack:
        torch = self.torch
        T = clip.num_frames
        K = np.asarray(clip.K, np.float64)
        files = self.frame_files(clip)
        hand, boxes, found = self.detect(files, clip.hand)
        boxes, valid = interpolate_boxes(boxes, found)
        kp3 = np.zeros((T, 21, 3), np.float32)
        if valid.any():
            idx = np.flatnonzero(valid)
            with torch.no_grad():
                res = self.model.inference(
                    [files[i] for i in idx], boxes[idx], img_focal=float(K[0, 0]), img_center=[float(K[0, 2]), float(K[1, 2])],
                    device=self.device, do_flip=hand == "left",
                )  # fmt: skip
                rotmat = res["pred_rotmat"]  # (n, 16, 3, 3)
                aa = self.rotation.rotation_matrix_to_angle_axis(rotmat.reshape(-1, 3, 3)).reshape(-1, 16, 3)
                if hand == "left":  # HaWoR regresses left hands mirrored: un-mirror the rotations
                    aa[..., 1:] *= -1
                run = self.process.run_mano if hand == "right" else self.process.run_mano_left
                mano = run(res["pred_trans"].reshape(1, -1, 3), aa[None, :, 0], aa[None, :, 1:].reshape(1, -1, 45), betas=res["pred_shape"].reshape(1, -1, 10))
            kp3[idx] = mano["joints"].reshape(-1, 21, 3).float().cpu().numpy()
        kp2 = project(kp3, K).astype(np.float32)
        kp2[~valid] = 0
        conf = np.where(valid, np.where(found, boxes[:, 4], 0.5 * boxes[:, 4]), 0).astype(np.float32)
        return HandTrack(keypoints_2d=kp2, keypoints_3d=kp3, valid=valid, camera_pose=self.camera_poses(T), hand=hand, confidence=conf)
