"""Every paper-model adapter is registered, imports, and fails at once with what to get and where."""

from __future__ import annotations

import importlib.util

import pytest

from embodiswap.models.optional import MissingDependencyError
from embodiswap.models.registry import backend_class, load_backend
from embodiswap.models.weights import MissingWeightsError

# stage, name, what the message must name (the release and the setting)
ADAPTERS = [
    ("segment", "sam2", ["facebookresearch/sam2", "sam2.1_hiera_large.pt", "'checkpoint'"]),
    ("hands", "hawor", ["github.com/ThunderVVV/HaWoR", "MANO_RIGHT.pkl", "hawor.ckpt", "detector.pt", "'repo_dir'"]),
    ("depth", "unidepth", ["lpiccinelli-eth/UniDepth"]),
    ("depth", "depth-anything", ["Depth-Anything-V2-Metric", "'model_dir'"]),
    ("inpaint", "lama", ["big-lama.pt", "'checkpoint'"]),
    ("inpaint", "omnieraser", []),
]


@pytest.mark.parametrize("stage,name,named", ADAPTERS, ids=[a[1] for a in ADAPTERS])
def test_importable_and_fails_clearly_without_weights(stage, name, named):
    cls = backend_class(stage, name)
    assert cls.__doc__ and "Args:" in cls.__doc__
    with pytest.raises((MissingWeightsError, MissingDependencyError)) as e:
        load_backend(stage, name)  # no settings: nothing local to load
    msg = str(e.value)
    if name == "sam2" and importlib.util.find_spec("sam2") is None:  # the package is checked first
        assert "embodiswap[sam2]" in msg and "--no-deps" in msg
        return
    for word in named:
        assert word in msg, (word, msg)


@pytest.mark.parametrize("stage,name,named", ADAPTERS, ids=[a[1] for a in ADAPTERS])
def test_run_finds_the_same_problem_without_loading_anything(stage, name, named):
    """`embodiswap run` asks `backend_problem` before it writes anything: the constructor's first
    check, found without importing the adapter's heavy packages, with the option spelled for --set."""
    import sys

    from embodiswap.models.registry import backend_problem

    heavy = {"sam2", "transformers", "diffusers", "peft", "unidepth", "ultralytics"}
    loaded = heavy & set(sys.modules)
    msg = backend_problem(stage, name, {})
    assert msg is not None and msg.startswith(f"{stage} backend {name!r}: ") and f"--set {stage}.options." in msg
    assert heavy & set(sys.modules) == loaded  # nothing imported
    with pytest.raises((MissingWeightsError, MissingDependencyError)) as e:
        load_backend(stage, name)
    built = str(e.value)
    if isinstance(e.value, MissingDependencyError):  # the same package and install line
        assert built.split(" (")[0] in msg and built.split("Install it with: ")[-1] in msg
    else:
        assert built in msg


def test_present_checks_a_package_without_importing_it():
    from embodiswap.models.optional import present

    present("numpy", what="a test")
    with pytest.raises(MissingDependencyError, match="the Python package 'embodiswap_no_such_package'.*pip install"):
        present("embodiswap_no_such_package", what="a test")


def test_unidepth_without_its_package_names_the_repository(tmp_path):
    if importlib.util.find_spec("unidepth") is not None:
        pytest.skip("unidepth is installed here")
    with pytest.raises(MissingDependencyError) as e:
        load_backend("depth", "unidepth", model_dir=str(tmp_path))
    assert "github.com/lpiccinelli-eth/UniDepth" in str(e.value) and "pip install" in str(e.value)


def test_unidepth_message_names_the_weights(tmp_path, monkeypatch):
    # The weights are checked after the package: a stand-in `unidepth` package gets past that
    # check (nothing of it runs), so the error is the weights message itself.
    import sys
    import types

    monkeypatch.setitem(sys.modules, "unidepth", types.ModuleType("unidepth"))
    for model_dir, why in ((None, "none given"), (str(tmp_path / "unidepth-v2-vitl14"), "does not exist")):
        with pytest.raises(MissingWeightsError) as e:
            load_backend("depth", "unidepth", model_dir=model_dir)
        msg = str(e.value)
        assert why in msg and "'model_dir'" in msg, msg
        assert "huggingface.co/lpiccinelli/unidepth-v2-vitl14" in msg and "github.com/lpiccinelli-eth/UniDepth" in msg, msg


def test_hawor_checkout_without_weights_lists_each_missing_file(tmp_path):
    (tmp_path / "lib" / "models").mkdir(parents=True)
    (tmp_path / "lib" / "models" / "hawor.py").write_text("")
    with pytest.raises(MissingWeightsError) as e:
        load_backend("hands", "hawor", repo_dir=str(tmp_path), work_dir=str(tmp_path / "frames"))
    assert "hawor.ckpt" in str(e.value) and "download_models.sh" in str(e.value)
    ckpt = tmp_path / "weights" / "hawor" / "checkpoints" / "hawor.ckpt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"")
    (tmp_path / "weights" / "hawor" / "model_config.yaml").write_text("")
    (tmp_path / "weights" / "external").mkdir()
    (tmp_path / "weights" / "external" / "detector.pt").write_bytes(b"")
    with pytest.raises(MissingWeightsError) as e:
        load_backend("hands", "hawor", repo_dir=str(tmp_path), work_dir=str(tmp_path / "frames"))
    assert "MANO_RIGHT.pkl" in str(e.value) and "mano.is.tue.mpg.de" in str(e.value)


def test_hawor_box_interpolation_and_projection():
    import numpy as np

    from embodiswap.models.hands.hawor import interpolate_boxes, project

    boxes = np.zeros((5, 5))
    boxes[1] = (0, 0, 10, 10, 0.9)
    boxes[3] = (10, 0, 20, 10, 0.7)
    found = np.array([False, True, False, True, False])
    out, valid = interpolate_boxes(boxes, found)
    assert valid.tolist() == [False, True, True, True, False]
    np.testing.assert_allclose(out[2], (5, 0, 15, 10, 0.8))
    assert not out[0].any() and not out[4].any()
    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    np.testing.assert_allclose(project(np.array([[0.1, -0.05, 0.5]]), K), [[52, 14]])


def test_omnieraser_names_the_extra_or_the_three_files(tmp_path):
    if importlib.util.find_spec("diffusers") is None or importlib.util.find_spec("peft") is None:
        with pytest.raises(MissingDependencyError, match=r"embodiswap\[inpaint\]"):
            load_backend("inpaint", "omnieraser", base_dir=str(tmp_path))
        return
    with pytest.raises(MissingWeightsError, match="FLUX.1-dev"):
        load_backend("inpaint", "omnieraser")
    (tmp_path / "flux").mkdir()
    with pytest.raises(MissingWeightsError, match="theSure/Omnieraser"):
        load_backend("inpaint", "omnieraser", base_dir=str(tmp_path / "flux"))
    (tmp_path / "lora.safetensors").write_bytes(b"")
    with pytest.raises(MissingWeightsError, match="pipeline_flux_control_removal.py"):
        load_backend("inpaint", "omnieraser", base_dir=str(tmp_path / "flux"), lora=str(tmp_path / "lora.safetensors"))
