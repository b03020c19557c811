"""A saved stable-baselines3 model as a policy of the same interface as the baselines.

A model is saved as ``NAME.zip`` with ``NAME.json`` (and, if it was trained on normalised
observations, ``NAME.obs_norm.npz``) beside it: the algorithm, the env settings
its observations and actions depend on (``env``), the training config, the command, the
commit, and the size and sha256 of the other two files. :func:`save_model` writes the three
files, each atomically; :func:`load_model` (and ``SB3Policy(path)``) checks every one first and
raises :class:`ModelFileError` (a ValueError) naming the broken one. :func:`load_meta` reads
the JSON; ``baselines.evaluate`` applies ``env`` to whatever scenario it evaluates on, so a
policy trained on one scenario runs on any other.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
import zlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.atomic import atomic_write, atomic_write_json, read_checked_zip
from baselines.common import Policy

# Settings that shape the observation or the action: a model must be evaluated with its own.
SPACE_KEYS = (
    "action_type",
    "num_neighbors",
    "num_obstacles_observed",
    "sensing_radius",
    "position_range",
    "residual_range",
    "residual_safety",
    "residual_base",
    "residual_gate",
    "residual_base_obstacles",
    "ctrl_dt",
)
# Settings a model's JSON may record (older ones do) that it does not bring to an evaluation: the
# physics step and the cascade's period are the scenario's and its airframe's (a Crazyflie flies at
# 10 ms whatever the model saw, and the paper's airframe has no control_dt).
NOT_CARRIED = ("sim_dt", "control_dt")


def meta_path(model_path: str) -> str:
    return os.path.splitext(model_path)[0] + ".json"


def norm_path(model_path: str) -> str:
    """The observation-normalisation statistics saved beside a model trained with VecNormalize."""
    return os.path.splitext(model_path)[0] + ".obs_norm.npz"


class ModelFileError(ValueError):
    """A saved model's files are missing, unreadable or do not fit together; the message names the file."""


class ModelFileNotFoundError(ModelFileError, FileNotFoundError):
    """The model's zip or its JSON is missing."""


ALGOS = ("ppo", "sac")
# Entries of an SB3 zip's ``data`` that only one algorithm has: what the zip says it holds.
_ALGO_MARKERS = {"ppo": ("n_epochs", "gae_lambda", "clip_range"), "sac": ("tau", "buffer_size", "target_entropy")}


def file_digest(path: str) -> dict[str, Any]:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return {"sha256": h.hexdigest(), "bytes": os.path.getsize(path)}


def save_model(model: Any, path: str, meta: dict[str, Any], obs_norm: tuple[NDArray, NDArray] | None = None) -> None:
    """Write ``path`` (the SB3 zip), ``NAME.obs_norm.npz`` and ``NAME.json``, each atomically.

    ``meta`` must hold ``algo`` and ``env`` (see :func:`load_meta`) and be JSON-safe. The JSON is
    written last and records the size and sha256 of the other two, so that a load notices a zip
    and a JSON from two different saves (a save interrupted between its files).
    """
    if meta.get("algo") not in ALGOS or not isinstance(meta.get("env"), dict):
        raise ValueError(
            f"meta must hold 'algo' (one of {list(ALGOS)}) and 'env' (a dict), got "
            f"algo={meta.get('algo')!r}, env of type {type(meta.get('env')).__name__}"
        )
    atomic_write(path, model.save)
    norm = norm_path(path)
    if obs_norm is not None:
        mean, var = (np.asarray(a, dtype=np.float64) for a in obs_norm)
        atomic_write(norm, lambda f: np.savez(f, mean=mean, var=var))
    elif os.path.exists(norm):  # an earlier save's statistics do not belong to this model
        os.remove(norm)
    write_meta(path, meta)


def write_meta(model_path: str, meta: dict[str, Any]) -> None:
    """(Re)write the JSON of the model at ``model_path``, atomically, with its files' digests."""
    files = {"model": file_digest(model_path)}
    if os.path.exists(norm_path(model_path)):
        files["obs_norm"] = file_digest(norm_path(model_path))
    atomic_write_json(meta_path(model_path), {**meta, "files": files})


