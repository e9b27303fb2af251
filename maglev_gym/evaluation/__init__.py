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
"""

from maglev_gym.evaluation.evaluate import evaluate  # noqa: E402
from maglev_gym.evaluation.registry import make_policy, register_policy  # noqa: E402
from maglev_gym.evaluation.rollout import rollout, rollout_vector  # noqa: E402

__all__ = ["make_policy", "register_policy", "rollout", "rollout_vector", "evaluate"]
