"""A trained SB3 network behind the benchmark's ``predict()``, and how it is saved and loaded.

:class:`SB3Policy` takes the env's raw observations: it runs the policy's own
:class:`~training.rl.pipeline.Pipeline` (features, the baseline it corrects, per-env
state), normalises the features with the training run's ``VecNormalize`` statistics
and maps the network's deterministic action back to an env action.

A policy directory (what training writes as ``best/`` and what ships under
``training/rl/models/<name>/``) holds:

* ``policy.pth``: the SB3 policy's ``state_dict`` (tensors only), loaded with
  ``torch.load(weights_only=True)``: nothing is unpickled;
* ``model.json``: the algorithm, feature count and ``policy_kwargs`` (plain JSON)
  that rebuild the network before the weights are loaded;
* ``normalize.json``: the observation mean and variance, ``clip_obs`` and
  ``epsilon`` of ``VecNormalize`` (plain arrays);
* ``pipeline.json``: the :class:`~training.rl.pipeline.PipelineConfig`;
* ``model.zip``: the SB3 zip, for SB3 users (``PPO.load``). It is a pickle:
  :func:`load_sb3_zip` (the ``sb3:<zip>`` scheme) executes it; :func:`load_policy_dir`
  never reads it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from maglev_gym.errors import MaglevGymError
from maglev_gym.evaluation.interfaces import as_observation
from maglev_gym.io import atomic_path, read_json_object, write_json
from training.rl.algorithms import ALGORITHMS, ALGOS
from training.rl.pipeline import Pipeline, PipelineConfig

__all__ = ["SB3Policy", "PolicyLoadError", "ALGOS", "ACTIVATIONS", "save_policy_dir",
           "load_policy_dir", "load_sb3_zip", "policy_kwargs_from_json"]

ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}
"""Activation names usable in ``model.json``."""


class PolicyLoadError(MaglevGymError, ValueError):
    """A policy directory or zip that cannot be loaded (names the file and the problem)."""


def policy_kwargs_from_json(d: dict[str, Any]) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` from their JSON form (activation by name).

    Raises:
        PolicyLoadError: unknown activation.
    """
    out = dict(d)
    act = out.pop("activation", None)
    if act is not None:
        if act not in ACTIVATIONS:
            raise PolicyLoadError(f"activation {act!r} unknown; allowed: {sorted(ACTIVATIONS)}")
        out["activation_fn"] = ACTIVATIONS[act]
    return out


def _build_network(algo: str, n_features: int, policy_kwargs: dict[str, Any]):
    """An untrained SB3 policy network of ``algo`` for ``n_features`` inputs (CPU, eval)."""
    cls = ALGORITHMS[algo].policy_class()
    obs_space = spaces.Box(-5.0, 5.0, shape=(n_features,), dtype=np.float32)
    act_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    net = cls(obs_space, act_space, lambda _: 0.0, **policy_kwargs_from_json(policy_kwargs))
    return net.to("cpu").eval()


