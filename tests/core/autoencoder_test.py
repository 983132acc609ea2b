import numpy as np
import pytest
import torch
from torch import nn

from taxons.core.autoencoder import Autoencoder, AutoencoderNet, resolve_precision


def test_architecture_follows_the_paper():
    net = AutoencoderNet(latent_dim=10)
    convs = [m for m in net.encoder if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 128, 128, 64]
    assert all(
        c.kernel_size == (4, 4) and c.stride == (2, 2) and c.padding == (1, 1) for c in convs
    )
    assert [m.out_features for m in net.encoder if isinstance(m, nn.Linear)] == [1024, 256, 10]
    assert [m.out_features for m in net.decoder if isinstance(m, nn.Linear)] == [256, 512]
    deconvs = [m for m in net.decoder if isinstance(m, nn.ConvTranspose2d)]
    assert [c.out_channels for c in deconvs] == [64, 32, 32, 3]
    acts = [m for m in [*net.encoder, *net.decoder] if isinstance(m, (nn.SELU, nn.ReLU))]
    assert all(isinstance(a, nn.SELU) for a in acts[:-1]) and isinstance(acts[-1], nn.ReLU)
    x = torch.zeros(2, 3, 64, 64)
    assert net.encode(x).shape == (2, 10) and net(x).shape == (2, 3, 64, 64)


def test_linear_code_option_changes_only_the_code_layer():
    paper, linear = AutoencoderNet(), AutoencoderNet(code_activation="linear")
    assert isinstance(paper.encoder[-1], nn.SELU) and isinstance(linear.encoder[-1], nn.Identity)
    kinds = [type(m) for m in paper.encoder][:-1] + [type(m) for m in paper.decoder]
    assert kinds == [type(m) for m in linear.encoder][:-1] + [type(m) for m in linear.decoder]
    with pytest.raises(ValueError, match="code_activation"):
        AutoencoderNet(code_activation="tanh")