def load_meta(model_path: str) -> dict[str, Any]:
    """The JSON saved beside ``model_path``, checked: an object with ``algo`` and ``env``.

    Raises :class:`ModelFileNotFoundError` (a FileNotFoundError) if the zip or the JSON is
    missing, :class:`ModelFileError` naming the JSON if it does not parse or lacks a part.
    """
    if not os.path.isfile(model_path):
        raise ModelFileNotFoundError(f"no model at {model_path!r}")
    path = meta_path(model_path)
    if not os.path.isfile(path):
        raise ModelFileNotFoundError(f"model {model_path!r} has no {path!r} beside it (its algorithm and env settings)")
    try:
        with open(path, "rb") as f:
            meta = json.loads(f.read().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelFileError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{path}: must hold a JSON object, got {type(meta).__name__}")
    if "algo" not in meta:
        raise ModelFileError(f"{path}: no 'algo' (the algorithm, one of {list(ALGOS)})")
    if meta["algo"] not in ALGOS:
        raise ModelFileError(f"{path}: unknown algo {meta['algo']!r}; valid: {list(ALGOS)}")
    if "env" not in meta:
        raise ModelFileError(f"{path}: no 'env' (the env settings the model's spaces depend on)")
    if not isinstance(meta["env"], dict) or not all(isinstance(k, str) for k in meta["env"]):
        raise ModelFileError(f"{path}: 'env' must be an object of settings, got {meta['env']!r}")
    return meta


def check_model_files(model_path: str) -> tuple[dict[str, Any], tuple[NDArray, NDArray] | None]:
    """Check every file of a saved model without loading it; returns its JSON and observation statistics.

    The zip must be whole (every member's CRC) and an SB3 model of the algorithm its JSON names;
    if the JSON records digests (models saved by :func:`save_model`), the zip and the statistics
    must match them; ``NAME.obs_norm.npz``, if present, must hold exactly ``mean`` and ``var`` of
    the model's observation shape, finite, the variances non-negative. The first broken part
    raises :class:`ModelFileError` naming its file.
    """
    meta = load_meta(model_path)
    data = read_checked_zip(model_path, "data", ("data", "policy.pth"), ModelFileError, "zip", "not an SB3 model")
    held = [a for a, keys in _ALGO_MARKERS.items() if all(k in data for k in keys)]
    if held and meta["algo"] not in held:
        raise ModelFileError(
            f"{meta_path(model_path)}: names algo {meta['algo']!r} but {model_path} holds a {held[0].upper()} model"
        )
    norm = norm_path(model_path)
    obs_norm = _check_obs_norm(norm, data.get("observation_space", {}).get("_shape")) if os.path.exists(norm) else None
    files = meta.get("files", {})
    if not isinstance(files, dict):
        raise ModelFileError(f"{meta_path(model_path)}: 'files' must be an object of digests, got {files!r}")
    for part, path in (("model", model_path), ("obs_norm", norm_path(model_path))):
        if part in files:
            if not os.path.isfile(path):
                raise ModelFileNotFoundError(f"{path}: missing (its JSON {meta_path(model_path)} lists it)")
            if file_digest(path) != files[part]:
                raise ModelFileError(
                    f"{path}: does not match the size and sha256 that {meta_path(model_path)} "
                    "records (files of two different saves?)"
                )
    return meta, obs_norm


def _check_obs_norm(norm: str, shape: Any) -> tuple[NDArray, NDArray]:
    try:
        with np.load(norm, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as e:
        raise ModelFileError(f"{norm}: not a readable .npz ({type(e).__name__}: {e})") from None
    if sorted(arrays) != ["mean", "var"]:
        raise ModelFileError(f"{norm}: holds {sorted(arrays)}; expected exactly ['mean', 'var']")
    for k, a in arrays.items():
        if shape is not None and a.shape != tuple(shape):
            raise ModelFileError(f"{norm}: {k} has shape {a.shape} but the model observes {tuple(shape)}")
        if a.dtype.kind not in "fiu" or not np.all(np.isfinite(a)):
            raise ModelFileError(f"{norm}: {k} must be finite real numbers")
    if np.any(arrays["var"] < 0):
        raise ModelFileError(f"{norm}: var has negative entries")
    return arrays["mean"], arrays["var"]


def load_model(model_path: str) -> tuple[Any, dict[str, Any], tuple[NDArray, NDArray] | None]:
    """``(model, meta, obs_norm)`` of a saved model, every file checked (:func:`check_model_files`)."""
    meta, obs_norm = check_model_files(model_path)
    try:
        model = _algo_class(meta["algo"]).load(model_path, device="cpu")
    except Exception as e:  # whatever SB3 raises on a zip that passed the checks above
        raise ModelFileError(
            f"{model_path}: does not load as a {meta['algo'].upper()} model ({type(e).__name__}: {e})"
        ) from None
    return model, meta, obs_norm


def _algo_class(name: str):
    from stable_baselines3 import PPO, SAC

    algos = {"ppo": PPO, "sac": SAC}
    if name not in algos:
        raise ValueError(f"unknown algorithm {name!r} in the model's JSON; valid: {sorted(algos)}")
    return algos[name]


class SB3Policy(Policy):
    """``act(obs (..., D)) -> (..., A)`` with the model's deterministic action."""

    name = "sb3"

    def __init__(
        self,
        model_or_path: Any,
        env_or_config: Any,
        deterministic: bool = True,
        obs_norm: tuple[NDArray, NDArray] | None = None,
    ):
        super().__init__(env_or_config)
        if isinstance(model_or_path, str):
            self.model, _, saved_norm = load_model(model_or_path)
            self.name = os.path.basename(os.path.splitext(model_or_path)[0])
            if obs_norm is None:
                obs_norm = saved_norm
        else:
            self.model = model_or_path
        self.deterministic = deterministic
        # VecNormalize's observation statistics, applied as it applies them (clip at 10).
        self.obs_norm = None if obs_norm is None else (np.asarray(obs_norm[0]), np.sqrt(np.asarray(obs_norm[1]) + 1e-8))
        want = self.model.observation_space.shape
        # A centralised critic's model (baselines.sb3_critic) observes its agent's entries and then
        # the global state, which only its value function reads: zeros stand in for the state.
        actor = getattr(self.model.policy, "actor_obs_dim", want[0])
        if actor != self.layout.dim:
            raise ValueError(
                f"the model's actor observes ({actor},) but this config gives ({self.layout.dim},): evaluate it "
                f"with its own settings ({', '.join(SPACE_KEYS)})"
            )
        self._state_pad = want[0] - actor

    def act(self, obs: NDArray) -> NDArray[np.float32]:
        obs = np.asarray(obs, dtype=np.float32)
        flat = obs.reshape(-1, obs.shape[-1])
        if self._state_pad:
            flat = np.concatenate([flat, np.zeros((flat.shape[0], self._state_pad), np.float32)], axis=1)
        if self.obs_norm is not None:
            flat = np.clip((flat - self.obs_norm[0]) / self.obs_norm[1], -10.0, 10.0).astype(np.float32)
        actions, _ = self.model.predict(flat, deterministic=self.deterministic)
        return np.asarray(actions, dtype=np.float32).reshape(obs.shape[:-1] + (-1,))
