"""bevloc.train.augment: the photometric jitter against a plain numpy reference, and its use in
the training samples (one jitter per ground window, one per aerial side, never on validation)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
torch = pytest.importorskip("torch")  # the torch-free install (no bevloc[train]) skips this module

from bevloc.errors import ConfigError
from bevloc.train.augment import AugmentConfig, Jitter, apply_jitter, draw_jitter

YIQ = np.array([[0.299, 0.587, 0.114], [0.595716, -0.274453, -0.321263], [0.211456, -0.522591, 0.311135]])


def _reference(img: np.ndarray, j: Jitter) -> np.ndarray:
    """One (H, W, 3) float image, step by step: brightness, hue and saturation in YIQ, contrast."""
    yiq = (img * j.brightness) @ YIQ.T
    i, q = yiq[..., 1].copy(), yiq[..., 2].copy()
    c, s = math.cos(j.hue), math.sin(j.hue)
    yiq[..., 1] = j.saturation * (c * i - s * q)
    yiq[..., 2] = j.saturation * (s * i + c * q)
    rgb = yiq @ np.linalg.inv(YIQ).T
    grey = float((rgb @ YIQ[0]).mean())
    return np.clip(grey + j.contrast * (rgb - grey), 0.0, 1.0)


def test_jitter_matches_the_numpy_reference_in_both_layouts():
    j = Jitter(1.15, 0.85, 0.7, 0.3)
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (3, 10, 12, 3)).astype(np.float32)
    ref = np.stack([_reference(a.astype(np.float64), j) for a in x])
    last = apply_jitter(torch.from_numpy(x), j, channels_last=True).numpy()
    first = apply_jitter(torch.from_numpy(x.transpose(0, 3, 1, 2).copy()), j, channels_last=False).numpy().transpose(0, 2, 3, 1)
    np.testing.assert_allclose(last, ref, atol=1e-5)
    np.testing.assert_allclose(first, ref, atol=1e-5)


def test_uint8_in_uint8_out_and_identity():
    u = torch.randint(0, 256, (2, 6, 6, 3), dtype=torch.uint8)
    assert apply_jitter(u, Jitter(), channels_last=True) is u
    out = apply_jitter(u, Jitter(brightness=1.2), channels_last=True)
    assert out.dtype == torch.uint8 and out.shape == u.shape
    np.testing.assert_allclose(out.numpy(), np.clip(np.round(u.numpy() * 1.2), 0, 255), atol=1)
    grey = torch.full((1, 4, 4, 3), 100, dtype=torch.uint8)  # no colour: hue and saturation change nothing
    assert torch.equal(apply_jitter(grey, Jitter(saturation=0.5, hue=1.0), channels_last=True), grey)


def test_draw_is_within_the_ranges_and_off_by_default():
    rng = np.random.default_rng(1)
    assert draw_jitter(AugmentConfig(), rng) == Jitter() and not AugmentConfig().enabled
    cfg = AugmentConfig(brightness=0.2, contrast=0.1, saturation=0.3, hue_deg=10.0)
    for _ in range(50):
        j = draw_jitter(cfg, rng)
        assert 0.8 <= j.brightness <= 1.2 and 0.9 <= j.contrast <= 1.1 and 0.7 <= j.saturation <= 1.3
        assert abs(j.hue) <= math.radians(10.0)
    with pytest.raises(ConfigError, match="brightness"):
        AugmentConfig(brightness=1.5)
    with pytest.raises(ConfigError, match="hue_deg"):
        AugmentConfig(hue_deg=-1.0)
