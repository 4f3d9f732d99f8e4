"""The dashboard's Therblig boundary editor, server side: read and save one clip's boundary.

`GET /api/datasets/{name}/clips/{clip}/boundary` returns `{"boundary": {...} | null, "num_frames",
"hand"}`; `POST` with `{"start", "end", "hand"}` (frames 0-based, both included; hand left, right
or null for the clip's own) saves it into `<dataset>/boundaries.json`, and `{"clear": true}` removes
it. Names from the URL go through the data root's checks (`datasets.open_clip`). The next run of
the dataset recomputes only `labels` and what follows for that clip.
"""

from __future__ import annotations

from typing import Any

from embodiswap.flows.dashboard import datasets as dsv
from embodiswap.flows.dashboard.paths import DataRoot
from embodiswap.storage import boundaries as B


def boundary_detail(root: DataRoot, name: str, clip_id: str) -> dict[str, Any]:
    """The clip's boundary (or None), its frame count and its own hand."""
    clip = dsv.open_clip(root, name, clip_id)
    b = B.clip_boundary(clip.dataset.path, clip_id)
    return {"dataset": name, "clip": clip_id, "boundary": b.model_dump(mode="json") if b else None,
            "num_frames": int(clip.attrs.get("num_frames") or 0), "hand": clip.attrs.get("hand")}


def save_boundary(root: DataRoot, name: str, clip_id: str, body: dict[str, Any]) -> dict[str, Any]:
    """Save (or with `clear`, remove) the clip's boundary from a JSON body.

    Raises:
        BoundaryError: a start or end that is not an integer frame of the clip, a bad hand.
    """
    clip = dsv.open_clip(root, name, clip_id)
    path = clip.dataset.path
    if body.get("clear"):
        B.update(path, {clip_id: None})
        return boundary_detail(root, name, clip_id)
    n = int(clip.attrs.get("num_frames") or 0)
    try:
        start, end = int(body["start"]), int(body["end"])
    except (KeyError, TypeError, ValueError):
        raise B.BoundaryError(f"clip {clip_id}: give start and end as frame numbers 0..{max(n - 1, 0)}") from None
    hand = body.get("hand") or None
    if hand not in (None, "left", "right"):
        raise B.BoundaryError(f"clip {clip_id}: hand {hand!r} is not left or right")
    if start < 0 or end < start:
        raise B.BoundaryError(f"clip {clip_id}: frames {start}..{end} are not a span (0 <= start <= end)")
    old = B.clip_boundary(path, clip_id)
    keep = {"sub_actions": [s for s in old.sub_actions if start <= s.start and s.end <= end]} if old else {}
    new = B.ClipBoundary(start=start, end=end, hand=hand, origin="manual", note=str(body.get("note") or "")[:500], **keep)
    B.update(path, {clip_id: new}, num_frames={clip_id: n})
    return boundary_detail(root, name, clip_id)
