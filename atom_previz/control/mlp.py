"""A small numpy MLP policy (tanh hidden layers, tanh output scaled to a force limit)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class MLP:
    def __init__(self, sizes, params=None, scale: float = 1.0):
        self.sizes = tuple(int(s) for s in sizes)
        self.scale = float(scale)
        self.params = np.zeros(self.n_params) if params is None else np.asarray(params, dtype=np.float64)
        if self.params.shape != (self.n_params,):
            raise ValueError(f"MLP {self.sizes} needs {self.n_params} parameters, got {self.params.shape}")

    @property
    def n_params(self) -> int:
        return sum((a + 1) * b for a, b in zip(self.sizes[:-1], self.sizes[1:]))

    def layers(self):
        p, out = 0, []
        for a, b in zip(self.sizes[:-1], self.sizes[1:]):
            w = self.params[p:p + a * b].reshape(a, b)
            p += a * b
            out.append((w, self.params[p:p + b]))
            p += b
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, dtype=np.float64)
        for w, b in self.layers():
            h = np.tanh(h @ w + b)
        return self.scale * h

    def save(self, path, **meta) -> None:
        Path(path).write_text(json.dumps({"sizes": self.sizes, "scale": self.scale, **meta,
                                          "params": [round(float(p), 12) for p in self.params]}, indent=1) + "\n")

    @classmethod
    def load(cls, path) -> tuple["MLP", dict]:
        try:
            d = json.loads(Path(path).read_text())
            net = cls(d["sizes"], d["params"], d.get("scale", 1.0))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not a controller weights file ({e})") from None
        return net, {k: v for k, v in d.items() if k not in ("sizes", "params", "scale")}
