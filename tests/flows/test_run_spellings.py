"""`--frames N` is a count, `--frame-range START:STOP[:STEP]` a video range, `--source existing` the
clips already in a dataset; the old spellings are refused with a message naming the new one, and a
request recorded with them (a dataset's `request` attribute) is read in today's spelling."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from embodiswap.flows.cli import main
from embodiswap.flows.requests import RunRequest, video_clips


@pytest.mark.parametrize("argv,named", [
    (["--source", "dataset"], "--source existing"),
    (["--frames", "0:30"], "--frame-range 0:30"),
])
def test_old_spellings_are_refused_on_the_command_line(tmp_path, capsys, argv, named):
    with pytest.raises(SystemExit) as e:
        main(["run", "--out", str(tmp_path / "d.zarr"), *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert not (tmp_path / "d.zarr").exists()


def test_old_spellings_are_refused_by_the_model_and_upgraded_from_a_record():
    for data, named in (({"source": "dataset"}, "--source existing"), ({"frames": "10:40"}, "--frame-range 10:40")):
        with pytest.raises(ValidationError, match=named):
            RunRequest(out="d.zarr", **data)
    old = {"out": "d.zarr", "source": "dataset", "frames": None}
    assert RunRequest.model_validate(RunRequest.upgraded(old)).source == "existing"
    video = RunRequest.model_validate(RunRequest.upgraded({"out": "d.zarr", "source": "video", "video": "v.mp4", "frames": "0:30"}))
    assert video.frame_range == "0:30" and video.frames is None
    # a count recorded as text (as `frames` was typed before) is still a count
    assert RunRequest.model_validate(RunRequest.upgraded({"out": "d.zarr", "frames": "36"})).frames == 36


def test_frames_is_a_count_and_the_range_is_for_video_only():
    with pytest.raises(ValidationError, match="--frame-range is for --source video; synthetic clips take --frames N"):
        RunRequest(out="d.zarr", frame_range="0:10")
    with pytest.raises(ValidationError, match="not both"):
        RunRequest(out="d.zarr", source="video", video="v.mp4", frames=10, frame_range="0:10")
    with pytest.raises(ValidationError, match="at least 1 frame"):
        RunRequest(out="d.zarr", frames=0)


@pytest.mark.parametrize("options,spec,n", [({"frames": 6}, "0:6", 6), ({"frame_range": "2:8:2"}, "2:8:2", 3)])
def test_a_video_clip_keeps_its_frames_spec(shared_data, options, spec, n):
    """The source spec (part of the clip's content hash) holds the frames as START:STOP text, as before."""
    video = shared_data / "video" / "hawor_kitchen_plate.mp4"
    if not video.is_file():
        pytest.skip(f"{video} is not here")
    (entry,) = video_clips(RunRequest(out="d.zarr", source="video", video=str(video), fov_deg=70.0, **options))
    assert entry["source"]["frames"] == spec and entry["attrs"]["num_frames"] == n


def test_input_paths_are_recorded_absolute(tmp_path, monkeypatch):
    """So a later run with only --out replays the request from any folder."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "arm.urdf").write_text("<robot name='x'/>")
    req = RunRequest(out="d.zarr", source="video", video="clips/v.mp4", intrinsics="k.json", robot="arm.urdf")
    assert req.video == str(tmp_path / "clips" / "v.mp4") and req.intrinsics == str(tmp_path / "k.json")
    assert req.robot == str(tmp_path / "arm.urdf")
    assert RunRequest(out="d.zarr", robot="panda").robot == "panda"  # a built-in name stays a name
    assert RunRequest(out="d.zarr", robot="missing.urdf").robot == "missing.urdf"  # its check names the problem


def test_a_large_video_without_size_gets_a_note(shared_data, tmp_path, capsys):
    from embodiswap.flows.commands.run import prepare

    video = shared_data / "video" / "hawor_kitchen_plate.mp4"  # 1920x1080
    intrinsics = shared_data / "camera" / "hd1080_intrinsics.json"
    prepare(RunRequest(out=str(tmp_path / "a.zarr"), source="video", video=str(video), intrinsics=str(intrinsics), frames=1))
    err = capsys.readouterr().err
    assert "1920x1080" in err and "--size 960x540" in err
    prepare(RunRequest(out=str(tmp_path / "b.zarr"), source="video", video=str(video), intrinsics=str(intrinsics), frames=1,
                       size="640x360"))
    assert "--size" not in capsys.readouterr().err
    assert not (tmp_path / "a.zarr").exists()  # prepare writes nothing
