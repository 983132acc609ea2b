"""The paper's convolutional autoencoder: outcome descriptors, surprise and online training.

Architecture (Section IV): the encoder has 4 convolutions with [32, 128, 128, 64] channels
(kernel 4, stride 2, padding 1) taking the 64x64x3 frame to 64x4x4 = 1024 features, then fully
connected layers of [1024, 256, 10] units; the decoder has fully connected layers of [256, 512]
units, the 512 read as 32x4x4, then 4 transposed convolutions with [64, 32, 32, 3] channels.
Every layer is followed by SELU except the last, followed by ReLU. Frames enter as floats in
[0, 1].

Surprise is the reconstruction error of a frame, taken as the mean squared error over its
pixels and channels: the paper's squared norm divided by a constant, so it ranks frames the
same way.

Training (:meth:`Autoencoder.train`) shuffles the buffer with the numpy generator it is given
and visits every frame exactly once per epoch in minibatches; the paper's code lost rows here.
"""

from __future__ import annotations

import copy
import inspect
from contextlib import contextmanager
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import nn

from taxons.core.config import (
    AutoencoderConfig,
    CodeActivation,
    InputNormalisation,
    OutputBias,
    choices,
    option_problem,
)
from taxons.util.faults import fault_point

__all__ = [
    "Autoencoder",
    "AutoencoderNet",
    "TrainingReport",
    "config_keywords",
    "denormals_flushed",
    "resolve_precision",
]

#: Added to each pixel's standard deviation with ``input_normalisation = "per-pixel"``
#: (the default of ``input_std_floor``): a pixel that never changed in the training frames
#: (std 0) then scales by 10, not by infinity, when an outcome first changes it, and a pixel
#: that changed in a few frames weighs at most 10 times an ordinary one.
INPUT_STD_FLOOR = 0.1


def _check_choice(name: str, value: str, kind) -> None:
    allowed = choices(kind)
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")


def _output_activation(input_normalisation: str) -> str:
    # standardised frames are negative where a pixel is darker than its mean
    return "linear" if input_normalisation == "per-pixel" else "relu"


def config_keywords() -> list[str]:
    """The keywords :class:`Autoencoder` takes from an :class:`AutoencoderConfig`: all of its
    own but ``seed``, each a field of the config (``tests/core/autoencoder_test.py``)."""
    own = [name for name in inspect.signature(Autoencoder).parameters if name != "seed"]
    missing = set(own) - {f.name for f in fields(AutoencoderConfig)}
    if missing:
        raise AssertionError(f"Autoencoder keywords without a config field: {sorted(missing)}")
    return own


class AutoencoderNet(nn.Module):
    """The network alone: ``encode`` (B, 3, 64, 64) -> (B, latent) and ``decode`` back.

    Args:
        latent_dim: size of the code.
        code_activation: "selu" (the paper's text and code) or "linear" (no activation after
            the code layer; with SELU, training drives every code unit into its negative
            saturation, see docs/notebook/README.md).
        batch_norm: a BatchNorm after every convolution's activation, encoder and decoder
            (not after the output layer), with the convolutions' biases dropped, as in the
            paper's code (its text does not mention it). Descriptors are always taken in
            eval mode, so with BatchNorm they use the running statistics of the trainings.
        output_activation: "relu" (the paper's: frames in [0, 1]) or "linear" (for
            standardised frames, which are negative where a pixel is darker than its mean).
    """

    def __init__(
        self,
        *,
        latent_dim: int = 10,
        code_activation: str = "selu",
        batch_norm: bool = False,
        output_activation: str = "relu",
    ):
        super().__init__()
        _check_choice("code_activation", code_activation, CodeActivation)
        code_act = nn.SELU() if code_activation == "selu" else nn.Identity()

        def conv(cls: type, c_in: int, c_out: int) -> list[nn.Module]:
            layers = [cls(c_in, c_out, 4, 2, 1, bias=not batch_norm), nn.SELU()]
            return layers + [nn.BatchNorm2d(c_out)] if batch_norm else layers

        self.encoder = nn.Sequential(
            *conv(nn.Conv2d, 3, 32),
            *conv(nn.Conv2d, 32, 128),
            *conv(nn.Conv2d, 128, 128),
            *conv(nn.Conv2d, 128, 64),
            nn.Flatten(),
            nn.Linear(1024, 1024),
            nn.SELU(),
            nn.Linear(1024, 256),
            nn.SELU(),
            nn.Linear(256, latent_dim),
            code_act,
        )
        self.decoder = nn.Sequential(
            nn.Linear(latent_dim, 256),
            nn.SELU(),
            nn.Linear(256, 512),
            nn.SELU(),
            nn.Unflatten(1, (32, 4, 4)),
            *conv(nn.ConvTranspose2d, 32, 64),
            *conv(nn.ConvTranspose2d, 64, 32),
            *conv(nn.ConvTranspose2d, 32, 32),
            nn.ConvTranspose2d(32, 3, 4, 2, 1),
            nn.ReLU() if output_activation == "relu" else nn.Identity(),
        )

    @classmethod
    def from_config(cls, config: AutoencoderConfig) -> AutoencoderNet:
        """The network a job's ``[autoencoder]`` table describes."""
        return cls(
            latent_dim=config.latent_dim,
            code_activation=config.code_activation,
            batch_norm=config.batch_norm,
            output_activation=_output_activation(config.input_normalisation),
        )

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(z)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(x))


