"""Table 5: the cost of one ``predict()`` call (package docstring, section 5)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from baselines.report.markdown import fmt_num, md_table
from baselines.report.runner import DT, ReportError
from maglev_gym.scenarios import get_scenario

__all__ = ["predict_cost"]


def predict_cost(policy: Any, calls: int = 2000, repeats: int = 7,
                 scenario: str = "nominal-rough", dt: float = DT) -> dict[str, Any]:
    """Microseconds per ``policy.predict(obs)`` call for one env.

    Observations are recorded from a short closed-loop episode of ``scenario``
    (seed 0) and replayed, with the state passed back as in
    :mod:`maglev_gym.evaluation.rollout`.

    Args:
        policy: The policy.
        calls: Calls per repeat (>= 1).
        repeats: Timed repeats (>= 1); the first call sequence is warmed up once.
        scenario: Scenario the observations come from.
        dt: Control period [s].

    Returns:
        ``{"us_per_call_median", "us_per_call_min", "us_per_call_repeats", "calls",
        "repeats"}``.

    Raises:
        ReportError: ``calls`` or ``repeats`` < 1.
    """
    if calls < 1 or repeats < 1:
        raise ReportError(f"calls = {calls} and repeats = {repeats} must be >= 1")
    import gymnasium as gym

    env = gym.make("MaglevEMS-v0", disable_env_checker=True, dt=dt)
    try:
        obs, _ = env.reset(seed=0, options={"scenario": get_scenario(scenario)})
        trace = []
        state = None
        for k in range(calls):
            o = np.asarray(obs, dtype=np.float64)[None, :]
            trace.append(o)
            a, state = policy.predict(o, state=state, episode_start=np.array([k == 0]))
            obs, _, term, trunc, _ = env.step(np.asarray(a[0], dtype=np.float32))
            if term or trunc:
                obs, _ = env.reset(seed=0)
    finally:
        env.close()
    start = np.ones(1, dtype=bool)
    not_start = np.zeros(1, dtype=bool)

    def once() -> float:
        st = None
        t0 = time.perf_counter()
        for k, o in enumerate(trace):
            _, st = policy.predict(o, state=st, episode_start=start if k == 0 else not_start)
        return (time.perf_counter() - t0) / len(trace) * 1e6

    once()
    times = [once() for _ in range(repeats)]
    return {"us_per_call_median": float(np.median(times)), "us_per_call_min": float(min(times)),
            "us_per_call_repeats": times, "calls": calls, "repeats": repeats}


def format_predict(rows: list[dict[str, Any]]) -> str:
    body = [[r["controller"], fmt_num(r["us_per_call_median"]), fmt_num(r["us_per_call_min"]),
             f"{r['repeats']} x {r['calls']}"] for r in rows]
    return "\n".join([
        "### 5. predict() cost",
        "",
        "Wall time of one `policy.predict(obs, state, episode_start)` call for one env "
        "(`obs` shape `(1, 3)`), replaying recorded observations; median and minimum over "
        "the repeats, on the machine of this run (see the JSON's `config.platform`).",
        "",
        md_table(["controller", "us/call (median)", "us/call (min)", "repeats x calls"], body),
    ])

