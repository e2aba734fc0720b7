"""One rollout's record: the single object every simulator returns (like python-control's
TimeResponseData), saved to and loaded from ``.npz`` (no pickle)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fuzzyctl.io import atomic_path

_ARRAYS = ("t", "x", "y", "y_m", "u", "z", "adaptive")


@dataclass
class Trajectory:
    """Samples k = 0..K-1 of a closed-loop rollout.

    Attributes:
        t: times (s), shape (K,).
        x: true plant states, shape (K, n).
        y: measured output x_1 + noise, shape (K,).
        y_m: reference, shape (K,).
        u: control applied from t_k on, shape (K,).
        z: the law's error variables z_1..z_n, shape (K, n).
        adaptive: adaptive states (psi_1, thetahat_1, ... or IAFC parameters), shape (K, p).
        success: False when the rollout stopped early; ``message`` says why.
        meta: free-form JSON-serialisable description (example, controller, backend...).
        qpos: MuJoCo runs only: the full generalised position (K, nq), for rendering.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    y_m: np.ndarray
    u: np.ndarray
    z: np.ndarray
    adaptive: np.ndarray
    success: bool = True
    message: str = ""
    meta: dict = field(default_factory=dict)
    qpos: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """Tracking error x_1 - y_m (true output)."""
        return self.x[:, 0] - self.y_m

    def __len__(self) -> int:
        return len(self.t)

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically to ``path`` (.npz): a partial file never appears."""
        path = Path(path)
        arrays = {name: np.asarray(getattr(self, name)) for name in _ARRAYS}
        if self.qpos is not None:
            arrays["qpos"] = np.asarray(self.qpos)
        header = json.dumps({"success": self.success, "message": self.message, "meta": self.meta})
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, header=np.array(header), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Trajectory:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            arrays = {name: data[name] for name in _ARRAYS}
            qpos = data["qpos"] if "qpos" in data.files else None
        return cls(**arrays, success=header["success"], message=header["message"],
                   meta=header["meta"], qpos=qpos)
