"""Numpy-only policy runner for the robot side: no JAX import, reads ``policy.npz``.

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    policy = NumpyPolicy.load("policies/h1_flat.npz")
    action = policy.act(obs)                 # obs laid out as policy.obs_layout
    q_target = policy.joint_targets(action)  # default pose + action_scale * action
    # a hierarchical task policy first composes its joint action with its walker's:
    #   joint_action = policy.compose(action, proprioception_parts); then joint_targets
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
    obs_var: np.ndarray
    obs_clip: float
    meta: dict
    walker: "NumpyPolicy | None" = None
    """A hierarchical task policy's frozen walking policy (``compose``); None otherwise."""

    @classmethod
    def load(cls, path: str | Path) -> "NumpyPolicy":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {k: f[k] for k in f.files}
        except FileNotFoundError:
            raise PolicyFileError(f"no policy file at {path}") from None
        except Exception as err:  # zipfile / numpy errors on a corrupt file
            # numpy's message on a file that is no .npz suggests allow_pickle: not ours to offer
            why = "not a zip archive" if "pickle" in str(err) else err
            raise PolicyFileError(f"{path} is not a readable .npz policy: {why}") from None
        if "meta" not in data:
            raise PolicyFileError(f"{path} has no 'meta' entry: not a jaxloco policy")
        meta = json.loads(str(data["meta"]))
        if meta.get("format_version") != FORMAT_VERSION:
            raise PolicyFileError(f"{path}: format_version {meta.get('format_version')} is not "
                                  f"{FORMAT_VERSION}")
        walker = None
        if meta.get("hierarchy") is not None:
            walker = cls._from_arrays(data, meta["hierarchy"]["walker_meta"], "walker/",
                                      f"{path} (its walker)")
        return cls._from_arrays(data, meta, "", str(path), walker)

    @classmethod
    def _from_arrays(cls, data: dict, meta: dict, prefix: str, where: str,
                     walker: "NumpyPolicy | None" = None) -> "NumpyPolicy":
        try:
            layers = [(data[f"{prefix}actor/w{i}"].astype(np.float32),
                       data[f"{prefix}actor/b{i}"].astype(np.float32))
                      for i in range(meta["num_layers"])]
            mean, var = data[f"{prefix}obs_mean"], data[f"{prefix}obs_var"]
        except KeyError as err:
            raise PolicyFileError(f"{where}: missing array {err}") from None
        obs_size = sum(n for _, n in meta["obs_layout"])
        if layers[0][0].shape[0] != obs_size or mean.shape != (obs_size,):
            raise PolicyFileError(f"{where}: network input {layers[0][0].shape[0]} does not "
                                  f"match the observation layout ({obs_size})")
        return cls(weights=layers, obs_mean=mean.astype(np.float32),
                   obs_var=var.astype(np.float32), obs_clip=float(meta["obs_clip"]),
                   meta=meta, walker=walker)

    @property
    def obs_std(self) -> np.ndarray:
        return np.sqrt(self.obs_var + 1e-8)

    def arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The file's arrays of this policy (weights and normaliser), under ``prefix``."""
        out = {f"{prefix}obs_mean": self.obs_mean, f"{prefix}obs_var": self.obs_var}
        for i, (w, b) in enumerate(self.weights):
            out[f"{prefix}actor/w{i}"], out[f"{prefix}actor/b{i}"] = w, b
        return out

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

    def walker_command(self, action: np.ndarray) -> np.ndarray:
        """A hierarchical policy's velocity command for its walker: clip(scale * a[:3])."""
        h = self.meta["hierarchy"]
        ranges = np.asarray(h["command_ranges"], np.float32)
        return np.clip(np.asarray(h["command_scale"], np.float32) * action[:3], ranges[:, 0],
                       ranges[:, 1])

    def compose(self, action: np.ndarray, walker_parts: dict[str, np.ndarray]) -> np.ndarray:
        """A hierarchical policy's joint action [J]: the walker's action on its observation
        (walker_parts: its layout's parts but the command, e.g. ``base_lin_vel``,
        ``joint_pos`` relative to the default pose, ``last_action`` the last joint action),
        with the task joints' entries set to ``action[3:]``. A policy that is not
        hierarchical returns ``action``."""
        if self.walker is None:
            return action
        parts = {**walker_parts, "command": self.walker_command(action)}
        missing = [n for n, _ in self.walker.obs_layout if n not in parts]
        if missing:
            raise ValueError(f"the walker's observation needs {missing}")
        obs = np.concatenate([np.asarray(parts[n], np.float32).ravel()
                              for n, _ in self.walker.obs_layout])
        full = self.walker.act(obs)
        full[np.asarray(self.meta["hierarchy"]["task_index"])] = action[3:]
        return full

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """PD position targets [..., A] in ``joint_names`` order."""
        default = np.asarray(self.meta["default_pose"], np.float32)
        return default + self.meta["action_scale"] * action

    def pd_torque(self, target: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Clipped PD torque with the gains the policy was trained with."""
        kp, kd = np.asarray(self.meta["kp"]), np.asarray(self.meta["kd"])
        limit = np.asarray(self.meta["effort_limit"])
        return np.clip(kp * (target - q) - kd * qd, -limit, limit)
