"""Tables of sweep timings, rendered from result files (``docs/scaling.md``).

:func:`ray_runs` renders what ``python benchmarks/ray_scaling.py --json`` writes (or a
:mod:`maglev_gym.docs_tables` record of it): one row per chunk size.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ray_runs"]


def ray_runs(data: dict[str, Any]) -> str:
    """Serial against Ray per chunk size, with the run's cold start and load."""
    res = data.get("result", data)
    w = res["workers"]
    lines = [f"{res['episodes']} episodes of {res['duration']:g} s; Ray with {w} worker "
             f"CPU{'s' if w > 1 else ''} on {res.get('cpus')} CPUs; best of {res['rounds']} "
             f"alternating serial / Ray runs per chunk size; load average "
             f"{res['load_before']:.1f} before, {res['load_after']:.1f} after.", "",
             f"| chunk size | tasks | serial [s] | Ray, {w} worker{'s' if w > 1 else ''} [s] | "
             "speed-up | overhead per task [ms] | identical to serial |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | :---: |"]
    for r in res["runs"]:
        lines.append(f"| {r['chunk_size']} | {r['tasks']} | {r['serial_s']:.2f} | "
                     f"{r['ray_s']:.2f} | {r['speedup']:.2f}x | "
                     f"{r['overhead_per_task_ms']:+.1f} | "
                     f"{'yes' if r['identical_to_serial'] else '**no**'} |")
    lines += ["", f"Cold start (not in the table): `ray.init` {res['ray_init_s']:.1f} s, then "
                  f"{res['ray_warmup_s']:.1f} s until every worker had run a chunk; a no-op "
                  f"task's round trip {res['noop_ms_per_task']:.2f} ms."]
    return "\n".join(lines)
