"""Causal detector families: per-step MLP on lag windows, temporal CNN, streaming GRU.

Every model maps normalised features (:data:`training.fdi.features.FEATURES`)
to per-step logits ``(..., len(SENSORS), N_CLASSES)``: for each sensor,
healthy or one of the fault types, so a double fault is expressible
(``n_classes`` outputs per sensor, :data:`training.fdi.features.CLASSES` by default;
a saved model's ``config.json`` names its classes). The
output at step ``k`` uses samples up to ``k`` only:

* :class:`MLPDetector`: the features at the lags ``k - l`` (``l`` in ``lags``);
* :class:`TCNDetector`: dilated causal 1-D convolutions (left padding only;
  receptive field ``1 + (kernel - 1) * sum(dilations)``);
* :class:`GRUDetector`: a GRU run step by step with its hidden state, the
  deployable streaming detector.

Each has ``stream_init(n)`` / ``stream_step(x (n, F), state) -> (logits, state)``
for per-step use in the loop (the MLP and TCN keep a buffer of past features);
a test checks that streaming equals the batch forward.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from maglev_gym.errors import MaglevGymError
from training.fdi.features import FEATURES, N_CLASSES, SENSORS

__all__ = ["MLPDetector", "TCNDetector", "GRUDetector", "build_model", "MODEL_KINDS",
           "ModelError"]

_NS = len(SENSORS)


class ModelError(MaglevGymError, ValueError):
    """Bad model kind or hyperparameters."""


class MLPDetector(nn.Module):
    """Per-step MLP on causal lag windows ``(B, n_lags, F)`` -> ``(B, S, C)``."""

    def __init__(self, lags: tuple[int, ...] = (0, 1, 2, 4, 8, 16, 32, 64, 128, 256),
                 hidden: int = 128, n_features: int = len(FEATURES),
                 n_classes: int = N_CLASSES) -> None:
        super().__init__()
        self.n_classes = int(n_classes)
        self.lags = tuple(int(v) for v in lags)
        self.net = nn.Sequential(nn.Linear(len(self.lags) * n_features, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, _NS * self.n_classes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.flatten(-2)).unflatten(-1, (_NS, self.n_classes))

    def stream_init(self, n: int) -> torch.Tensor:
        """Buffer of the last ``max(lags) + 1`` feature rows; empty (``NaN``) at the start."""
        return torch.full((n, max(self.lags) + 1, self.net[0].in_features // len(self.lags)),
                          float("nan"))

    def stream_step(self, x: torch.Tensor, buf: torch.Tensor) -> tuple[torch.Tensor, Any]:
        # an empty buffer is filled with the first sample (the lag windows' clamping)
        fresh = torch.isnan(buf[:, -1, 0])
        if bool(fresh.any()):
            buf = buf.clone()
            buf[fresh] = x[fresh][:, None, :]
        buf = torch.roll(buf, -1, dims=1)
        buf[:, -1] = x
        last = buf.shape[1] - 1
        return self.forward(buf[:, [last - lag for lag in self.lags]]), buf


class TCNDetector(nn.Module):
    """Dilated causal CNN ``(B, T, F)`` -> ``(B, T, S, C)``."""

    def __init__(self, channels: int = 32, kernel: int = 3,
                 dilations: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64, 128),
                 n_features: int = len(FEATURES), n_classes: int = N_CLASSES) -> None:
        super().__init__()
        self.n_classes = int(n_classes)
        self.kernel, self.dilations = int(kernel), tuple(int(d) for d in dilations)
        self.inp = nn.Conv1d(n_features, channels, 1)
        self.convs = nn.ModuleList(nn.Conv1d(channels, channels, kernel, dilation=d)
                                   for d in self.dilations)
        self.out = nn.Conv1d(channels, _NS * self.n_classes, 1)
        self.receptive_field = 1 + (kernel - 1) * sum(self.dilations)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.inp(x.transpose(1, 2))
        for conv, d in zip(self.convs, self.dilations, strict=True):
            h = h + F.relu(conv(F.pad(h, ((self.kernel - 1) * d, 0))))
        return self.out(h).transpose(1, 2).unflatten(-1, (_NS, self.n_classes))

    def stream_init(self, n: int) -> dict[str, Any]:
        return {"buf": torch.zeros((n, 0, self.inp.in_channels))}

    def stream_step(self, x: torch.Tensor, st: dict[str, Any]) -> tuple[torch.Tensor, Any]:
        buf = torch.cat([st["buf"], x[:, None]], dim=1)[:, -self.receptive_field:]
        return self.forward(buf)[:, -1], {"buf": buf}


class GRUDetector(nn.Module):
    """GRU ``(B, T, F)`` (+ hidden state) -> ``(B, T, S, C)``, and step by step."""

    def __init__(self, hidden: int = 64, n_features: int = len(FEATURES),
                 n_classes: int = N_CLASSES) -> None:
        super().__init__()
        self.n_classes = int(n_classes)
        self.inp = nn.Linear(n_features, hidden)
        self.gru = nn.GRU(hidden, hidden, batch_first=True)
        self.out = nn.Linear(hidden, _NS * self.n_classes)

    def forward(self, x: torch.Tensor, h0: torch.Tensor | None = None,
                return_state: bool = False):
        y, h = self.gru(torch.tanh(self.inp(x)), h0)
        logits = self.out(y).unflatten(-1, (_NS, self.n_classes))
        return (logits, h) if return_state else logits

    def stream_init(self, n: int) -> torch.Tensor:
        return torch.zeros((1, n, self.gru.hidden_size))

    def stream_step(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, Any]:
        logits, h = self.forward(x[:, None], h, return_state=True)
        return logits[:, 0], h


MODEL_KINDS: dict[str, type[nn.Module]] = {"mlp": MLPDetector, "tcn": TCNDetector,
                                           "gru": GRUDetector}
"""Model families by name."""


def build_model(kind: str, **hp: Any) -> nn.Module:
    """A detector of family ``kind`` with hyperparameters ``hp``.

    Raises:
        ModelError: unknown kind or hyperparameter.
    """
    if kind not in MODEL_KINDS:
        raise ModelError(f"unknown model kind {kind!r}; allowed: {tuple(MODEL_KINDS)}")
    try:
        return MODEL_KINDS[kind](**hp)
    except TypeError as exc:
        raise ModelError(f"model {kind!r}: bad hyperparameters {hp!r} ({exc})") from exc
