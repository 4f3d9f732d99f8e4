"""`embodiswap run`: create or continue a robot-composited dataset; running it again resumes."""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import sys
from pathlib import Path

from embodiswap.flows.cli_models import add_model_arguments, validation_message
from embodiswap.flows.requests import RunRequest


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_arguments(parser, RunRequest)
    parser.add_argument("--strict", action="store_true", help="exit non-zero if any clip failed")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--verbose", action="store_true", help="show Prefect's own logs")
    parser.add_argument("--contact-sheet", metavar="PNG", help="also write a contact sheet of source frames above composites (and of the frames where the quality step found a hand left, boxed)")
    parser.add_argument("--repair", action="store_true",
                        help="verify every array (chunks present, checksums, images decode) and recompute exactly the steps "
                             "whose outputs are damaged; with only --out, replays the request the dataset was made with")
    parser.add_argument("--wait-lock", type=float, default=0.0, metavar="SECONDS",
                        help="another run holds the dataset: wait up to this long for it (default: refuse at once)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a pipeline setting by its dotted name, e.g. render.feather_px=2 (value as JSON)")


def parse_overrides(items: list[str]) -> dict:
    """['labels.noise_seed=3'] -> {'labels': {'noise_seed': 3}} (values parsed as JSON when they can be)."""
    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r} is not KEY=VALUE")
        try:
            v = json.loads(value)
        except json.JSONDecodeError:
            v = value
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = v
    return out


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


MAX_CLIP_RAW_BYTES = 64 * 2**30
"""The steps stream a clip in chunks of frames (`pipeline.chunk_frames`), so memory no longer
bounds its length; more than 64 GiB of raw RGB (about 10,000 frames at 1080p) is refused as a
likely mistake in --frames or --size (the dataset would take hours and tens of GB of disk)."""
LARGE_FRAME_PX = 1280
"""A video wider or taller than this, with no --size, gets a note: the run will be slow."""


class RunInputError(ValueError):
    """A run's input is wrong; found before any clip or attribute was written."""


def check_out(out: Path) -> None:
    """`--out` must be a new path in a writable folder, or an existing, writable dataset.

    Raises:
        RunInputError: a file, a folder that is not a dataset, an unwritable place (the
            message names the path and the fix). Nothing is written except missing parents.
    """
    from embodiswap.storage.dataset import Dataset, DatasetError

    if out.exists() and not out.is_dir():
        raise RunInputError(f"--out {out} is a file, not a dataset folder: give a new path ending in .zarr")
    from embodiswap.storage.dataset import LOCK_FILE

    unborn = out.is_dir() and all(p.name == LOCK_FILE or p.name.endswith(".partial") for p in out.iterdir())
    if out.exists() and not unborn:  # (a first run killed before it wrote anything leaves only its lock)
        try:
            Dataset.open(out, "r")
        except DatasetError as exc:
            raise RunInputError(f"--out {out}: {exc}") from None
    folder = out if out.exists() else out.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".embodiswap-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise RunInputError(f"--out {out}: cannot write in {folder} ({exc.strerror or exc}): "
                            "choose a folder you can write to, or fix its permissions") from None


def _check_finite(value, where: str = "") -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise RunInputError(f"setting {where or 'value'} = {value} is not a finite number: give a finite value")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_finite(v, f"{where}[{i}]")


def robot_problem(name_or_urdf: str) -> str | None:
    """Load the robot (URDF, meshes, joints, tool link) into this process's cache; what is wrong
    with it (the message for ``--robot``), or None."""
    from embodiswap.tasks.robot_io import robot_for

    try:
        robot_for(name_or_urdf)
    except Exception as exc:  # URDFError names the file and the fix; others come from the URDF's parser
        return (f"--robot {name_or_urdf}: {exc}" if str(name_or_urdf) in str(exc)
                else f"--robot {name_or_urdf}: {type(exc).__name__}: {exc}")
    return None


