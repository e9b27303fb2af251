"""The leaderboard's figure columns, shared by its Markdown table, the results page and the
HTML page (:mod:`~maglev_gym.evaluation.leaderboard`, :mod:`~maglev_gym.evaluation.results`,
:mod:`~maglev_gym.evaluation.html`)."""

from __future__ import annotations

__all__ = ["COLUMNS"]

COLUMNS: tuple[tuple[str, str, float], ...] = (
    ("survived", "survived", 1.0),
    ("episode_return", "return", 1.0),
    ("zddot_rms", "zddot_rms [m/s²]", 1.0),
    ("gap_peak", "gap_peak [mm]", 1e3),
    ("u_peak", "u_peak [V]", 1.0),
    ("detection_delay", "delay [ms]", 1e3),
    ("false_alarms", "false alarms / episode", 1.0),
    ("isolation_correct", "isolation correct", 1.0),
    ("detection_rate", "detection rate (steps)", 1.0),
    ("false_alarm_rate", "false-alarm rate (steps)", 1.0),
    ("correct_diagnosis_rate", "correct diagnosis (steps)", 1.0),
)
"""``(key, column head, display scale)`` of the table, in order."""
