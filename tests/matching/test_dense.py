"""Dense mode: the differentiable score volume equals the Rust scan, the matcher's geometry finds
a known pose, checkpoints round-trip, a few training steps lower the NLL, and the localizer's
mode selection refuses mismatched models."""

import math
from argparse import Namespace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from bevloc.errors import CheckpointError, ConfigError  # noqa: E402
from bevloc.grid import GridSpec  # noqa: E402
from bevloc.maps.tiling import extract_chips  # noqa: E402
from bevloc.matching.dense import DenseConfig, DenseMatcher  # noqa: E402
from bevloc.matching.volume import DenseScanConfig, dense_scan  # noqa: E402
from bevloc.models.dense import DenseMatcherNet, DenseNetConfig, is_dense_checkpoint, load_dense, save_dense, score_volume  # noqa: E402
from bevloc.train.dense import DenseTrainConfig, train_dense  # noqa: E402
from bevloc.train.dense_data import DenseWindows  # noqa: E402

from test_classical import textured_map  # noqa: E402  (tests/matching is on sys.path, as tests/ is for geometry_cases)


def _brute_dot(t, a, x, m, min_overlap):
    """Yaw 0 by definition: sum_p a_p m_{p+o} <t_p, x_{p+o}> / sum_p a_p m_{p+o}."""
    s = t.shape[-1]
    u = x.shape[-1] - s + 1
    out = np.full((u, u), -np.inf)
    for i in range(u):
        for j in range(u):
            w = a * m[i:i + s, j:j + s]
            n = w.sum()
            if n >= min_overlap * a.sum() * (1 - 1e-4):
                out[i, j] = (w * (t * x[:, i:i + s, j:j + s]).sum(0)).sum() / n
    return out