WORKER_CHECK_TIMEOUT_S = 60.0
"""How long `check_robot` waits for a Dask worker to answer before checking the robot here."""
SCHEDULER_CONNECT_TIMEOUT_S = 20.0
"""How long `check_robot` tries to reach the Dask scheduler before refusing the run."""


def check_robot(name_or_urdf: str, dask_address: str | None = None, *, settings=None) -> None:
    """Load the robot once, so a bad one is refused before any clip is touched; with `settings`
    (`PipelineSettings`) check its backends in the same place (`backend_problems`).

    Without ``dask_address`` it is loaded here, and the per-process cache keeps it for the
    threads runner. With a Dask scheduler's address it is loaded on a worker instead, where the
    steps will use it (a worker started with the preload has it already, so the check is free and
    this process never imports the robot stack), and the backends' weights are looked for there
    too, in the same call; if no worker answers within `WORKER_CHECK_TIMEOUT_S`, both are checked here.

    Raises:
        RunInputError: the robot cannot be loaded (the message names it and the fix), a backend
            could not be built (the backend, the problem and the option that fixes it), or the
            scheduler cannot be reached.
    """
    data = None if settings is None else settings.model_dump(mode="json")
    problem = (_problem_on_cluster(dask_address, run_problem, name_or_urdf, data) if dask_address
               else run_problem(name_or_urdf, data))
    if problem:
        raise RunInputError(problem)


def run_problem(name_or_urdf: str, settings: dict | None = None) -> str | None:
    """The robot's problem (`robot_problem`), else that of the backends of `settings`
    (`PipelineSettings` as JSON; `backend_problems`), or None."""
    return robot_problem(name_or_urdf) or (backend_problems(settings) if settings is not None else None)


def backend_problems(settings: dict) -> str | None:
    """The first problem (`models.registry.backend_problem`) of the backends of run settings
    (`PipelineSettings` as JSON): a bad EMBODISWAP_CPU_WORKERS, an adapter's bad option value,
    missing package or weights, found without loading anything."""
    from embodiswap.models.registry import backend_problem
    from embodiswap.models.threads import default_workers
    from embodiswap.tasks.settings import BACKEND_STEPS

    try:
        default_workers()  # the CPU backends' threads, read from the environment when they are built
    except ValueError as exc:
        return f"{exc}: set it to 1 or more, or unset it for the default"
    for step in BACKEND_STEPS:
        choice = settings[step]
        problem = backend_problem(step, choice["name"], choice.get("options") or {})
        if problem:
            return problem
    return None


