"""What a user asks `embodiswap run` (or the dashboard's form) for, as one typed model.

`RunRequest` is validated the same way from the command line and from the web form; it
becomes the list of clips to process and the `PipelineSettings` of the run.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from embodiswap.tasks.settings import ACTIONS, PipelineSettings

# Embedded defaults per source: synthetic clips carry exact ground truth; real video does not.
DEFAULT_BACKENDS: dict[str, dict[str, str]] = {
    "synthetic": {"segment": "annotations", "hands": "annotations", "depth": "annotations", "inpaint": "annotations",
                  "camera": "annotations"},
    "existing": {"segment": "annotations", "hands": "annotations", "depth": "annotations", "inpaint": "annotations",
                 "camera": "annotations"},
    "video": {"segment": "grabcut", "hands": "mediapipe", "depth": "none", "inpaint": "temporal", "camera": "vo"},
}

DEFAULT_BACKENDS["epic"] = DEFAULT_BACKENDS["manifest"] = DEFAULT_BACKENDS["video"]  # real video, by another door

INPUT_PATH_FIELDS = ("video", "intrinsics", "epic_root", "annotations", "verb_classes", "video_info", "manifest")
"""The request's fields that name files or folders it reads."""


def parse_size(text: str | None) -> tuple[int, int] | None:
    """'640x480' -> (640, 480), parsed by `storage.video.parse_size`, at most 8192 per side."""
    from embodiswap.storage.video import parse_size as parse_wxh

    size = parse_wxh(text)
    if size is not None and max(size) > 8192:
        raise ValueError(f"size {text!r} is out of range (1..8192 per side)")
    return size


