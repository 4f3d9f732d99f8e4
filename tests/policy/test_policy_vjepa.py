"""The V-JEPA encoder and predictor: one frame in as the first tubelet, future tubelets as targets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodiswap.models.policy.vjepa import (
    VJEPAEncoder,
    VJEPAPredictor,
    frame_to_tubelet,
    sincos_3d,
    single_frame_indices,
    vjepa_config,
)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    c = vjepa_config("vjepa-tiny")
    enc, pred = VJEPAEncoder(c).eval(), VJEPAPredictor(c).eval()
    with torch.no_grad():  # non-zero mask tokens, as after pre-training
        for t in pred.mask_tokens:
            t.normal_()
    return c, enc, pred


def _predict_from_clip(c, enc, pred, clip):
    ctx, tgt = single_frame_indices(c)
    with torch.no_grad():
        return pred(enc(clip, ctx), ctx, tgt)


def test_output_does_not_depend_on_masked_out_frames(model):
    c, enc, pred = model
    g = torch.Generator().manual_seed(1)
    frame = torch.randn(2, 3, c.img_size, c.img_size, generator=g)
    clip_a = torch.randn(2, 3, c.num_frames, c.img_size, c.img_size, generator=g)
    clip_a[:, :, :2] = frame.unsqueeze(2)  # the first tubelet is the frame, repeated
    clip_b = clip_a.clone()
    clip_b[:, :, 2:] = torch.randn(clip_b[:, :, 2:].shape, generator=g) * 5  # other future frames
    out_a = _predict_from_clip(c, enc, pred, clip_a)
    out_b = _predict_from_clip(c, enc, pred, clip_b)
    ctx, tgt = single_frame_indices(c)
    assert out_a.shape == (2, len(tgt), c.embed_dim)
    assert torch.equal(out_a, out_b)
    # The 2-frame tubelet with the leading rows of the 16-frame table gives the same result.
    out_single = _predict_from_clip(c, enc, pred, frame_to_tubelet(frame))
    torch.testing.assert_close(out_single, out_a, rtol=1e-5, atol=1e-5)
    # ...and the frame itself does matter.
    clip_c = clip_a.clone()
    clip_c[:, :, :2] += 0.5
    assert not torch.allclose(_predict_from_clip(c, enc, pred, clip_c), out_a)


def test_keep_indices_drop_tokens_before_attention(model):
    c, enc, _ = model
    x = torch.randn(1, 3, 4, c.img_size, c.img_size)
    n = c.tokens_per_tubelet
    full = enc(x)  # tokens of both tubelets attend to each other
    first = enc(x, torch.arange(n))
    assert full.shape == (1, 2 * n, c.embed_dim) and first.shape == (1, n, c.embed_dim)
    # With attention across tubelets the first tubelet's features change; kept alone they do not
    # depend on the second tubelet at all.
    assert not torch.allclose(full[:, :n], first)
    y = x.clone()
    y[:, :, 2:] = 0
    torch.testing.assert_close(enc(y, torch.arange(n)), first)


def test_targets_are_the_future_tubelets(model):
    c = model[0]
    ctx, tgt = single_frame_indices(c)
    n = c.tokens_per_tubelet
    assert ctx.tolist() == list(range(n))
    assert tgt.tolist() == list(range(n, c.num_patches))
    assert len(single_frame_indices(c, 3)[1]) == 3 * n
    with pytest.raises(ValueError, match="num_future_tubelets"):
        single_frame_indices(c, c.grid_depth)
    released = vjepa_config("vjepa-l")
    ctx, tgt = single_frame_indices(released)
    assert (len(ctx), len(tgt)) == (196, 1372)


def test_inputs_that_would_resample_positions_are_refused(model):
    c, enc, _ = model
    with pytest.raises(ValueError, match="position table"):
        enc(torch.zeros(1, 3, 2, c.img_size + 16, c.img_size))
    with pytest.raises(ValueError, match="frame_to_tubelet"):
        enc(torch.zeros(1, 3, 1, c.img_size, c.img_size))
    with pytest.raises(ValueError, match="frame_to_tubelet"):
        enc(torch.zeros(1, 3, c.num_frames + 2, c.img_size, c.img_size))


def test_sincos_table_layout():
    table = sincos_3d(1024, 14, 8, uniform_power=True)
    assert table.shape == (1568, 1024)
    # Uniform power: 342 channels per axis, time first; its sine half is 0 and cosine half 1 at t=0.
    assert np.allclose(table[:196, :171], 0) and np.allclose(table[:196, 171:342], 1)
    # Rows are (time, row, column): row 196 is the second tubelet's top-left token.
    assert not np.allclose(table[196, :342], table[0, :342])
    assert np.allclose(table[196, 342:], table[0, 342:])
    assert np.allclose(table[1, :684], table[0, :684]) and not np.allclose(table[1, 684:], table[0, 684:])


def test_fan_in_init_lets_the_frame_reach_the_predictor_output():
    from embodiswap.models.policy.backbones import build_backbone

    frames = torch.rand(6, 3, 64, 64, generator=torch.Generator().manual_seed(0))

    def spread_ratio(init: str) -> float:
        torch.manual_seed(0)
        bb = build_backbone("vjepa-tiny", allow_random=True, random_init=init).eval()
        with torch.no_grad():
            t = bb(frames)  # (B, Nt, D)
        return (t.std(0).mean() / t.std(1).mean()).item()  # across frames / across tokens

    official, fan_in = spread_ratio("vjepa"), spread_ratio("fan-in")
    assert official < 0.02 < 0.1 < fan_in
    with pytest.raises(ValueError, match="random_init"):
        build_backbone("vjepa-tiny", allow_random=True, random_init="xavier")
