"""The policy registry: names, scheme prefixes and file loaders, filled by plug-ins.

A policy spec (what ``--policy`` takes) is resolved in this order:

1. a registered **name** (``"paper"``, ``"paper-ftc"``, ...);
2. a registered **scheme** prefix ``"<scheme>:<rest>"`` (``"ftc:<controller>"``
   from :mod:`baselines`; room for ``"sb3:<zip>"`` and a learned detector's
   scheme from :mod:`training`): the scheme's factory gets ``<rest>``;
3. a **Python factory**: ``"path/to/file.py:factory"`` (the file is imported,
   ``factory`` is looked up in it) or ``"package.module:factory"`` (imported
   from the path); ``factory(env_params, dt)`` must return an object with a
   callable ``predict``;
4. an existing **file**, by its suffix (``.json`` controller files from
   :mod:`baselines`).

The registry itself knows no method. Packages register through the Python
entry-point group :data:`ENTRY_POINT_GROUP` (``maglev_gym.policies``): each
entry point names a callable that is called once, with no arguments, the
first time a name is looked up, and calls :func:`register_policy`,
:func:`register_scheme` and :func:`register_loader`. In a package's
``pyproject.toml``::

    [project.entry-points."maglev_gym.policies"]
    mypkg = "mypkg.registration:register"

A factory is called as ``factory(env_params, dt)`` (a name),
``factory(rest, env_params, dt)`` (a scheme) or ``loader(path, env_params,
dt)`` (a file) and returns a :class:`~maglev_gym.evaluation.interfaces.Policy`.

**References.** A name or scheme registered with ``reference=True`` is a
reference bound, not a method (e.g. ``oracle-ftc``, which reads the ground
truth): :func:`is_reference` tells, the leaderboard lists references in rows of
their own and never ranks them. Only a reference may build a privileged policy
(:class:`~maglev_gym.evaluation.interfaces.PrivilegedPolicy`, one that the
rollouts hand the ground truth): :func:`make_policy` raises
:class:`~maglev_gym.evaluation.interfaces.PrivilegedPolicyError` for a
privileged policy from any other name, scheme or file.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maglev_gym.errors import MaglevGymError
from maglev_gym.evaluation.interfaces import Policy, PrivilegedPolicyError, is_privileged

__all__ = [
    "ENTRY_POINT_GROUP",
    "PolicyError",
    "register_policy",
    "register_scheme",
    "register_loader",
    "registered_policies",
    "registered_schemes",
    "make_policy",
    "policy_label",
    "load_plugins",
    "is_reference",
]

ENTRY_POINT_GROUP = "maglev_gym.policies"


class PolicyError(MaglevGymError, ValueError):
    """Unknown policy spec, unreadable policy file or a bad registration."""


@dataclass(frozen=True)
class _Scheme:
    factory: Callable[..., Policy]
    label: Callable[[str], str] | None
    usage: str


_NAMES: dict[str, Callable[..., Policy]] = {}
_SCHEMES: dict[str, _Scheme] = {}
_LOADERS: dict[str, Callable[..., Policy]] = {}
_REFERENCES: set[str] = set()
"""Names and schemes registered with ``reference=True``."""
_loaded = False
_plugin_errors: dict[str, str] = {}


def _check_key(kind: str, key: Any) -> str:
    if not isinstance(key, str) or not key.strip() or key != key.strip():
        raise PolicyError(f"{kind} must be a non-empty string without outer spaces, got {key!r}")
    return key


def _put(table: dict, kind: str, key: str, value: Any, same: Any, overwrite: bool) -> None:
    old = table.get(key)
    if old is not None and same(old) is not same(value) and not overwrite:
        raise PolicyError(f"{kind} {key!r} is already registered; pass overwrite=True")
    table[key] = value


def register_policy(name: str, factory: Callable[..., Policy], *, overwrite: bool = False,
                    reference: bool = False) -> None:
    """Register ``factory(env_params, dt) -> Policy`` under ``name``.

    ``reference=True``: a reference bound, which may be privileged (module docstring).

    Raises:
        PolicyError: bad name (empty, or containing ``":"``, which marks a
            scheme) or factory, or a clash (re-registering the very same factory
            is a no-op).
    """
    _check_key("policy name", name)
    if ":" in name:
        raise PolicyError(f"policy name {name!r} may not contain ':' (that marks a scheme)")
    if not callable(factory):
        raise PolicyError(f"factory for policy {name!r} must be callable, got {factory!r}")
    _put(_NAMES, "policy", name, factory, lambda f: f, overwrite)
    (_REFERENCES.add if reference else _REFERENCES.discard)(name)


def register_scheme(scheme: str, factory: Callable[..., Policy], *,
                    label: Callable[[str], str] | None = None, usage: str = "",
                    overwrite: bool = False, reference: bool = False) -> None:
    """Register the prefix ``"<scheme>:"``: ``factory(rest, env_params, dt) -> Policy``.

    Args:
        scheme: Prefix without the colon, e.g. ``"ftc"``, ``"sb3"``.
        factory: Builds the policy from the text after the colon.
        label: ``label(rest) -> display label`` (default ``"<scheme>:<rest>"``).
        usage: One line shown in errors and ``--help``, e.g.
            ``"ftc:<controller JSON>[@<thresholds JSON>]"``.
        reference: The scheme's policies are reference bounds (module docstring).
    """
    _check_key("scheme", scheme)
    if ":" in scheme:
        raise PolicyError(f"scheme {scheme!r}: give it without the colon")
    if not callable(factory):
        raise PolicyError(f"factory for scheme {scheme!r} must be callable, got {factory!r}")
    _put(_SCHEMES, "scheme", scheme, _Scheme(factory, label, usage or f"{scheme}:<spec>"),
         lambda s: s.factory, overwrite)
    (_REFERENCES.add if reference else _REFERENCES.discard)(scheme)


def register_loader(suffix: str, loader: Callable[..., Policy], *,
                    overwrite: bool = False) -> None:
    """Register ``loader(path, env_params, dt) -> Policy`` for files named ``*<suffix>``."""
    _check_key("suffix", suffix)
    if not suffix.startswith("."):
        raise PolicyError(f"suffix {suffix!r} must start with '.'")
    _put(_LOADERS, "loader for", suffix.lower(), loader, lambda f: f, overwrite)


def load_plugins(reload: bool = False) -> dict[str, str]:
    """Call every entry point of :data:`ENTRY_POINT_GROUP` once (again with ``reload``).

    Returns:
        ``{entry point name: error}`` for plug-ins that failed to load (they are
        reported in lookup errors, not raised, so one broken plug-in does not
        hide the others).
    """
    global _loaded
    if _loaded and not reload:
        return dict(_plugin_errors)
    _loaded = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()()
        except Exception as exc:  # a plug-in's own failure, reported on lookup
            _plugin_errors[ep.name] = f"{type(exc).__name__}: {exc}"
        else:
            _plugin_errors.pop(ep.name, None)
    return dict(_plugin_errors)


def registered_policies() -> list[str]:
    """Registered names (after loading the plug-ins)."""
    load_plugins()
    return sorted(_NAMES)


def registered_schemes() -> dict[str, str]:
    """``{scheme: usage}`` of the registered schemes."""
    load_plugins()
    return {k: v.usage for k, v in sorted(_SCHEMES.items())}


def _known() -> str:
    parts = [f"names {sorted(_NAMES)}"]
    if _SCHEMES:
        parts.append("schemes " + ", ".join(repr(s.usage) for s in _SCHEMES.values()))
    parts.append("Python factories '<file.py>:<factory>', '<module>:<factory>'")
    if _LOADERS:
        parts.append("files " + ", ".join(f"*{k}" for k in sorted(_LOADERS)))
    msg = "; ".join(parts)
    if _plugin_errors:
        msg += f"; plug-ins that failed to load: {_plugin_errors}"
    return msg


def _split(key: str) -> tuple[str, str] | None:
    scheme, sep, rest = key.partition(":")
    if sep and scheme in _SCHEMES:
        return scheme, rest
    return None


def is_reference(spec: str | Path) -> bool:
    """Whether ``spec`` names a reference bound (a name or scheme registered with
    ``reference=True``)."""
    load_plugins()
    key = str(spec)
    if key in _NAMES:
        return key in _REFERENCES
    split = _split(key)
    return split is not None and split[0] in _REFERENCES
_MODULE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


def _factory_spec(key: str) -> tuple[str, str] | None:
    """``(file or module, factory name)`` of ``"<file.py>:<factory>"`` /
    ``"<module>:<factory>"``; ``None`` if ``key`` is neither."""
    where, sep, name = key.rpartition(":")
    if not sep or not where:
        return None
    if where.lower().endswith(".py") or _MODULE.match(where):
        return where, name
    return None


def _load_factory(where: str, name: str) -> Callable[..., Any]:
    """The callable ``name`` of the Python file or module ``where`` (typed errors)."""
    if where.lower().endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise PolicyError(f"policy file {where!r} does not exist (spec "
                              f"'{where}:{name}'; cwd {Path.cwd()})")
        mod_name = f"_maglev_gym_policy_{abs(hash(str(path.resolve())))}"
        spec = importlib.util.spec_from_file_location(mod_name, path)
        if spec is None or spec.loader is None:
            raise PolicyError(f"policy file {where!r} cannot be imported as Python")
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            sys.modules.pop(mod_name, None)
            raise PolicyError(f"policy file {where!r} failed to import: "
                              f"{type(exc).__name__}: {exc}") from exc
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise PolicyError(f"policy module {where!r} cannot be imported: {exc}") from exc
    if not name.isidentifier():
        raise PolicyError(f"policy {where}:{name}: factory name {name!r} is not a Python name")
    factory = getattr(module, name, None)
    if factory is None:
        public = sorted(k for k, v in vars(module).items()
                        if callable(v) and not k.startswith("_"))
        raise PolicyError(f"policy {where}:{name}: {where!r} has no {name!r}; "
                          f"its callables: {public}")
    if not callable(factory):
        raise PolicyError(f"policy {where}:{name}: {name!r} is a {type(factory).__name__}, "
                          "not a callable factory(env_params, dt) -> Policy")
    return factory


def _checked(key: str, policy: Any) -> Policy:
    """``policy`` if it has a callable ``predict``; else a :class:`PolicyError`."""
    if not callable(getattr(policy, "predict", None)):
        raise PolicyError(f"policy {key!r}: the factory returned {type(policy).__name__} "
                          f"{policy!r:.80}, which has no callable predict(observation, state, "
                          "episode_start, deterministic)")
    return policy


def make_policy(spec: str | Path, env_params: Any = None, dt: float = 1e-3) -> Policy:
    """Build a policy (:func:`_build`); only a reference may be privileged.

    Raises:
        PolicyError: see :func:`_build`.
        PrivilegedPolicyError: a privileged policy from a spec that is not a reference.
    """
    policy = _build(spec, env_params, dt)
    if is_privileged(policy) and not is_reference(spec):
        raise PrivilegedPolicyError(
            f"policy {str(spec)!r} declares itself privileged (it would read the ground "
            "truth) but is not registered as a reference (register_policy/register_scheme "
            "with reference=True); only references may see the ground truth")
    return policy


def _build(spec: str | Path, env_params: Any = None, dt: float = 1e-3) -> Policy:
    """Build a policy from a name, ``<scheme>:<rest>`` or a file (module docstring).

    Args:
        spec: The policy spec.
        env_params: Plant parameters the method is built for
            (:class:`~maglev_gym.params.EMSParams`; ``None`` nominal).
        dt: Control period [s] (the env's ``dt``).

    Raises:
        PolicyError: unknown spec, a file of a kind nothing loads, or a
            factory's own error (its message included).
    """
    load_plugins()
    key = str(spec)
    try:
        if key in _NAMES:
            return _checked(key, _NAMES[key](env_params, dt))
        split = _split(key)
        if split is not None:
            scheme, rest = split
            if not rest.strip():
                raise PolicyError(f"policy {key!r}: expected {_SCHEMES[scheme].usage!r}")
            return _SCHEMES[scheme].factory(rest, env_params, dt)
        fspec = _factory_spec(key)
        if fspec is not None:
            factory = _load_factory(*fspec)
            try:
                policy = factory(env_params, dt)
            except TypeError as exc:
                raise PolicyError(f"policy {key!r}: calling factory(env_params, dt) failed: "
                                  f"{exc}") from exc
            return _checked(key, policy)
        path = Path(key)
        if path.is_file():
            loader = _LOADERS.get(path.suffix.lower())
            if loader is None:
                hint = ""
                if path.suffix.lower() == ".py":
                    hint = (f" A Python file needs its factory named: '{key}:<factory>', "
                            "where factory(env_params, dt) returns the policy.")
                if path.suffix.lower() == ".zip":
                    hint = (" It looks like a stable-baselines3 model: give it as "
                            f"'sb3:{key}'" + ("" if "sb3" in _SCHEMES else
                                              " (needs the training package, "
                                              "pip install -e '.[train]')") + ".")
                raise PolicyError(
                    f"policy file {key!r}: no loader for "
                    f"{path.suffix or 'files without a suffix'!r}."
                    f"{hint} Known: {_known()}")
            return loader(path, env_params, dt)
    except PolicyError:
        raise
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise PolicyError(f"cannot build policy {key!r}: {exc}") from exc
    if key.lower().endswith(".py"):
        raise PolicyError(f"policy file {key!r} does not exist (cwd {Path.cwd()}); a Python "
                          f"policy is given as '<file.py>:<factory>'")
    raise PolicyError(f"unknown policy {key!r}; known: {_known()}")


def policy_label(spec: str | Path) -> str:
    """Short display label: the name; a scheme's label; a file's stem."""
    load_plugins()
    key = str(spec)
    if key in _NAMES:
        return key
    split = _split(key)
    if split is not None:
        scheme, rest = split
        lab = _SCHEMES[scheme].label
        return lab(rest) if lab is not None else key
    fspec = _factory_spec(key)
    if fspec is not None:
        where, name = fspec
        return f"{Path(where).stem if where.lower().endswith('.py') else where}:{name}"
    return Path(key).stem