@dataclass(frozen=True)
class TrainingReport:
    """What one training produced: mean loss of each epoch and the batch order used."""

    epoch_losses: list[float]
    orders: list[np.ndarray]
    undone: bool = False
    """Whether the divergence guard undid the training: the network, its optimiser and its
    input normalisation are then as they were before it (the epochs still ran, and drew
    their orders)."""
    guard_losses: tuple[float, float] | None = None
    """With the guard: the mean loss on the training frames, in eval mode, of the network
    before the training and after it."""


def _cpu_has_bf16() -> bool:
    """Whether this CPU computes in bf16 natively (AVX512-BF16 or AMX tiles).

    oneDNN also "supports" bf16 on any AVX-512 CPU by emulating it, which
    ``torch.ops.mkldnn._is_mkldnn_bf16_supported()`` reports as support, and emulated bf16 is
    slower than fp32 (docs/performance.md). Only the instructions count.
    """
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def resolve_precision(precision: str, device: torch.device) -> str:
    """Turns the job's ``precision`` ("auto", "fp32" or "bf16") into "fp32" or "bf16".

    "auto" is fp32, as bf16 autocast trainings are not yet within the tolerance that would make
    them the same training (docs/performance.md). "bf16" gets bf16 where the hardware computes
    in it (CUDA with bf16, a CPU with AVX512-BF16 or AMX) and fp32 elsewhere, since emulated
    bf16 is slower than fp32.
    """
    if precision in ("fp32", "auto"):
        return "fp32"
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if _cpu_has_bf16() else "fp32"


def flushing_denormals() -> bool:
    """Whether this thread flushes denormal results to zero: the smallest normal float64 halved
    is a denormal, which the mode turns into 0."""
    return bool(np.float64(np.finfo(np.float64).smallest_normal) / np.float64(2.0) == 0.0)


@contextmanager
def denormals_flushed():
    """Denormal floats flushed to zero while the network computes (a context and a decorator);
    after it the thread's mode is what it was before.

    Without the flush, CPU training slows down tenfold once weights and Adam's moments drift
    into denormals (seen in a full maze run: 28 s per training at first, 300 s after 600
    generations). The mode is the thread's, and left on it reaches code that must not run
    under it: scipy's ``cKDTree``, built with its default median splits over repeated values
    (ns descriptors clipped onto a bound of 0), recursed until the process died of a
    segmentation fault. So it is on only around the network's work.
    """
    before = flushing_denormals()
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if not before:
            torch.set_flush_denormal(False)


