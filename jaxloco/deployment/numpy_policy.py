"""Numpy-only policy runner for the robot side: no JAX import, reads ``policy.npz``.

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    policy = NumpyPolicy.load("policies/h1_flat.npz")
    action = policy.act(obs)                 # obs laid out as policy.obs_layout
    q_target = policy.joint_targets(action)  # default pose + action_scale * action
    tau = policy.pd_torque(q_target, q, qd)  # if the robot side runs the PD loop itself

The file is self-describing: observation layout and order, joint order, default pose,
action scale, PD gains, effort limits, control and physics periods all travel with it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT_VERSION = 2
"""2: the robot (name, base body, spawn height) and the task's terminations travel with the file."""


class PolicyFileError(ValueError):
    """policy.npz is missing, corrupt, or not a jaxloco policy of a known format."""


@dataclass(frozen=True)
class NumpyPolicy:
    weights: list[tuple[np.ndarray, np.ndarray]]
    obs_mean: np.ndarray
    obs_std: np.ndarray
    obs_clip: float
    meta: dict

    @classmethod
    def load(cls, path: str | Path) -> "NumpyPolicy":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {k: f[k] for k in f.files}
        except FileNotFoundError:
            raise PolicyFileError(f"no policy file at {path}") from None
        except Exception as err:  # zipfile / numpy errors on a corrupt file
            raise PolicyFileError(f"{path} is not a readable .npz policy: {err}") from None
        if "meta" not in data:
            raise PolicyFileError(f"{path} has no 'meta' entry: not a jaxloco policy")
        meta = json.loads(str(data["meta"]))
        if meta.get("format_version") != FORMAT_VERSION:
            raise PolicyFileError(f"{path}: format_version {meta.get('format_version')} is not "
                                  f"{FORMAT_VERSION}")
        layers = []
        for i in range(meta["num_layers"]):
            layers.append((data[f"actor/w{i}"].astype(np.float32),
                           data[f"actor/b{i}"].astype(np.float32)))
        obs_size = sum(n for _, n in meta["obs_layout"])
        if layers[0][0].shape[0] != obs_size or data["obs_mean"].shape != (obs_size,):
            raise PolicyFileError(f"{path}: network input {layers[0][0].shape[0]} does not match "
                                  f"the observation layout ({obs_size})")
        std = np.sqrt(data["obs_var"].astype(np.float32) + 1e-8)
        return cls(weights=layers, obs_mean=data["obs_mean"].astype(np.float32), obs_std=std,
                   obs_clip=float(meta["obs_clip"]), meta=meta)

    @property
    def obs_layout(self) -> list[tuple[str, int]]:
        return [tuple(x) for x in self.meta["obs_layout"]]

    @property
    def joint_names(self) -> list[str]:
        return list(self.meta["joint_names"])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action. obs: [..., D] in ``obs_layout`` order -> [..., A]."""
        x = np.clip((np.asarray(obs, np.float32) - self.obs_mean) / self.obs_std,
                    -self.obs_clip, self.obs_clip)
        for i, (w, b) in enumerate(self.weights):
            x = x @ w + b
            if i < len(self.weights) - 1:
                x = np.where(x > 0, x, np.expm1(np.minimum(x, 0)))  # ELU
        return x

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """PD position targets [..., A] in ``joint_names`` order."""
        return np.asarray(self.meta["default_pose"], np.float32) + self.meta["action_scale"] * action

    def pd_torque(self, target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Clipped PD torque with the gains the policy was trained with."""
        kp, kd = np.asarray(self.meta["kp"]), np.asarray(self.meta["kd"])
        limit = np.asarray(self.meta["effort_limit"])
        return np.clip(kp * (target - q) - kd * qd, -limit, limit)
