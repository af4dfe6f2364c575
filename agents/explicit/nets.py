"""The networks: torch modules for training, and a forward pass at run time (numpy; batches: torch).

Every net reads the normalised state vector X (two tokens, one per car, see
:mod:`agents.explicit.features`) and, NN_A, NN_C and NN_L, one extra one-hot input:

====  ===================  =========================  ======================
net   extra input          label                      classes
====  ===================  =========================  ======================
A     η one-hot (2)        γ_ego*(X, η)               6 actions
B     none                 ζ(X) (critical state)      2
C     γ_opp one-hot (6)    η(X, γ_opp)                2 (type-1, type-2)
L     k one-hot (3)        the ego's level-k action   6 actions
====  ===================  =========================  ======================

A, B and C are the explicit controller (:mod:`agents.explicit.policy`); L is the distilled
level-k drivers' one net for levels 0, 1 and 2 (:mod:`agents.explicit.level_k`).

Architectures:

* ``paper`` (default): the paper's "2 convolutional layers followed by 6 fully connected layers".
  The two convolutions are 1-wide over the two car tokens, i.e. one per-car encoder shared by both
  cars; their output (channels × 2 cars) is flattened, the extra input appended, and six fully
  connected layers (five hidden with ReLU, one output) give the logits.
* ``mlp``: the flattened state and the extra input through ``depth`` hidden ReLU layers.

At inference batch 1 a torch call costs some 10-40 µs per layer and a numpy one about 1-7 µs;
the controller therefore runs the same arithmetic in numpy (:class:`NumpyNet`), the extra one-hot
input entering the first fully connected layer as a row of its weight matrix rather than by
concatenation, and the training-only auxiliary outputs dropped.
"""

from __future__ import annotations

import numpy as np

from agents.explicit.features import N_TOKENS, STATE_SIZE, TOKEN_SIZE
from agents.torch_threads import import_torch

NETS = ("A", "B", "C")
#: The distilled level-k drivers' net, and the levels it knows (0 .. LEVEL_NET_LEVELS − 1).
LEVEL_NET, LEVEL_NET_LEVELS = "L", 3
EXTRA_SIZE = {"A": 2, "B": 0, "C": 6, "L": LEVEL_NET_LEVELS}
N_CLASSES = {"A": 6, "B": 2, "C": 2, "L": 6}
#: Auxiliary outputs used in training only: NN_A the ego's advantage per first action (6), NN_B
#: and NN_C the opponent's advantages per first action as type-1 and as type-2 (12), NN_L the
#: ego's level-k advantages (6).
AUX_SIZE = {"A": 6, "B": 12, "C": 12, "L": 6}
PAPER_ACCURACY = {"A": 97.4, "B": 98.2, "C": 96.7}
ARCHITECTURES = ("paper", "mlp")
DEFAULT_HYPER = {
    "paper": {"conv": [64, 64], "hidden": [256, 256, 256, 128, 64]},
    "mlp": {"hidden": [256, 256, 256]},
}


def build_torch_net(net: str, arch: str = "paper", hyper: dict | None = None, aux: bool = True):
    """A torch module mapping (normalised state (B, STATE_SIZE), extra (B, k)) to logits: the
    N_CLASSES[net] class logits first, then (``aux``) AUX_SIZE[net] auxiliary regression outputs."""
    import torch
    from torch import nn

    if arch not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {arch!r}; known: {ARCHITECTURES}")
    hyper = dict(DEFAULT_HYPER[arch], **(hyper or {}))
    extra, classes = EXTRA_SIZE[net], N_CLASSES[net] + (AUX_SIZE[net] if aux else 0)

    def fully_connected(width: int):
        """The hidden ReLU layers of ``hyper["hidden"]`` from ``width`` inputs, then the output layer."""
        layers = []
        for size in hyper["hidden"]:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        layers.append(nn.Linear(width, classes))
        return nn.Sequential(*layers)

    class PaperNet(nn.Module):
        def __init__(self):
            super().__init__()
            c1, c2 = hyper["conv"]
            self.conv = nn.Sequential(
                nn.Conv1d(TOKEN_SIZE, c1, 1), nn.ReLU(), nn.Conv1d(c1, c2, 1), nn.ReLU()
            )
            self.fc = fully_connected(c2 * N_TOKENS + extra)

        def forward(self, state, extra_input):
            tokens = state.view(-1, N_TOKENS, TOKEN_SIZE).transpose(1, 2)  # (B, TOKEN_SIZE, cars)
            hidden = self.conv(tokens).flatten(1)  # channel-major: c0 car0, c0 car1, c1 car0, ...
            if extra_input is not None and extra_input.shape[1]:
                hidden = torch.cat([hidden, extra_input], dim=1)
            return self.fc(hidden)

    class MLPNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.fc = fully_connected(STATE_SIZE + extra)

        def forward(self, state, extra_input):
            if extra_input is not None and extra_input.shape[1]:
                state = torch.cat([state, extra_input], dim=1)
            return self.fc(state)

    module = PaperNet() if arch == "paper" else MLPNet()
    module.hyper = hyper
    return module


