"""The benchmark protocol, shared by every method: interfaces, registry, rollout, metrics.

* :mod:`~maglev_gym.evaluation.interfaces`: ``Policy`` (SB3's ``predict``),
  ``Diagnoser`` (alarm, isolated sensor, fault type), ``SignalProvider``,
  ``PrivilegedPolicy`` (a reference bound that the rollouts hand the ground truth);
* :mod:`~maglev_gym.evaluation.registry`: policy names, ``<scheme>:`` prefixes
  and file loaders (names and schemes marked as references), filled by packages
  through the ``maglev_gym.policies`` entry-point group (``baselines`` and
  ``training`` are plug-ins, peers);
* :mod:`~maglev_gym.evaluation.rollout`: the one evaluation loop (single and
  native vector env, step observers);
* :mod:`~maglev_gym.evaluation.metrics` and
  :mod:`~maglev_gym.evaluation.classification`: the one definition of every
  control, survival and FDI figure, with 95 % confidence intervals;
* :mod:`~maglev_gym.evaluation.aggregates`: normalised scores between two
  references (``paper`` = 0, ``oracle-ftc`` = 1) and their aggregates over tasks
  (IQM, stratified-bootstrap CIs, probability of improvement, performance profiles);
* :mod:`~maglev_gym.evaluation.chunks`: evaluation in chunks of episodes on any
  sweep backend (serial or Ray, :mod:`maglev_gym.sweeps`), identical to one run;
* :mod:`~maglev_gym.evaluation.evaluate` and
  :mod:`~maglev_gym.evaluation.leaderboard`: the CLIs
  ``python -m maglev_gym.evaluate`` and ``python -m maglev_gym.leaderboard``.

Nothing here imports a method's package.

The public API is importable from the package itself::

    from maglev_gym.evaluation import evaluate, make_policy, rollout

``rollout`` and ``evaluate`` there are the functions; their modules are
:mod:`maglev_gym.evaluation.rollout` and :mod:`maglev_gym.evaluation.evaluate`
(``from maglev_gym.evaluation.evaluate import main``).
"""

from maglev_gym.evaluation.evaluate import evaluate, evaluate_split
from maglev_gym.evaluation.interfaces import (
    NONE,
    NOT_STATED,
    UNKNOWN_TYPE,
    Diagnoser,
    Diagnosis,
    DiagnosisError,
    GroundTruth,
    ObservationError,
    Policy,
    PrivilegedPolicy,
    PrivilegedPolicyError,
    SignalProvider,
    as_diagnosis,
    as_observation,
    is_privileged,
    trained_by,
)
from maglev_gym.evaluation.metrics import MetricsError, aggregate, episode_metrics
from maglev_gym.evaluation.registry import (
    PolicyError,
    is_reference,
    load_plugins,
    make_policy,
    policy_label,
    register_loader,
    register_policy,
    register_scheme,
    registered_policies,
    registered_schemes,
)
from maglev_gym.evaluation.rollout import (
    EpisodeRecord,
    EpisodeSummary,
    RolloutError,
    StepSample,
    rollout,
    rollout_stream,
    rollout_vector,
    run_vector,
)

__all__ = [
    "Policy", "Diagnoser", "SignalProvider", "Diagnosis", "DiagnosisError", "as_diagnosis",
    "NONE", "UNKNOWN_TYPE", "NOT_STATED", "trained_by", "ObservationError", "as_observation",
    "GroundTruth", "PrivilegedPolicy", "PrivilegedPolicyError", "is_privileged",
    "PolicyError", "make_policy", "register_policy", "register_scheme", "register_loader",
    "registered_policies", "registered_schemes", "load_plugins", "policy_label", "is_reference",
    "RolloutError", "EpisodeRecord", "EpisodeSummary", "StepSample", "rollout",
    "rollout_vector", "rollout_stream", "run_vector",
    "MetricsError", "episode_metrics", "aggregate",
    "evaluate", "evaluate_split",
]