def test_score_volume_equals_the_rust_scan_and_the_definition():
    rng = np.random.default_rng(0)
    d, s, h = 4, 15, 27
    t = rng.normal(size=(d, s, s)).astype(np.float32)
    a = ((rng.random((s, s)) > 0.3) * rng.random((s, s))).astype(np.float32)
    x = rng.normal(size=(d, h, h)).astype(np.float32)
    m = (rng.random((h, h)) > 0.15).astype(np.float32)
    yaws = np.array([0.0, 0.3, -0.7, math.pi / 2, 2.9])
    ref = dense_scan(t, a, x, m, yaws, DenseScanConfig(normalize="dot", min_overlap=0.5))
    as_t = lambda z: torch.from_numpy(z).double()[None]  # noqa: E731
    got = score_volume(as_t(t), as_t(a), as_t(x), as_t(m), torch.from_numpy(yaws)[None], 0.5)[0].numpy()
    assert got.shape == ref.shape
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(ref))
    np.testing.assert_allclose(got[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-5)
    brute = _brute_dot(t.astype(np.float64), a.astype(np.float64), x.astype(np.float64), m.astype(np.float64), 0.5)
    np.testing.assert_array_equal(np.isfinite(got[0]), np.isfinite(brute))
    np.testing.assert_allclose(got[0][np.isfinite(brute)], brute[np.isfinite(brute)], atol=1e-9)


class _ColourFeatures(DenseMatcherNet):
    """A 'network' whose features are the standardised colours (what NCC compares): enough to
    test the matcher's crop, offset and world geometry without training."""

    def __init__(self):
        super().__init__(DenseNetConfig(dim=3, width=1))

    def ground_features(self, colour, weight):
        from bevloc.models.dense import standardise

        return standardise(colour, weight), weight

    def aerial_features(self, aerial, valid):
        from bevloc.models.dense import standardise

        return standardise(aerial, valid.to(aerial.dtype))


@pytest.mark.parametrize("true_yaw_deg", [0.0, 37.0, -120.0])
def test_the_matcher_finds_a_known_pose(true_yaw_deg):
    grid = GridSpec(voxel_size=(0.6, 0.6, 3.0), shape=(33, 33, 3))
    m = textured_map(3)
    rng = np.random.default_rng(1)
    x0, y0 = m.pixel_to_world(np.array([[350.0, 350.0]]))[0]
    truth = np.array([x0 + 3.0, y0 - 2.0])
    yaw = math.radians(true_yaw_deg)
    chip = extract_chips(m, truth[None], [yaw], 33, chip_resolution=0.6).images[0]
    colour = (0.8 * chip.transpose(2, 0, 1) / 255.0 + 0.1).astype(np.float32)
    weight = (rng.random((33, 33)) > 0.3).astype(np.float32)
    weight[:, :11] = 0
    matcher = DenseMatcher(m, _ColourFeatures(), DenseConfig(grid=grid, search_radius_m=8.0, temperature=0.02))
    reg = matcher.scan(1.0, colour, weight, truth + np.array([-4.0, 3.0]), yaw + math.radians(6.0))
    assert reg.accepted, reg.reason
    assert np.hypot(reg.x - truth[0], reg.y - truth[1]) < 0.6
    assert abs(math.degrees(reg.yaw) - true_yaw_deg) < 3.0


def test_checkpoints_round_trip_and_other_files_are_refused(tmp_path):
    net = DenseMatcherNet(DenseNetConfig(dim=4, width=4))
    path = save_dense(tmp_path / "d.safetensors", net, {"step": 3})
    assert is_dense_checkpoint(path)
    back, extra = load_dense(path)
    assert extra == {"step": 3} and back.cfg == net.cfg
    for k, v in net.state_dict().items():
        torch.testing.assert_close(back.state_dict()[k], v)
    (tmp_path / "junk.safetensors").write_bytes(b"not a model")
    assert not is_dense_checkpoint(tmp_path / "junk.safetensors")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_dense(tmp_path / "junk.safetensors")
    with pytest.raises(CheckpointError, match="no such file"):
        load_dense(tmp_path / "missing.safetensors")


def _toy_windows(n: int, seed: int) -> DenseWindows:
    """Windows over random textures: the BEV is the crop's centre rotated into the robot frame."""
    rng = np.random.default_rng(seed)
    s, crop = 13, 31
    colour = np.zeros((n, 3, s, s), np.uint8)
    aerial = np.zeros((n, 3, crop, crop), np.uint8)
    yaws = rng.uniform(-math.pi, math.pi, n)
    import cv2

    for k in range(n):
        img = cv2.resize(rng.random((10, 10, 3)).astype(np.float32), (crop, crop), interpolation=cv2.INTER_CUBIC)
        img = np.clip(img * 255, 0, 255).astype(np.uint8)
        aerial[k] = img.transpose(2, 0, 1)
        c = (crop - 1) / 2
        M = cv2.getRotationMatrix2D((c, c), 0.0, 1.0)
        ii, jj = np.meshgrid(np.arange(s) - (s - 1) / 2, np.arange(s) - (s - 1) / 2, indexing="ij")
        cs, sn = math.cos(yaws[k]), math.sin(yaws[k])
        src_i, src_j = c + cs * ii - sn * jj, c + sn * ii + cs * jj  # body (i, j) -> map: R(yaw)
        del M
        colour[k] = np.stack([cv2.remap(np.ascontiguousarray(img[..., ch]), src_j.astype(np.float32), src_i.astype(np.float32),
                                        cv2.INTER_LINEAR) for ch in range(3)])
    weight = np.full((n, s, s), 255, np.uint8)
    return DenseWindows(colour, weight, aerial, np.ones((n, crop, crop), bool), yaws, np.zeros(n, np.int32), ["toy"], 0.6)


def test_a_few_training_steps_lower_the_validation_nll(tmp_path):
    train, val = _toy_windows(32, 0), _toy_windows(16, 1)
    cfg = DenseTrainConfig(net=DenseNetConfig(dim=4, width=4), steps=40, batch=4, lr=1e-2, search_cells=6, yaws=3,
                           val_every=40, val_windows=16, threads=1)
    hist = train_dense([train], {"toy": val}, tmp_path / "m.safetensors", cfg, log=lambda *_: None)
    first, last = hist["val"][0]["toy/nll"], hist["val"][-1]["toy/nll"]
    assert last < first - 0.3, (first, last)
    assert is_dense_checkpoint(tmp_path / "m.safetensors") and (tmp_path / "m.json").is_file()


def test_mode_selection_refuses_mismatched_models(tmp_path):
    from bevloc.localize import Localizer, LocalizerConfig
    from bevloc.localize.run import mode_from_args

    m = textured_map()
    net = DenseMatcherNet(DenseNetConfig(dim=4, width=4))
    loc = Localizer(LocalizerConfig(), m, net)
    assert loc.mode == "dense" and [s.name for s in loc.sources] == ["dense"]
    with pytest.raises(ConfigError, match="dense"):
        Localizer(LocalizerConfig(), m, net, mode="learned")
    with pytest.raises(ConfigError, match="needs a model"):
        Localizer(LocalizerConfig(), m, None, mode="dense")
    path = save_dense(tmp_path / "d.safetensors", net)
    assert mode_from_args(Namespace(mode=None, classical=False, checkpoint=str(path))) == "dense"
    # the combined mode with a dense model: the classical and the dense matcher, each on its own window
    from bevloc.localize.run import load_model_for
    from bevloc.matching.classical import LocalBev

    both = Localizer(LocalizerConfig(), m, net, mode="combined")
    assert [s.name for s in both.sources] == ["classical", "dense"] and both.mode == "combined"
    (c, d) = both.sources
    assert isinstance(c.window, LocalBev) and isinstance(d.window, LocalBev) and c.window is not d.window
    assert c.window.cfg.grid.voxel_size != d.window.cfg.grid.voxel_size and d.stage == "dense_bev"
    assert type(load_model_for(Namespace(mode="combined", classical=False, checkpoint=str(path), backend="auto"))) is DenseMatcherNet
    with pytest.raises(ConfigError):
        DenseConfig(temperature=-1.0)


def test_a_window_without_a_score_at_the_truth_gives_finite_gradients():
    from bevloc.train.dense import _nll

    scores = torch.randn(3, 2, 5, 5, requires_grad=True)
    masked = scores.clone()
    masked[1] = -math.inf  # a window off the map: nothing overlaps
    masked[2, 0, 1, 1] = -math.inf  # its true cell overlaps too little
    masked[0, 1, 4, 4] = -math.inf  # an offset of a kept window overlaps too little
    truth = np.array([[0, 2, 2], [1, 1, 1], [0, 1, 1]])
    temperature = torch.tensor(0.1, requires_grad=True)
    loss = _nll(masked, temperature, truth)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(scores.grad).all() and torch.isfinite(temperature.grad)
    assert scores.grad[1].abs().sum() == 0 and scores.grad[0].abs().sum() > 0


def test_the_onnx_export_gives_the_torch_features_and_is_the_default_runtime(tmp_path):
    pytest.importorskip("onnx")
    from bevloc.backends.dense_onnx import OnnxDenseNet
    from bevloc.localize.run import load_dense_model, mode_from_args
    from bevloc.models import DEFAULT_DENSE_ONNX
    from bevloc.models.dense import export_dense_onnx

    torch.manual_seed(0)
    net = DenseMatcherNet(DenseNetConfig(dim=4, width=4)).eval()
    out = export_dense_onnx(net, tmp_path / "d.onnx")
    assert not net.training
    onnx_net = OnnxDenseNet(out, threads=1)
    assert onnx_net.temperature == pytest.approx(net.temperature) and onnx_net.cfg == net.cfg
    rng = np.random.default_rng(0)
    for h, big in ((53, 73), (41, 64)):  # other sizes than the traced ones
        colour = rng.random((3, h, h), dtype=np.float32)
        weight = ((rng.random((h, h)) > 0.4) * rng.random((h, h))).astype(np.float32)
        target = rng.random((3, big, big), dtype=np.float32)
        mask = (rng.random((big, big)) > 0.1).astype(np.float32)
        for a, b in zip(net.features(colour, weight, target, mask), onnx_net.features(colour, weight, target, mask)):
            np.testing.assert_allclose(a, b, atol=1e-4)
    assert mode_from_args(Namespace(mode=None, classical=False, checkpoint=str(out))) == "dense"
    assert isinstance(load_dense_model(str(out)), OnnxDenseNet)
    if (DEFAULT_DENSE_ONNX / "manifest.json").is_file():
        assert isinstance(load_dense_model(None), OnnxDenseNet)
        assert isinstance(load_dense_model(None, "torch"), DenseMatcherNet)
