"""The false-alarm count of table 3 (package docstring, section 3): ``paper-ftc`` on fresh
fault-free seeds of three tracks."""

from __future__ import annotations

import math
from typing import Any

from baselines.report.markdown import fmt_num, md_table
from baselines.report.runner import NOMINAL_BOTH, Runner


def false_alarm_figures(runner: Runner, fa_seeds: list[int]) -> dict[str, Any]:
    tracks = []
    for sc in ("nominal-rough", "nominal-gradient", NOMINAL_BOTH):
        res, _ = runner.run("paper-ftc", sc, fa_seeds)
        alarms = int(sum(r["false_alarms"] for r in res["per_seed"]))
        episodes = int(sum(r["false_alarms"] > 0 for r in res["per_seed"]))
        seconds = float(sum(r["duration"] for r in res["per_seed"]))
        wrong_iso = int(sum(r["isolation_correct"] is False for r in res["per_seed"]))
        tracks.append({"scenario": res["scenario"], "n_seeds": len(fa_seeds), "alarms": alarms,
                       "episodes_with_alarm": episodes, "episode_seconds": seconds,
                       "isolations": wrong_iso})
    alarms = sum(t["alarms"] for t in tracks)
    seconds = sum(t["episode_seconds"] for t in tracks)
    return {"controller": "paper-ftc", "seeds": [fa_seeds[0], fa_seeds[-1]], "tracks": tracks,
            "alarms": alarms, "episode_seconds": seconds,
            "alarms_per_hour": alarms / seconds * 3600.0 if seconds else math.nan}


def format_false_alarms(fa: dict[str, Any]) -> list[str]:
    """The false-alarm lines of table 3 (after the fault table, without a heading)."""
    fa_body = [[f"`{t['scenario']}`", str(t["n_seeds"]), fmt_num(t["episode_seconds"], 4),
                str(t["alarms"]), str(t["episodes_with_alarm"]), str(t["isolations"])]
               for t in fa["tracks"]]
    fa_body.append(["**total**", str(sum(t["n_seeds"] for t in fa["tracks"])),
                    fmt_num(fa["episode_seconds"], 4), str(fa["alarms"]),
                    str(sum(t["episodes_with_alarm"] for t in fa["tracks"])),
                    str(sum(t["isolations"] for t in fa["tracks"]))])
    rate = (f"0 alarms in {fmt_num(fa['episode_seconds'], 4)} episode-seconds; the resolution of "
            f"this check is one alarm in that time, {fmt_num(3600.0 / fa['episode_seconds'], 3)} "
            "per hour of operation" if fa["alarms"] == 0 else
            f"{fa['alarms']} alarms in {fmt_num(fa['episode_seconds'], 4)} episode-seconds, "
            f"{fmt_num(fa['alarms_per_hour'], 3)} per hour of operation")
    return [
        f"False alarms of `paper-ftc` on fault-free runs, fresh seeds {fa['seeds'][0]}.."
        f"{fa['seeds'][1]} (the thresholds were calibrated on seeds 0-127 and validated on "
        "100000-100127 by `baselines.calibrate_fdi`); an alarm = a rising edge of the "
        "latched alarm, isolations = episodes ending with a sensor isolated:",
        "",
        md_table(["track", "episodes", "episode-seconds", "alarms", "episodes with alarm",
                "isolations"], fa_body),
        "",
        f"Total: {rate}.",
    ]