def _problem_on_cluster(address: str, check, *args) -> str | None:
    """``check(*args)`` (a problem or None) on a worker of the Dask scheduler at `address`; here when
    no worker answers within `WORKER_CHECK_TIMEOUT_S`."""
    from distributed import Client
    from distributed.utils import TimeoutError as DaskTimeout

    try:
        client = Client(address, timeout=SCHEDULER_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, DaskTimeout) as exc:
        raise RunInputError(f"--dask-address {address}: cannot reach the Dask scheduler ({type(exc).__name__}: {exc}): "
                            "start it (dask scheduler) or fix the address") from None
    try:
        future = client.submit(check, *args, pure=False)
        try:
            return future.result(timeout=WORKER_CHECK_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - no worker yet (they may join later), or it failed: check it here
            future.cancel()
            return check(*args)
    finally:
        client.close()


def prepare(req: RunRequest, overrides: dict | None = None):
    """Every check of a run, before anything is written: `--out`, settings (finite numbers,
    known keys), the robot and the backends (`check_robot`), the clips (video, frames, size, intrinsics).

    Returns:
        (PipelineSettings, clip entries).

    Raises:
        RunInputError (a ValueError): what is wrong and the fix.
    """
    from embodiswap.flows.requests import clip_entries
    from embodiswap.tasks.settings import PipelineSettings

    out = Path(req.out)
    check_out(out)
    if req.fov_deg is not None and not (math.isfinite(req.fov_deg) and 1.0 <= req.fov_deg <= 179.0):
        raise RunInputError(f"--fov-deg {req.fov_deg}: the horizontal field of view must be between 1 and 179 degrees")
    _check_finite(overrides or {}, "")
    settings = req.pipeline_settings()
    if overrides:
        try:
            settings = PipelineSettings.model_validate(_merge(settings.model_dump(), overrides))
        except ValueError as exc:
            raise RunInputError(f"--set: {validation_message(exc, 'settings')}".rstrip()
                                + "\n(setting names: embodiswap run --help, README 'The pipeline')") from None
    _check_finite(settings.model_dump(mode="python"), "")
    check_robot(settings.robot, req.dask_address if req.runner == "dask" else None, settings=settings)
    entries = clip_entries(req)
    large = [e for e in entries if e.get("attrs") and max(e["attrs"]["size"]) > LARGE_FRAME_PX]
    if large and req.size is None and req.source in ("video", "epic", "manifest"):
        W, H = large[0]["attrs"]["size"]
        w, h = round(W * 960 / max(W, H) / 2) * 2, round(H * 960 / max(W, H) / 2) * 2
        more = f" (and {len(large) - 1} more clips over {LARGE_FRAME_PX} px)" if len(large) > 1 else ""
        print(f"embodiswap run: clip {large[0]['clip_id']}{more} is processed at its own {W}x{H} ({W * H / (w * h):.0f}x the "
              f"pixels of {w}x{h}): the steps that work on every pixel (inpaint, render, blend, storage) take longer in "
              f"proportion. --size {w}x{h} is enough for the CPU backends (the hand detector looks at 960 px at most)",
              file=sys.stderr)
    for e in entries:
        a = e.get("attrs")
        if a:
            raw = int(a["num_frames"]) * int(a["size"][0]) * int(a["size"][1]) * 3
            if raw > MAX_CLIP_RAW_BYTES:
                raise RunInputError(f"clip {e['clip_id']}: {a['num_frames']} frames of {a['size'][0]}x{a['size'][1]} "
                                    f"are {raw / 2**30:.1f} GiB raw (the limit is {MAX_CLIP_RAW_BYTES / 2**30:.0f} GiB): "
                                    "choose fewer frames (--frames) or a smaller --size")
    return settings, entries


def execute(req: RunRequest, overrides: dict | None = None, *, verbose: bool = False, lock_wait_s: float = 0.0,
            repair: bool = False) -> dict:
    """Check the request (`prepare`), take the dataset's lock, (``repair``: clear the markers of
    the steps whose arrays are damaged), run the dataset flow, return its summary."""
    settings, entries = prepare(req, overrides)
    from embodiswap.flows.prefect_env import quiet_prefect, shared_api_for_workers, task_runner

    out = Path(req.out)
    quiet_prefect(out.parent / f"{out.name.removesuffix('.zarr')}.logs" / "prefect.log", verbose)
    from embodiswap.flows.pipeline import dataset_flow
    from embodiswap.storage.dataset import dataset_lock

    flow = dataset_flow.with_options(task_runner=task_runner(req.runner, req.workers, req.dask_address))
    try:
        with dataset_lock(out, wait_s=lock_wait_s), shared_api_for_workers(req.runner):
            repaired = repair_damaged(out, entries) if repair else None
            if req.source not in ("dataset", "existing"):
                from embodiswap.storage.dataset import Dataset

                # kept so that `--repair` (and the dashboard's resume) can replay the request
                Dataset.create(out, attrs={"request": req.model_dump(mode="json")})
            summary = flow(dataset=str(out), clips=entries, settings=settings.model_dump(mode="json"), only_failed=req.only_failed,
                           clip_tasks=req.runner == "dask")  # a Dask task per clip: its round trip costs more than a small step
    finally:
        from embodiswap.tasks.robot_io import join_warm_ups

        join_warm_ups()  # the steps' kinematics warm-up (`tasks.robot_io.warm_once`), if one started here
    if repaired is not None:
        summary["repaired"] = repaired
    return summary


def repair_damaged(out: Path, entries: list[dict], *, say=None) -> dict[str, list[str]]:
    """Find every damaged array (`Dataset.verify`: missing chunks, failed checksums, undecodable
    images) and clear the marker of exactly the step that writes it, so the run recomputes that
    step alone (its key is unchanged, so what depends on it stays done).

    Returns:
        clip id -> the steps to recompute.
    """
    from embodiswap.storage.dataset import DamagedArrayError, Dataset
    from embodiswap.tasks.base import writer_step

    say = say or (lambda m: print(m, file=sys.stderr))
    if not (out / "zarr.json").is_file():
        return {}
    ds = Dataset.open(out)
    kinds = {e["clip_id"]: (e.get("source") or {}).get("kind") for e in entries}
    plan: dict[str, list[str]] = {}
    for cid, problems in ds.verify().items():
        steps = set()
        for p in problems:
            if not isinstance(p, DamagedArrayError):
                say(f"repair: clip {cid}: {p} (not repairable by a rerun)")
                continue
            step = writer_step(p.array)
            if step == "ingest" and kinds.get(cid) in (None, "dataset", "existing"):
                say(f"repair: clip {cid}: {p.array} comes from the clip's source, which this run does not have: "
                    "rerun with the clip's original --source arguments and --repair")
                continue
            steps.add(step)
        for step in sorted(steps):
            ds.clip(cid).clear_step(step)
        if steps:
            plan[cid] = sorted(steps)
            say(f"repair: clip {cid}: recomputing {', '.join(sorted(steps))} "
                f"({', '.join(sorted({p.array for p in problems if isinstance(p, DamagedArrayError)}))} damaged)")
    if not plan:
        say(f"repair: no damaged array in {out}")
    return plan


REPLAYABLE = {"out", "runner", "workers", "dask_address"}
"""Options that may come with a bare `--repair`; anything else means the user gave the request."""

NOT_INHERITED = {"out", "runner", "workers", "dask_address", "only_failed"}
"""Request fields about this execution, not about the dataset: never taken from the recorded request."""


def recorded_step_settings(out: str) -> dict:
    """The step settings of the dataset's last run (its ``pipeline`` attribute: what its `--set`
    made them) without the robot and the backends, which come from the request; {} when there is
    none or it no longer validates (settings renamed since)."""
    from embodiswap.storage.dataset import Dataset, DatasetError
    from embodiswap.tasks.settings import BACKEND_STEPS, PipelineSettings

    try:
        recorded = Dataset.open(out, "r").attrs.get("pipeline")
        if not isinstance(recorded, dict):
            return {}
        PipelineSettings.model_validate(recorded)
    except (DatasetError, ValueError):
        return {}
    return {k: v for k, v in recorded.items() if k != "robot" and k not in BACKEND_STEPS}


def inherited_request(given: dict) -> tuple[dict, list[str]]:
    """The request of a run on a dataset that exists: the options not given come from the request it
    was made with (its ``request`` attribute), not from the defaults, so running again with only
    --out (or with a new --set) continues the same dataset (its clips, robot and backends) instead
    of adding default synthetic clips or recomputing with the default robot.

    - no --source given: the whole recorded request, the given options on top;
    - --source existing, or the recorded source again: its robot and backends where not given;
    - another source (new clips of another kind): its robot where not given.

    Returns:
        (the request's fields, the names taken from the recorded request).
    """
    stored = stored_request(given["out"], {})
    if not stored:
        return given, []
    same_kind = given.get("source") in (None, "existing", stored.get("source"))
    if "source" not in given:
        keys = [k for k in stored if k not in NOT_INHERITED]
    else:
        keys = ["robot", "backend"] if same_kind else ["robot"]
    taken = [k for k in keys if k not in given and k in RunRequest.model_fields]
    fields = {**given, **{k: stored[k] for k in taken}}
    if "backend" in keys:
        # the backends the clips were made with (the recorded source's defaults and its --backend:
        # an `existing` run's own defaults are the synthetic ground truth), the given ones on top
        try:
            made_with = RunRequest.model_validate({k: v for k, v in stored.items() if k not in NOT_INHERITED} | {"out": given["out"]})
            fields["backend"] = [f"{k}={v}" for k, v in made_with.backend_choices().items()] + list(given.get("backend", []))
        except ValueError:
            pass
        if "backend" not in taken:
            taken.append("backend")
    return fields, taken


def stored_request(out: str, given: dict) -> dict | None:
    """The request a dataset was made with (its ``request`` attribute), with ``given`` on top, or None."""
    from embodiswap.storage.dataset import Dataset, DatasetError

    try:
        stored = Dataset.open(out, "r").attrs.get("request")
    except DatasetError:
        return None
    return {**RunRequest.upgraded(stored), **given} if isinstance(stored, dict) else None


def yield_note(clip: dict) -> str:
    """Why a done clip has few robot frames or no label, where the numbers tell (else "")."""
    hands, ik, labels = clip.get("hand_detection_rate"), clip.get("ik_valid_fraction"), clip.get("labels_valid_fraction")
    if clip.get("state") == "done" and hands == 0:
        return ("no hand found in any frame: nothing for the robot to replace (a hand only partly in view, or "
                "too small for the detector: a larger --size helps a small one)")
    if clip.get("state") != "done" or not hands or ik is None:
        return ""
    n = clip.get("num_frames")

    def lost_most(count: int) -> bool:  # the robot in few hand frames, and `count` of them most of those missing
        return bool(count and n and ik < 0.5 * hands and count >= 0.5 * (hands * n - ik * n))

    misfits = clip.get("misfit_frames") or 0
    if lost_most(misfits):
        return (f"{misfits} of the {round(hands * n)} frames with a hand got no pose: the detected hand's size disagrees "
                "with its depth in the depth map by more than retarget.max_depth_ratio (a misfit; "
                "--set retarget.max_depth_ratio=1 keeps them)")
    flipped = clip.get("palm_contradicted_frames") or 0
    if lost_most(flipped):
        return (f"{flipped} of the {round(hands * n)} frames with a hand got no pose: the depth map would turn the "
                "detected palm by more than retarget.max_palm_turn_deg (the detector's palm/back flip; "
                "--set retarget.max_palm_turn_deg=180 keeps them)")
    if ik < 0.5 * hands:
        margin = clip.get("reach_margin_m")
        if margin is not None and margin > 0:  # every target inside the modelled reach: not the arm's length
            return (f"the robot reaches {ik / hands:.0%} of the frames with a hand: the others lie within its reach "
                    "(the shell around its shoulder the placement models) but IK does not reach their poses: an arm "
                    "with fewer than 6 joints, or tight joint limits, cannot take every position and orientation "
                    "there (ik/error has each frame's error; `embodiswap robots check` lists the arm's joints)")
        return (f"the robot reaches {ik / hands:.0%} of the frames with a hand: the rest are out of its reach "
                "(ik/reason says why per frame; an arm with a longer reach gets more)")
    k, n = clip.get("labels_lookahead_frames"), clip.get("num_frames")
    if labels == 0 and k and n and n <= k:
        action = clip.get("action") or "ACTION"
        frames = f"{n} frame is" if n == 1 else f"{n} frames are"
        return (f"no label: the clip's {frames} not more than its look-ahead ({k} frame{'' if k == 1 else 's'}); a longer "
                f"clip, or --set labels.lookahead_s.{action}=SECONDS")
    return ""


def not_wearer_note(frames: int) -> str:
    """What the segment step decided about an other-hand track that is not the wearer's arm."""
    return (f"the other hand's track in {frames} frames is not joined to the image border, so it was taken for an "
            "object the detector saw as a hand and not removed (third-person video: --set "
            "segment.options.wearer_at_border=false removes it)")


def at_camera_note(frames: list[int]) -> str:
    """What the blend step refused: posed frames whose robot comes too near the camera."""
    shown = ", ".join(map(str, frames[:6])) + (f" and {len(frames) - 6} more" if len(frames) > 6 else "")
    return (f"the robot comes nearer the camera than render.min_camera_distance_m in {len(frames)} posed "
            f"frame{'' if len(frames) == 1 else 's'} ({shown}): inside the wearer's head, a link filling the view; "
            "no valid composite and no label there (the base is fixed in the world while the head moves)")


def print_summary(summary: dict) -> None:
    """Two small tables: steps (how many clips are done, failed, pending, and their time) and clips."""
    from rich.console import Console
    from rich.table import Table

    import sys

    console = Console(width=None if sys.stdout.isatty() else 130)
    steps = Table(title="steps", title_justify="left")
    for col in ("step", "done", "failed", "pending", "seconds"):
        steps.add_column(col, justify="left" if col == "step" else "right")
    for step, counts in summary["per_step"].items():
        secs = sum(c["steps"][step]["seconds"] for c in summary["clips"].values())
        steps.add_row(step, str(counts["done"]), f"[red]{counts['failed']}[/]" if counts["failed"] else "0",
                      str(counts["pending"]), f"{secs:.1f}")
    clips = Table(title="clips", title_justify="left")
    for col in ("clip", "action", "state", "hands found", "robot drawn", "labelled", "why"):
        clips.add_column(col)
    for cid, c in summary["clips"].items():
        rates = ["" if c.get(k) is None else f"{c[k]:.0%}" for k in ("hand_detection_rate", "ik_valid_fraction", "labels_valid_fraction")]
        why = f"{c['failed_step']}: {c['reason']}" if c["state"] == "failed" else yield_note(c)
        color = {"done": "green", "failed": "red"}.get(c["state"], "yellow")
        clips.add_row(cid, c["action"] or "", f"[{color}]{c['state']}[/]", *rates, why)
    console.print(steps)
    console.print(clips)
    for cid, c in summary["clips"].items():
        if c.get("not_wearer_frames"):
            console.print(f"{cid}: {not_wearer_note(c['not_wearer_frames'])}")
        if c.get("robot_at_camera_frames"):
            console.print(f"{cid}: {at_camera_note(c['robot_at_camera_frames'])}")
    st = summary["clip_states"]
    console.print(f"{summary['dataset']}: clips {st['done']} done, {st['failed']} failed, {st['partial']} partial; "
                  f"steps {summary['steps_ran']} ran, {summary['steps_cached']} from the cache; {summary.get('seconds', 0):.1f} s")
    quality = [(cid, c["quality"]) for cid, c in summary["clips"].items() if c.get("quality")]
    if quality:
        q = Table(title="quality: errors against the ground truth (where a clip has it), robot over actor", title_justify="left")
        cols = [("gripper_pos_err_mm", "gripper mm", ".3g"), ("gripper_rot_err_deg", "gripper deg", ".3g"),
                ("robot_mask_iou", "robot IoU", ".3g"), ("inpaint_psnr_db", "inpaint PSNR dB", ".3g"),
                ("label_trans_err_mm", "label mm", ".3g"), ("label_rot_err_deg", "label deg", ".3g"),
                ("camera_rot_err_deg", "camera deg", ".3g"), ("robot_actor_coverage", "robot/actor cover", ".3g"),
                ("robot_actor_area_ratio", "robot/actor area", ".3g"), ("hands_left_share", "hands left", ".0%")]
        q.add_column("clip")
        for _, name, _ in cols:
            q.add_column(name, justify="right")
        for cid, v in quality:
            q.add_row(cid, *("-" if v.get(k) is None else format(v[k], fmt) for k, _, fmt in cols))
        console.print(q)


def run(args: argparse.Namespace) -> int:
    try:
        given = {k: v for k, v in vars(args).items() if k in RunRequest.model_fields}
        replay = stored_request(given["out"], given) if args.repair and set(given) <= REPLAYABLE else None
        if args.repair and set(given) <= REPLAYABLE:
            replay = replay or {**given, "source": "existing"}
            print(f"embodiswap run --repair: replaying the request {args.out} was made with "
                  f"(source {replay.get('source')})", file=sys.stderr)
        if replay:
            req = RunRequest.model_validate(replay)
        else:
            fields, taken = inherited_request(given)
            req = RunRequest.model_validate(fields)
            if taken:
                shown = ", ".join([f"{k} {getattr(req, k)}" for k in ("source", "video", "robot") if k in taken
                                   and getattr(req, k) not in (None, [])] + (["its backends"] if "backend" in taken else []))
                print(f"embodiswap run: continuing {args.out} with the request it was made with"
                      f"{' (' + shown + ')' if shown else ''}; the options given replace its own", file=sys.stderr)
        overrides = parse_overrides(args.set)
        if not replay and "backend" in taken:  # continuing the same clips: their step settings too
            overrides = _merge(recorded_step_settings(args.out), overrides)
    except Exception as exc:  # the field and the problem, in our words
        print(f"embodiswap run: {validation_message(exc)}", file=sys.stderr)
        return 2
    from embodiswap.storage.dataset import DatasetError, DatasetLocked

    try:
        summary = execute(req, overrides, verbose=args.verbose, lock_wait_s=args.wait_lock, repair=args.repair)
    except (ValueError, DatasetLocked) as exc:  # bad input found before any clip ran (a SourceError too): nothing was written
        if args.verbose:
            raise
        print(f"embodiswap run: {exc}", file=sys.stderr)
        return 2
    except (DatasetError, OSError) as exc:  # the store itself (damaged, disk full, permissions) during the run
        if args.verbose:
            raise
        fix = ("free space, then run the same command again: finished steps are kept"
               if getattr(exc, "errno", None) in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
               else "fix it, then run the same command again: finished steps are kept (--verbose shows the traceback)")
        print(f"embodiswap run: {exc}\n  {fix}", file=sys.stderr)
        return 1
    if args.contact_sheet:
        from embodiswap.flows.report import contact_sheet

        note = "synthetic clips" if req.source == "synthetic" else ""
        summary["contact_sheet"] = str(contact_sheet(req.out, args.contact_sheet, note=note))
    from embodiswap.tasks.inspect import recording_path

    summary["recordings"] = str(recording_path(req.out, "x").parent)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print_summary(summary)
        if args.contact_sheet:
            print(f"contact sheet: {summary['contact_sheet']}")
        print(f"Rerun recordings: {summary['recordings']}/<clip>.rrd  (open one with: embodiswap inspect {req.out} --clip ID [--serve])")
    errors = summary.get("errors") or []
    for e in errors:  # failures the clips could not record (disk full, a worker lost): the run says them
        print(f"embodiswap run: clip {e['clip']}: step {e['step']}: {e['error']}", file=sys.stderr)
    if errors:
        full = any(w in e["error"] for e in errors for w in ("No space left", "Errno 28", "File too large", "Errno 27",
                                                          "Disk quota"))
        print("  fix: " + ("free space on the dataset's file system, then run the same command again: finished steps are kept"
                           if full else "fix the cause, then run the same command again: finished steps are kept"), file=sys.stderr)
        return 1
    if args.strict and summary["clip_states"]["failed"]:
        return 1
    return 0