class Autoencoder:
    """The network with its optimiser, precision and device, as the search uses it.

    The keyword defaults build the paper's network (SELU code layer, raw pixels); a job's
    defaults, what ``taxons start`` runs, are ``jobs/maze.toml``'s (:mod:`taxons.core.job`), and
    the search passes every option from the job.

    Args:
        seed: seeds the weight initialisation (torch's generator is forked, so the global
            torch state is left as it was).
        latent_dim: size of the outcome descriptor.
        learning_rate: Adam's learning rate.
        batch_size: minibatch size for training and inference.
        precision: "fp32", "bf16" or "auto" (see :func:`resolve_precision`).
        device: "auto" (CUDA when present, else CPU), or a torch device string.
        code_activation: "selu" (the paper: SELU after the code layer too) or "linear".
        batch_norm: BatchNorm after every convolution, as in the paper's code
            (:class:`AutoencoderNet`).
        output_bias: "default" (PyTorch's initialisation) or "frame-mean": at the first
            training, the output layer's bias is set to the training frames' mean colour.
        input_normalisation: "none" (the paper) or "per-pixel": at every training, the mean
            and standard deviation of each pixel and colour over the training frames are
            taken, and from then on the network sees each frame standardised by them,
            ``(x - mean) / (std + input_std_floor)``, and reconstructs it so. The parts of
            the frame that never change (a maze's walls, an arena's floor) become zero, so the
            reconstruction loss, the surprise and the code are about what changes from one
            outcome to another; a pixel seldom covered in the training frames weighs more when
            it is. Computed from the run's own frames, with nothing known of the environment.
            Before the first training the frames are left as they are.
        input_std_floor: added to each pixel's standard deviation with "per-pixel" (default
            :data:`INPUT_STD_FLOOR`). It bounds how much a rarely changed pixel weighs, at
            most ``(1 / floor)^2`` times in the loss: a larger floor trades the weight of
            what is new for steadier trainings when the search first reaches a new region.
        divergence_guard: 0 (off, the paper) or a ratio of at least 1. The network's mean
            loss on the training frames, as the search uses it (eval mode), is taken before
            and after each training; a training that ends above ``divergence_guard`` times
            where it started (or at a loss that is not finite) is undone: the network, Adam's
            moments and the input normalisation go back to what they were before it, so the
            descriptors stay those of the last network that trained well. The reference is the
            same frames' loss, not an earlier training's: a training set grows harder as the
            archive grows (TAXO-S's second training ends 1.5-2x above its first on the ant).
            The two passes cost about two of a training's epochs' forward passes, and change
            nothing else, so a run in which no training is undone is the same to the bit with
            the guard on or off. The trainings undone are listed in :attr:`undone_trainings`
            (and in the checkpoint).
    """

    def __init__(
        self,
        *,
        seed: int,
        latent_dim: int = 10,
        learning_rate: float = 1e-3,
        batch_size: int = 128,
        precision: str = "fp32",
        device: str = "auto",
        code_activation: str = "selu",
        batch_norm: bool = False,
        output_bias: str = "default",
        input_normalisation: str = "none",
        input_std_floor: float = INPUT_STD_FLOOR,
        divergence_guard: float = 0.0,
    ):
        problem = option_problem(AutoencoderConfig, "divergence_guard", divergence_guard)
        if problem is not None:
            raise ValueError(f"divergence_guard {problem}, got {divergence_guard}")
        self.divergence_guard = float(divergence_guard)
        #: indices (0, 1, ...) of the trainings the divergence guard undid
        self.undone_trainings: list[int] = []
        if not (np.isfinite(input_std_floor) and input_std_floor > 0):
            raise ValueError(f"input_std_floor must be a finite number > 0, got {input_std_floor}")
        self.input_std_floor = float(input_std_floor)
        _check_choice("input_normalisation", input_normalisation, InputNormalisation)
        self.input_normalisation = input_normalisation
        # identity until the first training sets them (per-pixel only)
        self.input_mean: torch.Tensor | None = None
        self.input_scale: torch.Tensor | None = None
        _check_choice("output_bias", output_bias, OutputBias)
        self.output_bias = output_bias
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.precision = resolve_precision(precision, self.device)
        self.batch_size = batch_size
        self.latent_dim = latent_dim
        with torch.random.fork_rng(devices=[]), denormals_flushed():
            torch.manual_seed(seed)
            self.net = AutoencoderNet(
                latent_dim=latent_dim,
                code_activation=code_activation,
                batch_norm=batch_norm,
                output_activation=_output_activation(input_normalisation),
            )
        # channels_last: oneDNN's convolutions run 1.1-2.2x faster in it on CPU (NHWC frames
        # also arrive in it for free); benchmarks/autoencoder_speed.py measures the whole net
        self.memory_format = torch.channels_last
        self.net.to(self.device, memory_format=self.memory_format)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=learning_rate)
        self.trainings = 0

    @classmethod
    def from_config(cls, config: AutoencoderConfig, *, seed: int) -> Autoencoder:
        """The autoencoder a job's ``[autoencoder]`` table describes, its weights drawn from
        ``seed``: every keyword of this constructor but ``seed`` is a field of the config of
        the same name (the rest of the table, the training's schedule, is the search's)."""
        return cls(seed=seed, **{name: getattr(config, name) for name in config_keywords()})

    def _autocast(self):
        return torch.autocast(
            device_type=self.device.type,
            dtype=torch.bfloat16,
            enabled=self.precision == "bf16",
        )

    def _to_input(self, frames: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(frames)).to(self.device)
        x = x.permute(0, 3, 1, 2).float().div_(255.0)
        if self.input_mean is not None:
            x = (x - self.input_mean) / self.input_scale
        return x.contiguous(memory_format=self.memory_format)

    @torch.no_grad()
    def _set_input_normalisation(self, frames: np.ndarray) -> None:
        """The per-pixel mean and scale of ``frames`` (float64 sums, in slices of 1024)."""
        total = np.zeros(frames.shape[1:], np.float64)
        squares = np.zeros(frames.shape[1:], np.float64)
        for start in range(0, len(frames), 1024):
            part = frames[start : start + 1024].astype(np.float64) / 255.0
            total += part.sum(axis=0)
            squares += (part * part).sum(axis=0)
        mean = total / max(len(frames), 1)
        std = np.sqrt(np.maximum(squares / max(len(frames), 1) - mean * mean, 0.0))

        def tensor(hwc: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(hwc, dtype=torch.float32).permute(2, 0, 1)[None].to(self.device)

        self.input_mean = tensor(mean)
        self.input_scale = tensor(std + self.input_std_floor)

    def _inputs(self, frames: np.ndarray):
        """The frames as network inputs, one minibatch at a time."""
        for start in range(0, len(frames), self.batch_size):
            yield self._to_input(frames[start : start + self.batch_size])

    @denormals_flushed()
    @torch.no_grad()
    def describe(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outcome descriptors (B, latent) and surprise (B,) of uint8 frames (B, 64, 64, 3)."""
        self.net.eval()
        latents, errors = [], []
        for x in self._inputs(frames):
            with self._autocast():
                z = self.net.encode(x)
                y = self.net.decode(z)
            latents.append(z.float().cpu())
            errors.append((y.float() - x).pow(2).mean(dim=(1, 2, 3)).cpu())
        if not latents:
            return np.zeros((0, self.latent_dim), np.float32), np.zeros(0, np.float32)
        return torch.cat(latents).numpy(), torch.cat(errors).numpy()

    @denormals_flushed()
    @torch.no_grad()
    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Outcome descriptors (B, latent) of uint8 frames (B, 64, 64, 3).

        The encoder alone, in the same minibatches as :meth:`describe`, so the codes are the
        same to the bit; re-encoding the archive after a training needs no reconstruction.
        """
        self.net.eval()
        latents = [np.zeros((0, self.latent_dim), np.float32)]
        for x in self._inputs(frames):
            with self._autocast():
                latents.append(self.net.encode(x).float().cpu().numpy())
        return np.concatenate(latents)

    @denormals_flushed()
    @torch.no_grad()
    def reconstruct(self, frames: np.ndarray) -> np.ndarray:
        """The network's reconstructions of uint8 frames, as uint8 frames (for display)."""
        self.net.eval()
        with self._autocast():
            y = self.net(self._to_input(frames))
        y = y.float()
        if self.input_mean is not None:
            y = y * self.input_scale + self.input_mean
        y = y.clamp(0.0, 1.0).mul(255.0).round().to(torch.uint8)
        return y.permute(0, 2, 3, 1).cpu().numpy()

    @denormals_flushed()
    def train(self, frames: np.ndarray, *, epochs: int, rng: np.random.Generator) -> TrainingReport:
        """Trains on ``frames`` for ``epochs`` epochs; every frame is used once per epoch.

        Args:
            frames: uint8 (N, 64, 64, 3), the training buffer.
            epochs: passes over the buffer.
            rng: draws each epoch's order (a permutation of range(N)).

        Returns:
            The mean loss of each epoch, each epoch's order, and with the divergence guard its
            two losses and whether it undid the training.
        """
        guarded = self.divergence_guard > 0
        # a copy to go back to: the network and Adam are small next to a training's frames
        saved = copy.deepcopy(self._weights_state()) if guarded else None
        if self.input_normalisation == "per-pixel":
            self._set_input_normalisation(frames)
        # at the first training kept (the first, without the guard)
        if self.trainings == len(self.undone_trainings) and self.output_bias == "frame-mean":
            self._set_output_bias(frames)
        initial = self._mean_loss(frames) if guarded else None
        self.net.train()
        losses, orders = [], []
        for _ in range(epochs):
            order = rng.permutation(len(frames))
            total, count = 0.0, 0
            for start in range(0, len(order), self.batch_size):
                batch = order[start : start + self.batch_size]
                x = self._to_input(frames[batch])
                with self._autocast():
                    y = self.net(x)
                loss = (y.float() - x).pow(2).mean()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                if start == 0:
                    fault_point("training", self.trainings)
                total += float(loss.detach()) * len(batch)
                count += len(batch)
            losses.append(total / max(count, 1))
            orders.append(order)
        guard_losses, undone = None, False
        if guarded:
            guard_losses = (initial, self._mean_loss(frames))
            undone = not guard_losses[1] <= self.divergence_guard * initial
            if undone:
                self._load_weights_state(saved)
                self.undone_trainings.append(self.trainings)
        self.trainings += 1
        return TrainingReport(
            epoch_losses=losses, orders=orders, undone=undone, guard_losses=guard_losses
        )

    @torch.no_grad()
    def _mean_loss(self, frames: np.ndarray) -> float:
        """The mean reconstruction loss of ``frames`` in eval mode (the surprise's mean),
        in float64 over the minibatches; the network is left in the mode it was in."""
        mode = self.net.training
        _, errors = self.describe(frames)
        self.net.train(mode)
        return float(np.mean(errors, dtype=np.float64)) if len(errors) else float("nan")

    @torch.no_grad()
    def _set_output_bias(self, frames: np.ndarray) -> None:
        """Sets the output layer's bias to the mean colour of ``frames``.

        Adam moves a parameter by about one learning rate a step, so a bias started near 0
        needs ~800 steps to reach a mostly white frame's 0.8; with BatchNorm the output's mean
        level comes from that bias alone (the normalised features have zero mean), and with
        the paper's 5 epochs on 3000 frames (118 steps a training) the network spends its
        first seven trainings learning the background (docs/notebook/README.md).
        """
        mean = frames.reshape(-1, frames.shape[-1]).mean(axis=0, dtype=np.float64) / 255.0
        if self.input_mean is not None:
            mean = np.zeros_like(mean)  # standardised frames have a mean of 0 everywhere
        self.net.decoder[-2].bias.copy_(torch.as_tensor(mean, dtype=torch.float32))

    def _weights_state(self) -> dict:
        """What a training changes: the network, Adam's state and the input normalisation."""
        state = {"net": self.net.state_dict(), "optimizer": self.optimizer.state_dict()}
        if self.input_mean is not None:
            state["input_mean"] = self.input_mean.cpu()
            state["input_scale"] = self.input_scale.cpu()
        return state

    def _load_weights_state(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        if "input_mean" in state:
            self.input_mean = state["input_mean"].to(self.device)
            self.input_scale = state["input_scale"].to(self.device)
        else:  # a state saved before any per-pixel training: frames go in unscaled
            self.input_mean = self.input_scale = None

    def state_dict(self) -> dict:
        state = {**self._weights_state(), "trainings": self.trainings}
        if self.divergence_guard > 0:
            # only with the guard, so that a run without it writes the same files as before
            state["undone_trainings"] = list(self.undone_trainings)
        return state

    def load_state_dict(self, state: dict) -> None:
        self._load_weights_state(state)
        self.trainings = int(state["trainings"])
        self.undone_trainings = [int(t) for t in state.get("undone_trainings", [])]