def test_batch_norm_option_follows_the_papers_code():
    plain, bn = AutoencoderNet(), AutoencoderNet(batch_norm=True)
    for part in ("encoder", "decoder"):
        layers = list(getattr(bn, part))
        convs = [i for i, m in enumerate(layers) if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
        # every convolution but the output one: SELU, then BatchNorm, and no bias
        for i in convs[:-1] if part == "decoder" else convs:
            assert isinstance(layers[i + 1], nn.SELU)
            assert isinstance(layers[i + 2], nn.BatchNorm2d)
            assert layers[i].bias is None
    assert bn.decoder[-2].bias is not None and isinstance(bn.decoder[-1], nn.ReLU)
    # without the option the network is the one of every earlier run, parameter for parameter
    assert [k for k in plain.state_dict()] == [k for k in AutoencoderNet().state_dict()]
    assert not any(isinstance(m, nn.BatchNorm2d) for m in plain.modules())


def test_batch_norm_descriptors_do_not_depend_on_the_batch():
    # descriptors are taken in eval mode: a frame's code is the same alone or among others
    frames = np.random.default_rng(0).integers(0, 256, (20, 64, 64, 3), dtype=np.uint8)
    ae = Autoencoder(seed=0, batch_norm=True, batch_size=8)
    ae.train(frames, epochs=1, rng=np.random.default_rng(0))
    together = ae.encode(frames)
    alone = np.concatenate([ae.encode(frames[i : i + 1]) for i in range(len(frames))])
    np.testing.assert_allclose(together, alone, rtol=1e-4, atol=1e-5)


def test_frame_mean_output_bias_is_set_once_at_the_first_training():
    frames = np.empty((16, 64, 64, 3), np.uint8)
    frames[...] = (200, 100, 50)
    # a learning rate this small leaves the bias where the first training put it
    ae = Autoencoder(seed=0, batch_size=8, learning_rate=1e-12, output_bias="frame-mean")
    default = Autoencoder(seed=0, batch_size=8, learning_rate=1e-12)
    bias = ae.net.decoder[-2].bias
    before = bias.detach().clone()
    for a in (ae, default):
        a.train(frames, epochs=1, rng=np.random.default_rng(0))
    np.testing.assert_allclose(bias.detach().numpy(), [200 / 255, 100 / 255, 50 / 255], rtol=1e-5)
    assert torch.allclose(default.net.decoder[-2].bias, before)
    ae.train(np.zeros_like(frames), epochs=1, rng=np.random.default_rng(0))  # not set again
    np.testing.assert_allclose(bias.detach().numpy(), [200 / 255, 100 / 255, 50 / 255], rtol=1e-5)
    with pytest.raises(ValueError, match="output_bias"):
        Autoencoder(seed=0, output_bias="zero")


@pytest.mark.slow
def test_frame_mean_bias_spares_batch_norm_the_slow_start():
    # mostly white frames: with BatchNorm the output's level comes from the last bias alone,
    # which Adam moves ~1e-3 a step; set from the frames, the first training starts near it
    frames = np.full((64, 64, 64, 3), 230, np.uint8)
    for i, frame in enumerate(frames):
        r, c = divmod(i, 8)
        frame[8 * r : 8 * r + 8, 8 * c : 8 * c + 8] = 0
    losses = {}
    for bias in ("default", "frame-mean"):
        ae = Autoencoder(seed=0, batch_size=16, batch_norm=True, output_bias=bias)
        losses[bias] = ae.train(frames, epochs=4, rng=np.random.default_rng(0)).epoch_losses[-1]
    assert losses["frame-mean"] < 0.4 * losses["default"]  # 0.06 against 0.35


def indexed_frames(n: int) -> np.ndarray:
    """Frames that carry their own index in their first pixel."""
    frames = np.zeros((n, 64, 64, 3), np.uint8)
    frames[:, 0, 0, 0] = np.arange(n) % 256
    frames[:, 0, 0, 1] = np.arange(n) // 256
    return frames


@pytest.mark.slow
@pytest.mark.parametrize("n,batch", [(300, 128), (64, 64), (7, 128)])
def test_every_buffered_frame_is_used_exactly_once_per_epoch(n, batch, monkeypatch):
    ae = Autoencoder(seed=0, batch_size=batch)
    used: list[np.ndarray] = []
    original = ae._to_input

    def spy(frames):
        used.append(frames[:, 0, 0, 0].astype(int) + 256 * frames[:, 0, 0, 1].astype(int))
        return original(frames)

    monkeypatch.setattr(ae, "_to_input", spy)
    epochs = 3
    report = ae.train(indexed_frames(n), epochs=epochs, rng=np.random.default_rng(0))
    batches_per_epoch = -(-n // batch)
    assert len(used) == epochs * batches_per_epoch
    for e in range(epochs):
        seen = np.concatenate(used[e * batches_per_epoch : (e + 1) * batches_per_epoch])
        assert sorted(seen.tolist()) == list(range(n))
    # the order is shuffled and differs between epochs
    if n > 10:
        assert not np.array_equal(report.orders[0], np.arange(n))
        assert not np.array_equal(report.orders[0], report.orders[1])


@pytest.mark.slow
def test_training_reduces_the_reconstruction_error():
    rng = np.random.default_rng(0)
    frames = np.full((64, 64, 64, 3), 255, np.uint8)
    for i, frame in enumerate(frames):  # a dark square at a varying place
        r, c = divmod(i, 8)
        frame[8 * r : 8 * r + 8, 8 * c : 8 * c + 8] = 0
    ae = Autoencoder(seed=0, batch_size=32)
    before = ae.describe(frames)[1].mean()
    report = ae.train(frames, epochs=8, rng=rng)
    after = ae.describe(frames)[1].mean()
    assert after < 0.5 * before
    assert report.epoch_losses[-1] < report.epoch_losses[0]


def test_denormals_are_flushed_while_the_network_computes_and_only_then(monkeypatch):
    from taxons.core.autoencoder import flushing_denormals

    frames = np.random.default_rng(0).integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)
    seen = []
    step = torch.optim.Adam.step

    def spy(self, *args, **kwargs):
        seen.append(flushing_denormals())
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", spy)
    assert not flushing_denormals()
    ae = Autoencoder(seed=0, batch_size=4)
    ae.train(frames, epochs=1, rng=np.random.default_rng(0))
    ae.encode(frames), ae.describe(frames), ae.reconstruct(frames)
    assert seen == [True, True]  # training ran flushed (two minibatches)
    assert not flushing_denormals()  # and the thread's mode is back as it was
    torch.set_flush_denormal(True)  # a mode the caller set stays set
    try:
        ae.encode(frames)
        assert flushing_denormals()
    finally:
        torch.set_flush_denormal(False)


def test_same_seed_same_network_and_global_torch_state_untouched():
    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    a, b = Autoencoder(seed=5), Autoencoder(seed=5)
    assert torch.rand(1) == expected
    for pa, pb in zip(a.net.parameters(), b.net.parameters(), strict=True):
        assert torch.equal(pa, pb)
    c = Autoencoder(seed=6)
    assert not torch.equal(next(a.net.parameters()), next(c.net.parameters()))


def test_precision_resolution():
    cpu = torch.device("cpu")
    assert resolve_precision("fp32", cpu) == "fp32"
    # bf16's loss is outside the stated tolerance (docs/performance.md): never picked by itself
    assert resolve_precision("auto", cpu) == "fp32"
    assert resolve_precision("bf16", cpu) in ("fp32", "bf16")


@pytest.mark.parametrize(
    ("avx512_bf16", "amx", "expected"),
    [(False, False, "fp32"), (True, False, "bf16"), (False, True, "bf16")],
)
def test_bf16_needs_native_bf16_instructions(monkeypatch, avx512_bf16, amx, expected):
    # oneDNN emulates bf16 on any AVX-512 CPU and reports it as supported; that must not count
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    cpu = torch.device("cpu")
    assert resolve_precision("bf16", cpu) == expected
    assert resolve_precision("auto", cpu) == "fp32"
    assert Autoencoder(seed=0, precision="bf16", device="cpu").precision == expected


def test_encode_gives_describes_codes_to_the_bit():
    frames = np.random.default_rng(0).integers(0, 256, (300, 64, 64, 3), dtype=np.uint8)
    ae = Autoencoder(seed=1, batch_size=128)
    codes, _ = ae.describe(frames)
    assert np.array_equal(ae.encode(frames), codes)
    assert ae.encode(frames[:0]).shape == (0, 10)


def test_per_pixel_normalisation_standardises_by_the_training_frames():
    rng = np.random.default_rng(0)
    frames = np.full((24, 64, 64, 3), 230, np.uint8)  # a static floor
    frames[:, 10:14, 20:24] = rng.integers(0, 256, (24, 4, 4, 3))  # a part that varies
    ae = Autoencoder(seed=0, batch_size=8, input_normalisation="per-pixel")
    assert isinstance(ae.net.decoder[-1], nn.Identity)  # standardised frames go below 0
    before = ae._to_input(frames[:2]).numpy()
    np.testing.assert_allclose(before, frames[:2].transpose(0, 3, 1, 2) / 255.0, rtol=1e-6)
    ae.train(frames, epochs=1, rng=np.random.default_rng(0))
    x = ae._to_input(frames).numpy()
    # the static floor is zero everywhere; the varying part has mean 0 and about unit spread
    assert np.abs(x[:, :, :10]).max() < 1e-5
    part = x[:, :, 10:14, 20:24]
    np.testing.assert_allclose(part.mean(axis=0), 0.0, atol=1e-5)
    scale = ae.input_scale.numpy()[0, :, 10:14, 20:24]
    assert (scale > 0.1).all() and np.allclose(ae.input_scale.numpy()[0, :, 0, 0], 0.1)
    # kept with the network: a restored autoencoder describes to the bit
    twin = Autoencoder(seed=1, batch_size=8, input_normalisation="per-pixel")
    twin.load_state_dict(ae.state_dict())
    for a, b in zip(ae.describe(frames), twin.describe(frames), strict=True):
        assert np.array_equal(a, b)
    shown = ae.reconstruct(frames[:2])
    assert shown.dtype == np.uint8 and shown.shape == (2, 64, 64, 3)
    with pytest.raises(ValueError, match="input_normalisation"):
        Autoencoder(seed=0, input_normalisation="global")


@pytest.mark.parametrize("floor", [0.1, 0.3])
def test_std_floor_bounds_the_weight_of_a_pixel_never_seen_changing(floor):
    frames = np.full((16, 64, 64, 3), 200, np.uint8)
    frames[:, 0:4, 0:4] = np.arange(16, dtype=np.uint8)[:, None, None, None] * 10
    ae = Autoencoder(seed=0, batch_size=8, input_normalisation="per-pixel", input_std_floor=floor)
    ae.train(frames, epochs=1, rng=np.random.default_rng(0))
    new = frames[:1].copy()
    new[0, 40:44, 40:44] = 0  # an outcome changes a pixel no training frame changed
    x = ae._to_input(new).numpy()
    # its input is the change over the floor: 200/255 / floor, and no more
    np.testing.assert_allclose(x[0, :, 40:44, 40:44], -(200 / 255) / floor, rtol=1e-5)
    assert np.abs(x[0, :, 20:30, 20:30]).max() < 1e-5
    with pytest.raises(ValueError, match="input_std_floor"):
        Autoencoder(seed=0, input_std_floor=0.0)


def test_from_config_passes_every_option_of_the_table_it_shares_with_the_constructor():
    from dataclasses import replace

    import torch

    from taxons.core.autoencoder import Autoencoder, config_keywords
    from taxons.core.config import AutoencoderConfig

    config = replace(
        AutoencoderConfig(),
        latent_dim=7,
        learning_rate=3e-4,
        batch_size=16,
        code_activation="selu",
        batch_norm=True,
        output_bias="frame-mean",
        input_normalisation="none",
        input_std_floor=0.3,
    )
    made = Autoencoder.from_config(config, seed=4)
    by_hand = Autoencoder(seed=4, **{k: getattr(config, k) for k in config_keywords()})
    assert set(config_keywords()) >= {"latent_dim", "code_activation", "input_std_floor"}
    assert made.latent_dim == 7 and made.batch_size == 16 and made.output_bias == "frame-mean"
    assert made.optimizer.param_groups[0]["lr"] == 3e-4 and made.input_std_floor == 0.3
    for a, b in zip(made.net.state_dict().values(), by_hand.net.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in made.net.modules())


def _weights(ae: Autoencoder) -> dict:
    """A bitwise copy of what a training changes."""
    import copy

    return copy.deepcopy(ae._weights_state())


def _same(a, b) -> bool:
    """Whether two nested states of tensors, numbers and lists are equal to the bit."""
    if isinstance(a, torch.Tensor):
        return a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_the_divergence_guard_undoes_a_training_that_diverges_and_keeps_the_rest():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (24, 64, 64, 3), dtype=np.uint8)
    ae = Autoencoder(seed=0, batch_size=8, divergence_guard=1.0, input_normalisation="per-pixel")
    first = ae.train(frames, epochs=2, rng=np.random.default_rng(1))
    assert not first.undone and first.guard_losses[1] < first.guard_losses[0]
    # the losses are the network's own on the frames, in eval mode, before and after
    assert first.guard_losses[1] == pytest.approx(float(ae.describe(frames)[1].mean()), rel=1e-6)
    # Adam steps of 1e3 throw the network off, as the one diverged ant training did
    for group in ae.optimizer.param_groups:
        group["lr"] = 1e3
    before = _weights(ae)
    order = np.random.default_rng(2)
    thrown = ae.train(frames[::-1].copy(), epochs=2, rng=order)
    assert thrown.undone and not thrown.guard_losses[1] <= thrown.guard_losses[0]
    assert ae.undone_trainings == [1] and ae.trainings == 2
    # the network, Adam's moments and the normalisation are as they were before it
    assert _same(_weights(ae), before)
    # the undone training still drew its epochs' orders, as it would have without the guard
    expected = np.random.default_rng(2)
    expected.permutation(len(frames)), expected.permutation(len(frames))
    assert order.bit_generator.state == expected.bit_generator.state
    for group in ae.optimizer.param_groups:
        group["lr"] = 1e-3
    third = ae.train(frames, epochs=2, rng=np.random.default_rng(3))
    assert not third.undone and ae.undone_trainings == [1] and ae.trainings == 3