class SB3Policy:
    """A trained network with its pipeline (:class:`~maglev_gym.evaluation.Policy`).

    Args:
        network: An SB3 policy (``ActorCriticPolicy``, ``SACPolicy``, ``TD3Policy``).
        config: Its :class:`PipelineConfig`.
        obs_mean, obs_var: ``VecNormalize`` feature statistics (``None``: no
            normalisation).
        clip_obs: ``VecNormalize``'s clip of the normalised features.
        epsilon: ``VecNormalize``'s epsilon.
        params: Plant parameters for the baseline (``None`` nominal).
        name: Label for errors and cards.

    ``predict`` keeps per-env state in the pipeline (``state`` is that pipeline's
    state token; ``episode_start`` resets rows), like the classical controllers.
    The loaders (:func:`load_policy_dir`, :func:`load_sb3_zip`) return, for a residual
    on a diagnosing baseline (``paper-ftc``), a subclass that is a
    :class:`~maglev_gym.evaluation.Diagnoser` too (the baseline's diagnosis).
    """

    def __init__(self, network: Any, config: PipelineConfig, obs_mean: np.ndarray | None = None,
                 obs_var: np.ndarray | None = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8, params: Any = None, name: str = "") -> None:
        self.network = network
        self.config = config
        self.pipeline = Pipeline(config, params)
        n = config.n_features
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        for what, a in (("obs_mean", self.obs_mean), ("obs_var", self.obs_var)):
            if a is not None and a.shape != (n,):
                raise PolicyLoadError(f"{name or 'policy'}: {what} has shape {a.shape}, the "
                                      f"pipeline makes {n} features")
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.name = name
        self.trained_by = "not stated"  # what produced the weights; the loaders set it
        self.card: dict[str, Any] | None = None  # the model card (what trained it), if shipped

    def reset(self) -> None:
        """Forget every env's state (the next batch starts afresh)."""
        self.pipeline.n = 0

    def normalise(self, feats: np.ndarray) -> np.ndarray:
        """``VecNormalize``'s observation transform, from the stored arrays."""
        if self.obs_mean is None:
            return feats
        z = (feats - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs)

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, Any]:
        """Env action for raw observations ``(n_envs, n_sensors)`` or ``(n_sensors,)``.

        Raises:
            ObservationError: not real numbers
                (:func:`maglev_gym.evaluation.interfaces.as_observation`).
        """
        obs = as_observation(observation)
        single = obs.ndim == 1
        obs2 = obs[None] if single else obs
        feats = self.pipeline.observe(obs2, episode_start)
        x = self.normalise(feats).astype(np.float32)
        a, _ = self.network.predict(x, deterministic=deterministic)  # SB3's public predict
        act = self.pipeline.act(a)
        return (act[0] if single else act), self.pipeline

    def __repr__(self) -> str:
        return f"SB3Policy({self.name!r}, residual={self.config.residual!r})"


class _DiagnosingSB3Policy(SB3Policy):
    """An :class:`SB3Policy` whose baseline diagnoses (so ``isinstance(p, Diagnoser)``)."""

    def diagnosis(self, state: Any = None):
        """The baseline's diagnosis of the last step."""
        return self.pipeline.baseline.diagnosis(self.pipeline.base_state)


def _make(network, config, norm, params, name) -> SB3Policy:
    cls = SB3Policy
    if config.residual is not None:
        probe = Pipeline(config, params).baseline
        if hasattr(probe, "diagnosis"):
            cls = _DiagnosingSB3Policy
    if norm is None:
        return cls(network, config, params=params, name=name)
    return cls(network, config, norm["mean"], norm["var"], norm["clip_obs"], norm["epsilon"],
               params=params, name=name)


def save_policy_dir(path: str | Path, model: Any, config: PipelineConfig, algo: str,
                    policy_kwargs: dict[str, Any], vecnormalize: Any = None,
                    extra: dict[str, Any] | None = None, zip_too: bool = True) -> Path:
    """Write a policy directory (module docstring) atomically, file by file.

    Args:
        path: The directory.
        model: The SB3 model.
        config: Its pipeline.
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        policy_kwargs: JSON form of the ``policy_kwargs`` (activation by name).
        vecnormalize: The training ``VecNormalize`` (``None``: none).
        extra: More entries for ``model.json`` (e.g. the eval figures).
        zip_too: Also write ``model.zip``.
    """
    if algo not in ALGOS:
        raise PolicyLoadError(f"algo {algo!r} unknown; allowed: {list(ALGOS)}")
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "policy.pth") as tmp:
        torch.save(model.policy.state_dict(), tmp)
    write_json({"algo": algo, "n_features": config.n_features, "policy_kwargs": policy_kwargs,
                **(extra or {})}, out / "model.json")
    write_json(config.to_dict(), out / "pipeline.json")
    if vecnormalize is not None and vecnormalize.norm_obs:
        rms = vecnormalize.obs_rms
        write_json({"mean": np.asarray(rms.mean).tolist(), "var": np.asarray(rms.var).tolist(),
                    "count": float(rms.count), "clip_obs": float(vecnormalize.clip_obs),
                    "epsilon": float(vecnormalize.epsilon)}, out / "normalize.json")
    if zip_too:
        with atomic_path(out / "model.zip", suffix=".zip") as tmp:
            model.save(tmp)
    return out


