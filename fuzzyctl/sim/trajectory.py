"""One rollout's record: the single object every simulator returns (like python-control's
TimeResponseData), saved to and loaded from ``.npz`` (no pickle)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fuzzyctl.core.io import atomic_path

_ARRAYS = ("t", "x", "y", "y_m", "u", "z", "adaptive")
#: MuJoCo runs only (None otherwise): what the physics did at each sample.
_PHYSICS = ("qpos", "contacts", "limits", "actuator_force")


@dataclass
class Trajectory:
    """Samples k = 0..K-1 of a closed-loop rollout.

    Attributes:
        t: times (s), shape (K,).
        x: true plant states, shape (K, n).
        y: measured output x_1 + noise, shape (K,) (a multi-joint run: (K, N), one
            column per joint; x, z and adaptive then hold the joints' columns side by side,
            ``meta["joints"]`` says where: :meth:`joint`).
        y_m: reference, shape (K,) (multi-joint: (K, N)).
        u: control applied from t_k on, shape (K,) (multi-joint: (K, N)).
        z: the law's error variables z_1..z_n, shape (K, n).
        adaptive: adaptive states (psi_1, thetahat_1, ... or IAFC parameters), shape (K, p).
        success: False when the rollout stopped early; ``message`` says why.
        meta: free-form JSON-serialisable description (example, controller, backend...).
        qpos: MuJoCo runs only: the full generalised position (K, nq), for rendering.
        contacts: MuJoCo runs only: contacts (``data.ncon``) during the step from t_k
            (the last sample: at t_K), shape (K,).
        limits: MuJoCo runs only: active joint-limit constraints (``data.nl``) during the
            step from t_k, shape (K,).
        actuator_force: MuJoCo runs only: the force (or torque) the controlled actuator
            applied during the step from t_k (``data.actuator_force``), shape (K,).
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
    contacts: np.ndarray | None = None
    limits: np.ndarray | None = None
    actuator_force: np.ndarray | None = None

    @property
    def joints(self) -> list[dict] | None:
        """A multi-joint run's layout (``meta["joints"]``: each joint's names, columns of
        x / z (``states``) and adaptive, bounds), else None."""
        joints = self.meta.get("joints")
        return joints if isinstance(joints, list) else None

    @property
    def error(self) -> np.ndarray:
        """Tracking error x_1 - y_m (true output); a multi-joint run's has one column per
        joint, q_j - y_m^j."""
        if self.joints is None:
            return self.x[:, 0] - self.y_m
        return self.x[:, [j["states"][0] for j in self.joints]] - self.y_m

    def joint(self, which: int | str) -> Trajectory:
        """Joint ``which`` (index or name) of a multi-joint run as a single-joint
        trajectory: its x^j, y_j, y_m^j, u_j, z^j, adaptive^j and actuator force, the
        run's qpos, contacts and limits, and a meta with the joint's own bounds. A run
        stopped by another joint stops this one early ("stopped_early").

        Raises:
            ValueError: not a multi-joint run, or no such joint (the joints are listed).
        """
        joints = self.joints
        if joints is None:
            raise ValueError("not a multi-joint run (meta has no 'joints')")
        names = [j["joint"] for j in joints]
        if isinstance(which, str):
            if which not in names:
                raise ValueError(f"no joint {which!r} in this run; its joints: {names}")
            which = names.index(which)
        if not 0 <= which < len(joints):
            raise ValueError(f"joint index {which} outside 0..{len(joints) - 1} ({names})")
        entry = joints[which]
        (x0, x1), (a0, a1) = entry["states"], entry["adaptive"]
        meta = {k: v for k, v in self.meta.items() if k not in ("joints", "joint", "actuator")}
        meta |= {k: v for k, v in entry.items() if k not in ("states", "adaptive")}
        stop = self.meta.get("stop")
        if isinstance(stop, dict) and stop.get("joint") not in (None, entry["joint"]):
            meta["stop"] = {"criterion": "stopped_early", "t": stop["t"],
                            "detail": f"the run stopped: {stop.get('detail', '')}"}
        force = self.actuator_force
        return Trajectory(
            t=self.t, x=self.x[:, x0:x1], y=self.y[:, which], y_m=self.y_m[:, which],
            u=self.u[:, which], z=self.z[:, x0:x1], adaptive=self.adaptive[:, a0:a1],
            success=self.success, message=self.message, meta=meta, qpos=self.qpos,
            contacts=self.contacts, limits=self.limits,
            actuator_force=None if force is None else force[:, which])

    def __len__(self) -> int:
        return len(self.t)

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically to ``path`` (.npz): a partial file never appears."""
        path = Path(path)
        arrays = {name: np.asarray(getattr(self, name)) for name in _ARRAYS}
        arrays |= {name: np.asarray(getattr(self, name)) for name in _PHYSICS
                   if getattr(self, name) is not None}
        header = json.dumps({"success": self.success, "message": self.message, "meta": self.meta})
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, header=np.array(header), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Trajectory:
        """Read a trajectory written by :meth:`save`.

        Raises:
            ResultsError: the file is missing, empty, truncated, or not a trajectory; the
                message names it.
        """
        import zipfile
        import zlib

        from fuzzyctl.errors import ResultsError

        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [n for n in ("header", *_ARRAYS) if n not in data.files]
                if missing:
                    raise KeyError(f"no {', '.join(missing)}")
                header = json.loads(str(data["header"]))
                arrays = {name: data[name] for name in _ARRAYS}
                arrays |= {name: data[name] for name in _PHYSICS if name in data.files}
            return cls(**arrays, success=bool(header["success"]),
                       message=str(header["message"]), meta=dict(header["meta"]))
        except FileNotFoundError:
            raise ResultsError(f"no trajectory file {path}") from None
        except (OSError, EOFError, ValueError, KeyError, TypeError, AttributeError,
                zipfile.BadZipFile, zlib.error) as exc:
            why = str(exc.args[0] if isinstance(exc, KeyError) and exc.args else exc)
            why = why.split(". ")[0]  # numpy's advice on pickles does not apply
            raise ResultsError(f"{path} is not a readable trajectory (empty, truncated or "
                               f"not one: {type(exc).__name__}: {why}); run the experiment "
                               "again") from None