def test_the_guard_s_undone_trainings_are_kept_in_the_state_and_absent_without_it():
    frames = np.random.default_rng(0).integers(0, 256, (16, 64, 64, 3), dtype=np.uint8)
    plain = Autoencoder(seed=0, batch_size=8)
    plain.train(frames, epochs=1, rng=np.random.default_rng(0))
    # a run without the guard writes the autoencoder state it always wrote
    assert set(plain.state_dict()) == {"net", "optimizer", "trainings"}
    assert plain.train(frames, epochs=1, rng=np.random.default_rng(0)).guard_losses is None
    guarded = Autoencoder(seed=0, batch_size=8, divergence_guard=2.0)
    guarded.train(frames, epochs=1, rng=np.random.default_rng(0))
    guarded.undone_trainings = [7]
    again = Autoencoder(seed=0, batch_size=8, divergence_guard=2.0)
    again.load_state_dict(guarded.state_dict())
    assert again.undone_trainings == [7]


def test_a_training_that_does_not_diverge_is_the_same_with_the_guard_on_or_off():
    frames = np.random.default_rng(0).integers(0, 256, (24, 64, 64, 3), dtype=np.uint8)
    nets = {}
    for guard in (0.0, 1.0):
        ae = Autoencoder(
            seed=0, batch_size=8, divergence_guard=guard, input_normalisation="per-pixel"
        )
        losses = [
            ae.train(
                frames[i::2] if i else frames, epochs=2, rng=np.random.default_rng(i)
            ).epoch_losses
            for i in range(3)
        ]
        nets[guard] = (losses, _weights(ae), ae.undone_trainings)
    assert nets[1.0][2] == []
    assert nets[0.0][0] == nets[1.0][0] and _same(nets[0.0][1], nets[1.0][1])


@pytest.mark.parametrize("guard", [-1.0, 0.5, 0.999, float("nan"), float("inf")])
def test_the_divergence_guard_is_0_or_at_least_1(guard):
    with pytest.raises(ValueError, match="divergence_guard"):
        Autoencoder(seed=0, divergence_guard=guard)