def _read_norm(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    d = read_json_object(path, "normalisation statistics", PolicyLoadError)
    try:
        return {"mean": np.asarray(d["mean"], dtype=np.float64),
                "var": np.asarray(d["var"], dtype=np.float64),
                "clip_obs": float(d["clip_obs"]), "epsilon": float(d["epsilon"])}
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyLoadError(f"{path}: expected mean, var, clip_obs, epsilon ({exc})") from exc


def load_policy_dir(path: str | Path, params: Any = None, dt: float = 1e-3) -> SB3Policy:
    """The safe path: rebuild the network from ``model.json``, load ``policy.pth`` as
    weights only, the statistics from ``normalize.json``. Never reads ``model.zip``.

    Raises:
        PolicyLoadError: a missing or malformed file, or a ``dt`` the policy was not
            trained for.
    """
    d = Path(path)
    for f in ("policy.pth", "model.json", "pipeline.json"):
        if not (d / f).is_file():
            raise PolicyLoadError(f"policy directory {str(d)!r} has no {f}")
    meta = read_json_object(d / "model.json", "model description", PolicyLoadError)
    algo = meta.get("algo")
    if algo not in ALGOS:
        raise PolicyLoadError(f"{d / 'model.json'}: algo {algo!r}; allowed: {list(ALGOS)}")
    config = PipelineConfig.from_dict(read_json_object(d / "pipeline.json", "pipeline",
                                                       PolicyLoadError))
    if abs(config.dt - dt) > 1e-12:
        raise PolicyLoadError(f"{d.name}: trained at dt = {config.dt}, asked for dt = {dt}")
    if int(meta.get("n_features", -1)) != config.n_features:
        raise PolicyLoadError(f"{d / 'model.json'}: n_features {meta.get('n_features')} != "
                              f"the pipeline's {config.n_features}")
    net = _build_network(algo, config.n_features, dict(meta.get("policy_kwargs", {})))
    try:
        state = torch.load(d / "policy.pth", map_location="cpu", weights_only=True)
        net.load_state_dict(state)
    except (RuntimeError, OSError, ValueError, KeyError) as exc:
        raise PolicyLoadError(f"{d / 'policy.pth'}: cannot load the weights ({exc})") from exc
    pol = _make(net, config, _read_norm(d / "normalize.json"), params, d.name)
    pol.trained_by = _trained_by(d, meta)
    card = d / "card.json"
    if card.is_file():
        full = read_json_object(card, "model card", PolicyLoadError)
        pol.card = {k: full[k] for k in ("name", "algo", "trained_by", "command", "seed",
                                         "versions", "timesteps_trained", "train_wall_s",
                                         "pipeline")
                    if k in full}
    return pol


def _trained_by(d: Path, meta: dict[str, Any]) -> str:
    """The card's ``trained_by`` (a shipped model), else the algorithm and the env steps
    of the kept network from ``model.json`` (a training run's directory)."""
    card = d / "card.json"
    if card.is_file():
        text = read_json_object(card, "model card", PolicyLoadError).get("trained_by")
        if isinstance(text, str) and text.strip():
            return text
    steps = meta.get("timesteps")
    return f"{str(meta['algo']).upper()}" + (f", {int(steps):,} env steps" if steps else "")


def load_sb3_zip(path: str | Path, params: Any = None, dt: float = 1e-3) -> Any:
    """Load an SB3 zip (**unpickles it: runs code from the file**).

    With a ``pipeline.json`` beside the zip (a policy directory), the model runs
    behind that pipeline and the ``normalize.json`` statistics; without one it is
    the plain SB3 model (its ``predict`` on the raw observation). The algorithm is
    ``model.json``'s, else tried in the order PPO, SAC, TD3.

    Raises:
        PolicyLoadError: no such file, or no algorithm loads it.
    """
    z = Path(path)
    if not z.is_file():
        raise PolicyLoadError(f"SB3 zip {str(z)!r} does not exist")
    meta_path = z.parent / "model.json"
    algos = list(ALGOS)
    if meta_path.is_file():
        algo = json.loads(meta_path.read_text()).get("algo")
        if algo in ALGOS:
            algos = [algo]
    model, errors = None, []
    for a in algos:
        try:
            model = ALGORITHMS[a].model_class().load(z, device="cpu")
            break
        except Exception as exc:  # SB3 raises many kinds for a zip of another algorithm
            errors.append(f"{a}: {type(exc).__name__}: {exc}")
    if model is None:
        raise PolicyLoadError(f"{z}: no algorithm of {algos} loads it ({'; '.join(errors)})")
    pipe = z.parent / "pipeline.json"
    if not pipe.is_file():
        return model
    config = PipelineConfig.from_dict(json.loads(pipe.read_text()))
    model.policy.eval()
    return _make(model.policy, config, _read_norm(z.parent / "normalize.json"), params, z.stem)
