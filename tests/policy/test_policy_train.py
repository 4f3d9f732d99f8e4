"""The policy end to end at tiny size: input modes, what is frozen, the recipe, and that training learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodiswap.models.policy.policy import (
    Policy,
    TrainSettings,
    build_policy,
    cosine_lr,
    make_optimizer,
    predict,
    training_step,
)
from embodiswap.models.policy.probe import ACTION_INPUTS, ActionInputs, ProbeSettings, action_inputs, l1_loss
from embodiswap.models.policy.vjepa import vjepa_config

SMALL_PROBE = ProbeSettings(dim=64, num_heads=4, num_queries=2)
S = vjepa_config("vjepa-tiny").img_size


def batch(n: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    proprio = torch.eye(4).repeat(n, 1, 1)
    proprio[:, :3, 3] = torch.rand(n, 3, generator=g)
    return {
        "frames": torch.rand(n, 3, S, S, generator=g),
        "proprio": proprio,
        "location": torch.rand(n, 3, generator=g),
        "label": torch.rand(n, 9, generator=g),
    }


def test_paper_input_table():
    assert ACTION_INPUTS["open"].location.value == "placeholder" and ACTION_INPUTS["cut"].location.value == "placeholder"
    assert ACTION_INPUTS["close"].location.value == "placeholder"
    assert ACTION_INPUTS["pour"].location.value == "noisy"
    assert ACTION_INPUTS["place"].proprio.value == "placeholder" and ACTION_INPUTS["place"].location.value == "use"
    assert all(ACTION_INPUTS[a].proprio.value == "use" for a in ("open", "close", "pour", "cut"))
    with pytest.raises(KeyError, match="known: open"):
        action_inputs("stir")
    with pytest.raises(ValueError, match="noisy"):
        ActionInputs(proprio="noisy")


def test_location_in_the_gripper_frame():
    """location_frame="gripper" feeds inv(p_0) @ l_0 (in location_unit_m units): the same output
    as a camera-frame probe fed that point by hand, and it follows the gripper's pose even when
    the proprioception token itself is a placeholder."""
    from embodiswap.robots.geometry import make_T, rot_axis

    b = batch()
    for k in range(4):  # proper rotations, so inv(T) is R^T (l - t)
        b["proprio"][k] = torch.as_tensor(make_T(rot_axis(np.array([1.0, 2.0, k + 0.5]), 0.3 + k), [0.1 * k, -0.2, 0.5]),
                                          dtype=torch.float32)
    grip = ActionInputs(proprio="placeholder", location="use", location_frame="gripper", location_unit_m=0.1)
    cam = ActionInputs(proprio="placeholder", location="use")
    torch.manual_seed(0)
    p_grip = build_policy("vjepa-tiny", grip, allow_random=True, probe=SMALL_PROBE).eval()
    torch.manual_seed(0)
    p_cam = build_policy("vjepa-tiny", cam, allow_random=True, probe=SMALL_PROBE).eval()
    T = b["proprio"].double()
    by_hand = torch.einsum("bij,bj->bi", torch.linalg.inv(T), torch.cat([b["location"].double(), torch.ones(4, 1, dtype=torch.float64)], 1))
    with torch.no_grad():
        out = p_grip(b["frames"], b["proprio"], b["location"])
        ref = p_cam(b["frames"], b["proprio"], (by_hand[:, :3] / 0.1).float())
        moved = b["proprio"].clone()
        moved[:, :3, 3] += 0.05
        assert not torch.allclose(p_grip(b["frames"], moved, b["location"]), out), "the gripper pose must move the location token"
    torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="gripper frame"):
        p_grip(b["frames"], None, b["location"])


@pytest.mark.parametrize("action", ["open", "pour", "place"])
def test_input_modes(action):
    torch.manual_seed(0)
    policy = build_policy("vjepa-tiny", action_inputs(action), allow_random=True, probe=SMALL_PROBE)
    b = batch()
    out = predict(policy, b)
    assert out.shape == (4, 9)
    other = dict(b, proprio=b["proprio"].clone(), location=b["location"] + 0.5)
    other["proprio"][:, :3, 3] += 0.5
    inputs = action_inputs(action)
    if inputs.location.value == "noisy":
        # Fresh noise in training; the stored (already noisy) estimate as it is in evaluation.
        assert torch.equal(predict(policy, b), out)
        assert not torch.allclose(predict(policy, dict(b, location=b["location"] + 0.5)), out)
        policy.train(True)
        with torch.no_grad():
            a, c = policy(b["frames"], b["proprio"], b["location"]), policy(b["frames"], b["proprio"], b["location"])
        assert not torch.allclose(a, c), "noisy location must add noise in training"
        return
    moved = predict(policy, other)
    # A placeholder input is never read: moving both changes the output only through a "use" input.
    assert not torch.allclose(moved, out)
    only_placeholder = dict(b)
    if inputs.proprio.value == "placeholder":
        only_placeholder["proprio"] = other["proprio"]
        assert torch.equal(predict(policy, only_placeholder), out)
        assert torch.equal(predict(policy, dict(b, proprio=None)), out)
    if inputs.location.value == "placeholder":
        only_placeholder["location"] = other["location"]
        assert torch.equal(predict(policy, only_placeholder), out)
        assert torch.equal(predict(policy, dict(b, location=None)), out)


def test_missing_used_input_is_a_clear_error():
    policy = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE)
    with pytest.raises(ValueError, match="proprio"):
        predict(policy, dict(batch(), proprio=None))


@pytest.mark.parametrize("part", ["predictor+probe", "probe", "all"])
def test_what_learns_by_setting(part):
    """The encoder is frozen (and in eval mode) unless train="all" trains end to end; the predictor
    learns with predictor+probe and all; the probe always."""
    torch.manual_seed(0)
    policy = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE, train=part)
    enc0 = {k: v.clone() for k, v in policy.backbone.encoder.state_dict().items()}
    pred0 = {k: v.clone() for k, v in policy.backbone.predictor.state_dict().items()}
    probe0 = policy.probe.head.weight.clone()
    opt = make_optimizer(policy, TrainSettings())
    for i in range(2):
        training_step(policy, opt, batch(seed=i), lr=1e-3)
    enc_same = all(torch.equal(v, enc0[k]) for k, v in policy.backbone.encoder.state_dict().items())
    assert enc_same == (part != "all")
    pred_same = all(torch.equal(v, pred0[k]) for k, v in policy.backbone.predictor.state_dict().items())
    assert pred_same == (part == "probe")
    assert not torch.equal(policy.probe.head.weight, probe0)
    assert policy.backbone.encoder.training is (part == "all")
    policy.train(False)
    assert policy.backbone.encoder.training is False
    d = policy.describe()
    assert (d["trainable_parameters"] == d["parameters"]) == (part == "all")
    assert d["pretrained"] is False


def test_standardised_labels_start_from_no_motion_and_learn_small_translations():
    """label_norm="standardise": the probe predicts each number in units of its training spread.
    The untrained probe still starts near no motion, the stats travel with the weights (a file
    without them loads as the identity), and a few-millimetre translation that the plain L1
    barely sees is learned."""
    from embodiswap.models.policy.policy import policy_weights
    from embodiswap.models.policy.probe import scaled_l1, target_stats
    from embodiswap.robots.geometry import IDENTITY_6D

    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    n = 48
    proprio = torch.eye(4).repeat(n, 1, 1)
    proprio[:, :3, 3] = torch.rand(n, 3, generator=g) - 0.5
    label = torch.zeros(n, 9)
    label[:, 0] = 0.005 * proprio[:, 0, 3] / 0.5  # +-5 mm, set by the proprioception
    label[:, 3:9] = torch.tensor(IDENTITY_6D) + 0.05 * torch.randn(n, 6, generator=g)  # rotation noise
    frames = torch.rand(n, 3, S, S, generator=g)

    mean, scale = target_stats(label)
    assert scale[0] == pytest.approx(max(float(label[:, 0].std(unbiased=False)), 0.01))  # floored at 1 cm
    assert torch.all(scale >= 0.01)
    with pytest.raises(ValueError, match="positive scale"):
        build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE).probe.set_target_stats(mean, 0 * scale)

    def trained(norm: str) -> tuple[Policy, float]:
        torch.manual_seed(0)
        policy = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE, train="probe")
        if norm == "standardise":
            policy.probe.set_target_stats(mean, torch.tensor([0.002] * 3 + [0.05] * 6))
            after = predict(policy, {"frames": frames[:4], "proprio": proprio[:4]})
            assert torch.allclose(after[:, 3:], torch.tensor(IDENTITY_6D).expand(4, 6), atol=0.2)
            assert after[:, :3].abs().max() < 0.05
        opt = make_optimizer(policy, TrainSettings())
        for step in range(120):
            idx = torch.randint(0, n, (16,), generator=torch.Generator().manual_seed(step))
            training_step(policy, opt, {"frames": frames[idx], "proprio": proprio[idx], "label": label[idx]}, lr=1e-3)
        pred = predict(policy, {"frames": frames, "proprio": proprio})
        return policy, float((pred[:, 0] - label[:, 0]).abs().mean() / (label[:, 0] - label[:, 0].mean()).abs().mean())

    plain, plain_err = trained("none")
    std, std_err = trained("standardise")
    print(f"x error / train-mean error: plain L1 {plain_err:.2f}, standardised {std_err:.2f}")
    assert std_err < 0.6 and std_err < plain_err
    assert torch.equal(plain.probe.target_scale, torch.ones(9))  # the plain recipe is unchanged

    w = policy_weights(std)
    assert "probe.target_mean" in w and "probe.target_scale" in w
    again = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE, train="probe")
    again.load_state_dict(w, strict=False)
    b = {"frames": frames[:4], "proprio": proprio[:4]}
    assert torch.equal(predict(again, b), predict(std, b))
    old = {k: v for k, v in w.items() if not k.startswith("probe.target_")}  # a file from before the stats
    again.load_state_dict(old, strict=False)
    assert torch.equal(again.probe.target_scale, std.probe.target_scale)  # loading onto a model keeps its buffers...
    fresh = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE, train="probe")
    fresh.load_state_dict(old, strict=False)
    assert torch.equal(fresh.probe.target_scale, torch.ones(9))  # ...and a fresh one reads it as the identity
    assert float(scaled_l1(label, label, std.probe.target_scale)) == 0.0


def test_recipe_defaults_and_cosine():
    s = TrainSettings()
    assert (s.epochs, s.batch_size, s.lr, s.final_lr, s.weight_decay, s.train) == (40, 32, 1e-3, 1e-7, 0.01, "predictor+probe")
    assert cosine_lr(0, 100, s) == pytest.approx(1e-3)
    assert cosine_lr(99, 100, s) == pytest.approx(1e-7)
    assert cosine_lr(49, 99, s) == pytest.approx((1e-3 + 1e-7) / 2)
    lrs = [cosine_lr(i, 100, s) for i in range(100)]
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))


def test_vjepa_tiny_and_probe_learn_a_synthetic_regression(tmp_path, vjepa_layout):
    """Trained-like random weights (official layout, loaded by the real loader) + a learnable target.

    The frame's brightness sets the label's x translation; the mean label scores `baseline`.
    Training the predictor and the probe for 60 steps must beat that clearly, not only learn the mean.
    """
    ckpt = tmp_path / "vit_tiny16.pth.tar"
    vjepa_layout.write(ckpt, vjepa_config("vjepa-tiny"), seed=0, init="trained-like")
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    n = 48
    bright = torch.rand(n, generator=g)
    frames = (bright.view(n, 1, 1, 1) + 0.1 * torch.rand(n, 3, S, S, generator=g)).clamp(0, 1)
    proprio = torch.eye(4).repeat(n, 1, 1)
    proprio[:, :3, 3] = torch.rand(n, 3, generator=g) - 0.5
    label = torch.zeros(n, 9)
    label[:, 0] = 2 * bright - 1
    label[:, 1] = 2 * proprio[:, 0, 3]
    label[:, 3] = label[:, 7] = 1.0  # identity rotation
    policy = build_policy("vjepa-tiny", action_inputs("open"), weights=ckpt, probe=SMALL_PROBE)
    assert policy.describe()["pretrained"] is True
    settings = TrainSettings(batch_size=16)
    opt = make_optimizer(policy, settings)
    steps, losses = 60, []
    for step in range(steps):
        idx = torch.randint(0, n, (settings.batch_size,), generator=g)
        sample = {"frames": frames[idx], "proprio": proprio[idx], "label": label[idx]}
        losses.append(training_step(policy, opt, sample, lr=cosine_lr(step, steps, settings)))
    pred = predict(policy, {"frames": frames, "proprio": proprio})
    baseline = l1_loss(label.mean(0).expand(n, 9), label).item()
    final = l1_loss(pred, label).item()
    assert sum(losses[-5:]) < 0.5 * sum(losses[:5])
    print(f"loss first5 {sum(losses[:5]) / 5:.4f} last5 {sum(losses[-5:]) / 5:.4f}; final {final:.4f} vs train-mean {baseline:.4f}")
    assert final < 0.8 * baseline, (final, baseline)
    x_err = (pred[:, 0] - label[:, 0]).abs().mean().item()
    assert x_err < 0.5 * (label[:, 0] - label[:, 0].mean()).abs().mean().item()


def test_policy_is_an_nn_module_with_one_state_dict():
    policy = build_policy("vjepa-tiny", action_inputs("place"), allow_random=True, probe=SMALL_PROBE)
    names = list(policy.state_dict())
    assert len(names) == len(set(names))
    assert any(n.startswith("backbone.predictor.") for n in names) and any(n.startswith("probe.") for n in names)
    again = build_policy("vjepa-tiny", action_inputs("place"), allow_random=True, probe=SMALL_PROBE)
    again.load_state_dict(policy.state_dict())
    b = batch()
    assert torch.equal(predict(again, b), predict(policy, b))
    assert isinstance(again, Policy)


def test_spec_rebuilds_and_weights_round_trip(tmp_path, vjepa_layout):
    from embodiswap.models.policy.policy import PolicySpec, load_policy_weights, policy_weights

    spec = PolicySpec(backbone="vjepa-tiny", action="open", inputs=action_inputs("open"), probe=SMALL_PROBE)
    assert PolicySpec.model_validate_json(spec.model_dump_json()) == spec
    # Random backbone: the file holds everything.
    a = spec.build(allow_random=True)
    opt = make_optimizer(a, TrainSettings())
    training_step(a, opt, batch(), lr=1e-3)
    w = policy_weights(a)
    assert set(w) == set(a.state_dict())
    b = spec.build(allow_random=True)
    load_policy_weights(b, w)
    assert torch.equal(predict(a, batch(seed=3)), predict(b, batch(seed=3)))
    # Pretrained backbone: only what training changed (predictor and probe).
    ckpt = tmp_path / "tiny.pth.tar"
    vjepa_layout.write(ckpt, vjepa_config("vjepa-tiny"))
    c = spec.build(weights=ckpt)
    kept = policy_weights(c)
    assert kept and all(k.startswith(("probe.", "backbone.predictor.")) for k in kept)
    assert any(k.startswith("backbone.predictor.") for k in kept)
    probe_only = PolicySpec(backbone="vjepa-tiny", probe=SMALL_PROBE, train="probe").build(weights=ckpt)
    assert all(k.startswith("probe.") for k in policy_weights(probe_only))
    with pytest.raises(ValueError, match="do not fit"):
        load_policy_weights(c, {"probe.head.weight": torch.zeros(1, 1)})


def test_predict_loader_collects_everything():
    from torch.utils.data import DataLoader

    from embodiswap.models.policy.policy import predict_loader

    policy = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE)
    b = batch(5)
    items = [{k: v[i] for k, v in b.items()} | {"clip_id": f"c{i % 2}", "frame": i} for i in range(5)]
    out = predict_loader(policy, DataLoader(items, batch_size=2))
    assert out["pred"].shape == (5, 9) and out["label"].shape == (5, 9)
    assert out["clip_id"] == ["c0", "c1", "c0", "c1", "c0"] and out["frame"].tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(out["pred"], predict(policy, b).numpy(), atol=1e-5)


def test_weight_decay_skips_norms_biases_and_learned_tokens():
    policy = build_policy("vjepa-tiny", action_inputs("open"), allow_random=True, probe=SMALL_PROBE)
    opt = make_optimizer(policy, TrainSettings())
    decayed = {id(p) for p in opt.param_groups[0]["params"]}
    names = {n: id(p) in decayed for n, p in policy.named_parameters() if p.requires_grad}
    assert names["probe.token_proj.weight"] and names["backbone.predictor.predictor_blocks.0.attn.qkv.weight"]
    assert not names["probe.queries"] and not names["backbone.predictor.mask_tokens.0"]
    assert not names["probe.head.bias"] and not names["probe.norm.weight"] and not names["probe.proprio_placeholder"]
    assert opt.param_groups[0]["weight_decay"] == 0.01 and opt.param_groups[1]["weight_decay"] == 0.0