class NumpyNet:
    """The forward pass of a trained net, float32: in numpy for one state at a time (no torch call
    overhead: 0.05 ms against 0.25 ms), on torch for batches (:meth:`logits_batch`).

    Args:
        arch: "paper" or "mlp". state_dict: name -> numpy array, as saved. extra: size of the
        one-hot extra input. classes: keep only the first ``classes`` outputs (the class logits).
    """

    def __init__(self, arch: str, state_dict: dict[str, np.ndarray], extra: int, classes: int | None = None):
        self.arch = arch
        sd = {k: np.asarray(v, dtype=np.float32) for k, v in state_dict.items()}
        linear = sorted({int(k.split(".")[1]) for k in sd if k.startswith("fc.")})
        weights = [(sd[f"fc.{i}.weight"].T.copy(), sd[f"fc.{i}.bias"].copy()) for i in linear]
        if classes is not None:  # keep the class logits, drop the training-only auxiliary outputs
            last_w, last_b = weights[-1]
            weights[-1] = (np.ascontiguousarray(last_w[:, :classes]), last_b[:classes].copy())
        first_w, first_b = weights[0]
        if arch == "paper":
            self.conv = [
                (sd["conv.0.weight"][:, :, 0].T.copy(), sd["conv.0.bias"]),
                (sd["conv.2.weight"][:, :, 0].T.copy(), sd["conv.2.bias"]),
            ]
            width = first_w.shape[0] - extra
        else:
            self.conv = []
            width = STATE_SIZE
        # Split the first layer: rows for the hidden/state part and one row per extra one-hot input.
        self.first_w = np.ascontiguousarray(first_w[:width])
        self.extra_rows = first_w[width:].copy()
        self.first_b = first_b
        self.layers = weights[1:]
        self.n_out = self.layers[-1][1].size if self.layers else self.first_b.size
        self._torch = None  # the weights as torch tensors, for logits_batch

    def logits(self, state: np.ndarray, extra_index: int | None = None) -> np.ndarray:
        """Logits for one normalised state (STATE_SIZE,) float32; ``extra_index`` is the hot
        position of the one-hot extra input (None for NN_B)."""
        if self.conv:
            hidden = state.reshape(N_TOKENS, TOKEN_SIZE)
            for w, b in self.conv:
                hidden = hidden @ w
                hidden += b
                np.maximum(hidden, 0.0, out=hidden)
            hidden = hidden.T.reshape(-1)  # channel-major, as torch flattens (B, C, cars)
        else:
            hidden = state
        out = hidden @ self.first_w
        out += self.first_b
        if extra_index is not None:
            out += self.extra_rows[extra_index]
        for w, b in self.layers:
            np.maximum(out, 0.0, out=out)
            out = out @ w
            out += b
        return out

    def logits_batch(self, states: np.ndarray, extra_index: np.ndarray | None = None) -> np.ndarray:
        """Logits (N, classes) for a batch of normalised states (N, STATE_SIZE) float32, with the
        hot position of each row's extra one-hot input (int (N,); None for NN_B).

        The same layers on torch's matrix products, held to the package's torch threads
        (:mod:`agents.torch_threads`): numpy's BLAS runs its own thread per core, and with the
        other core busy (a learner, another job) 256 states took 42.8 ms on it against 2.4 ms on
        one thread (NN_L, this machine); torch with one thread took 2.2 ms."""
        torch = import_torch()
        with torch.inference_mode():
            tensors = self._tensors(torch)
            hidden = torch.from_numpy(np.ascontiguousarray(states, dtype=np.float32))
            if self.conv:
                hidden = hidden.reshape(-1, N_TOKENS, TOKEN_SIZE)
                for w, b in tensors["conv"]:
                    hidden = torch.relu(hidden @ w + b)
                hidden = hidden.transpose(1, 2).reshape(len(states), -1)
            out = hidden @ tensors["first_w"] + tensors["first_b"]
            if extra_index is not None:
                out = out + tensors["extra_rows"][torch.from_numpy(np.asarray(extra_index, dtype=np.int64))]
            for w, b in tensors["layers"]:
                out = torch.relu(out) @ w + b
            return out.numpy()

    def _tensors(self, torch) -> dict:
        """The weights as torch tensors sharing the numpy arrays' memory, made once."""
        if self._torch is None:
            as_tensor = torch.from_numpy
            self._torch = {
                "conv": [(as_tensor(w), as_tensor(b)) for w, b in self.conv],
                "first_w": as_tensor(self.first_w),
                "first_b": as_tensor(self.first_b),
                "extra_rows": as_tensor(self.extra_rows),
                "layers": [(as_tensor(w), as_tensor(b)) for w, b in self.layers],
            }
        return self._torch