class RunRequest(BaseModel):
    """A dataset run: where, which robot, which clips, which backends, how to execute."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True)

    out: str
    """Path of the Zarr dataset to create or continue (e.g. data/kitchen.zarr)."""
    robot: str = "ur10_2f85"
    """Built-in robot name (see `embodiswap robots list`), a path to a URDF, or a robot.json (a URDF with
    its calibration, as in robots/assets/NAME/)."""
    source: Literal["synthetic", "video", "existing", "epic", "manifest"] = "synthetic"
    """Where clips come from: procedural synthetic demonstrations, a video file or image folder, EPIC-KITCHENS, a manifest, or the clips already in this dataset (existing)."""
    actions: list[str] = Field(default_factory=lambda: ["open", "close", "pour", "cut", "place"])
    """Synthetic: the actions to make clips of."""
    clips: int = 1
    """Synthetic: clips per action."""
    frames: int | None = None
    """A frame count: synthetic clips have this many frames (default 48); a video gives its first N."""
    frame_range: str | None = None
    """Video: the frames START:STOP[:STEP] to use (Python slice rules, e.g. 0:120:4); instead of --frames."""
    size: str | None = None
    """Frame size WIDTHxHEIGHT (synthetic default 320x240; video default: the video's own)."""
    seed: int = 0
    """Synthetic: random seed of scenes and motions."""
    hand: Literal["right", "left", "auto"] = "right"
    """The dominant hand (video: auto decides from the hands seen)."""
    video: str | None = None
    """Video: an mp4 (or other video) file, or a folder of images."""
    intrinsics: str | None = None
    """Video: a camera intrinsics JSON file (e.g. ../shared/data/camera/hd1080_intrinsics.json)."""
    fov_deg: float | None = None
    """Video: horizontal field of view, used when no intrinsics file is given."""
    action: str | None = None
    """Video: the action the clip shows (open, close, pour, cut, place)."""
    epic_root: str | None = None
    """EPIC: the EPIC-KITCHENS-100 folder holding P01/videos/P01_01.MP4 or P01/rgb_frames/P01_01/."""
    annotations: str | None = None
    """EPIC: an official annotation CSV (EPIC_100_train.csv or EPIC_100_validation.csv); EPIC_100_verb_classes.csv is read beside it."""
    verb_classes: str | None = None
    """EPIC: EPIC_100_verb_classes.csv (default: the file of that name beside --annotations)."""
    video_info: str | None = None
    """EPIC: EPIC_100_video_info.csv, the frame rate of each video (else read from the video)."""
    videos: list[str] = Field(default_factory=list)
    """EPIC: only these video ids, e.g. P01_01,P01_02 (default: all)."""
    participants: list[str] = Field(default_factory=list)
    """EPIC: only these participants, e.g. P01 (default: all)."""
    limit: int | None = None
    """EPIC: at most this many clips, in the annotation file's order."""
    manifest: str | None = None
    """Manifest: a CSV with columns video, start_frame, stop_frame, action, hand (one clip per row)."""
    backend: list[str] = Field(default_factory=list)
    """Backends as STEP=NAME, e.g. hands=mediapipe,inpaint=opencv (defaults depend on the source)."""
    runner: Literal["threads", "dask"] = "threads"
    """Task runner: threads (cheapest per task), or Dask worker processes (PyBullet holds the GIL, so rendering runs in parallel only in processes; a local cluster, or --dask-address)."""
    workers: int = 2
    """Parallel workers of the task runner."""
    dask_address: str | None = None
    """Dask: the scheduler address (tcp://host:8786); a local cluster is started when unset."""
    only_failed: bool = False
    """Retry only the clips that have a failed step."""

    @classmethod
    def old_spelling(cls, field: str, value: Any) -> str | None:
        """Why `value` for `field` is an old spelling, naming the new one; None when it is not.

        `--source dataset` became `--source existing`; a `--frames START:STOP` range became
        `--frame-range`. `upgraded` turns a request recorded with them into today's spelling.
        """
        if field == "source" and value == "dataset":
            return "--source dataset is now --source existing (the clips already in this dataset)"
        if field == "frames" and isinstance(value, str) and ":" in value:
            return f"--frames is a frame count now; a range of video frames is --frame-range {value}"
        return None

    @classmethod
    def upgraded(cls, data: dict[str, Any]) -> dict[str, Any]:
        """A request recorded before the renames (a dataset's `request` attribute) in today's spelling."""
        out = dict(data)
        if out.get("source") == "dataset":
            out["source"] = "existing"
        frames = out.get("frames")
        if isinstance(frames, str) and ":" in frames and not out.get("frame_range"):
            out["frame_range"], out["frames"] = frames, None
        return out

    @model_validator(mode="before")
    @classmethod
    def _refuse_old_spellings(cls, data: Any) -> Any:
        for key, value in (data.items() if isinstance(data, dict) else ()):
            why = cls.old_spelling(key, value)
            if why:
                raise ValueError(why)
        return data

    @model_validator(mode="before")
    @classmethod
    def _absolute_paths(cls, data: Any) -> Any:
        """Input paths as absolute paths, so the request recorded in the dataset replays from any
        folder (a later run with only --out takes them from there). A robot is a path only when
        it is not a built-in name and the file exists (else its check names the problem)."""
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for key in INPUT_PATH_FIELDS:
            if out.get(key):
                out[key] = os.path.abspath(os.path.expanduser(str(out[key])))
        robot = out.get("robot")
        if robot:
            from embodiswap.robots.robot import builtin_robots

            if str(robot) not in builtin_robots() and os.path.exists(os.path.expanduser(str(robot))):
                out["robot"] = os.path.abspath(os.path.expanduser(str(robot)))
        return out

    @field_validator("actions")
    @classmethod
    def _actions(cls, v: list[str]) -> list[str]:
        bad = [a for a in v if a not in ACTIONS]
        if bad:
            raise ValueError(f"unknown action(s) {', '.join(bad)}; known: {', '.join(ACTIONS)}")
        return v

    @field_validator("size")
    @classmethod
    def _size(cls, v: str | None) -> str | None:
        parse_size(v)
        return v

    @model_validator(mode="after")
    def _source(self) -> "RunRequest":
        if self.source == "video":
            if not self.video:
                raise ValueError("--source video needs --video PATH (an mp4 or a folder of images)")
            if self.action is not None and self.action not in ACTIONS:
                raise ValueError(f"unknown action {self.action!r}; known: {', '.join(ACTIONS)}")
        if self.source == "epic" and not (self.epic_root and self.annotations):
            raise ValueError("--source epic needs --epic-root DIR and --annotations CSV (e.g. EPIC_100_validation.csv)")
        if self.source == "manifest" and not self.manifest:
            raise ValueError("--source manifest needs --manifest CSV (columns video, start_frame, stop_frame, action, hand)")
        if self.clips < 1 or self.workers < 1:
            raise ValueError("--clips and --workers must be at least 1")
        if self.frames is not None and self.frames < 1:
            raise ValueError(f"--frames {self.frames}: a clip needs at least 1 frame")
        if self.frame_range is not None:
            if self.source != "video":
                raise ValueError(f"--frame-range is for --source video; {self.source} clips take --frames N")
            if self.frames is not None:
                raise ValueError("give --frames N (the first N frames) or --frame-range START:STOP[:STEP], not both")
        self.backend_choices()
        return self

    def backend_choices(self) -> dict[str, str]:
        choices = dict(DEFAULT_BACKENDS[self.source])
        for item in self.backend:
            step, sep, name = item.partition("=")
            if not sep or not name:
                raise ValueError(f"--backend {item!r} is not STEP=NAME, e.g. hands=mediapipe")
            if step not in choices:
                raise ValueError(f"--backend {item!r}: {step!r} has no backends; steps with backends: {', '.join(choices)}")
            choices[step] = name
        return choices

    def pipeline_settings(self, base: PipelineSettings | None = None) -> PipelineSettings:
        base = base or PipelineSettings()
        return base.model_validate({**base.model_dump(), "robot": self.robot}).with_backends(self.backend_choices())


def synthetic_clips(req: RunRequest) -> list[dict[str, Any]]:
    """One entry per synthetic clip: its id, its source spec, and its attributes (known before rendering)."""
    from embodiswap.storage.dataset import ClipAttrs
    from embodiswap.storage.sources import synthetic

    settings = synthetic.SynthSettings(
        actions=req.actions, clips=req.clips, frames=int(req.frames or 48), size=req.size or "320x240",
        hand=req.hand if req.hand != "auto" else "right", seed=req.seed,
    )
    W, H = settings.width_height
    K = synthetic.egocentric_camera(W, H).K
    entries = []
    for action in settings.actions:
        for index in range(settings.clips):
            attrs = ClipAttrs(source="synthetic", action=action, hand=settings.hand, fps=settings.fps, K=K.tolist(),
                              size=(W, H), num_frames=settings.frames)
            entries.append({
                "clip_id": synthetic.clip_id(action, index, settings),
                "source": {"kind": "synthetic", "action": action, "index": index, "synth": settings.model_dump(mode="json")},
                "attrs": attrs.model_dump(mode="json"),
            })
    return entries


def video_clips(req: RunRequest) -> list[dict[str, Any]]:
    from embodiswap.storage.sources import video_source

    # The source spec keeps the frames as START:STOP text ("0:N" for a count), as it always did.
    frames = req.frame_range if req.frame_range is not None else (None if req.frames is None else str(req.frames))
    return [video_source.clip_entry(req.video, intrinsics=req.intrinsics, fov_deg=req.fov_deg, frames=frames,
                                    size=parse_size(req.size), action=req.action or "place", hand=req.hand)]


def epic_clips(req: RunRequest) -> list[dict[str, Any]]:
    """One clip per kept EPIC-KITCHENS-100 narration (`storage.sources.epic`)."""
    from embodiswap.storage.sources import epic

    scan = epic.scan(epic.EpicRequest(
        root=Path(req.epic_root), annotations=Path(req.annotations), video_info=Path(req.video_info) if req.video_info else None,
        verb_classes=Path(req.verb_classes) if req.verb_classes else None,
        videos=tuple(req.videos), participants=tuple(req.participants), actions=tuple(req.actions), limit=req.limit,
        size=parse_size(req.size), hand=req.hand if req.hand != "auto" else "right",
        intrinsics=Path(req.intrinsics) if req.intrinsics else None))
    if not scan.entries:
        raise epic.EpicError(f"no clip in {req.annotations} has one of the actions {', '.join(req.actions)} "
                             f"(with these --videos/--participants). Fix: check the filters")
    return scan.entries


def manifest_clips(req: RunRequest) -> list[dict[str, Any]]:
    """One clip per row of a manifest CSV (`storage.sources.manifest`)."""
    from embodiswap.storage.sources import manifest

    return manifest.scan(req.manifest, size=parse_size(req.size))


def dataset_clips(req: RunRequest) -> list[dict[str, Any]]:
    from embodiswap.storage.dataset import Dataset

    ds = Dataset.open(req.out)
    return [{"clip_id": cid, "source": {"kind": "dataset"}, "attrs": None} for cid in ds.clip_ids()]


def clip_entries(req: RunRequest) -> list[dict[str, Any]]:
    """The clips a request covers; a continued dataset keeps the clips it already has."""
    new = {"synthetic": synthetic_clips, "video": video_clips, "existing": dataset_clips, "epic": epic_clips,
           "manifest": manifest_clips}[req.source](req)
    if req.source != "existing" and Path(req.out).exists():
        from embodiswap.storage.dataset import Dataset

        have = {e["clip_id"] for e in new}
        new += [{"clip_id": c, "source": {"kind": "dataset"}, "attrs": None}
                for c in Dataset.open(req.out).clip_ids() if c not in have]
    if Path(req.out).exists():  # a Therblig boundary's dominant hand is the clip's hand (storage/boundaries.py)
        from embodiswap.storage import boundaries

        marked = boundaries.load(req.out).clips
        for e in new:
            b = marked.get(e["clip_id"])
            if b is not None and b.hand and e.get("attrs") and e["attrs"]["hand"] != b.hand:
                e["attrs"] = {**e["attrs"], "hand": b.hand, "extra": {**e["attrs"].get("extra", {}), "hand_requested": b.hand}}
    return new
