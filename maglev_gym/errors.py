"""One error hierarchy for the whole project.

Every error that ``maglev_gym``, ``baselines`` or ``training`` raises on bad
input derives from :class:`MaglevGymError`, so a user can catch the project's
errors in one ``except`` clause. Each concrete class also keeps its builtin base
(``ValueError`` for bad values), so code that catches ``ValueError`` still works::

    from maglev_gym.errors import MaglevGymError

    try:
        env.reset(options={"track": {"roughness": 1e9}})
    except MaglevGymError as err:
        print(err)  # names the bad value and the allowed range
"""

from __future__ import annotations

__all__ = ["MaglevGymError"]


class MaglevGymError(Exception):
    """Base class of every error this project raises on bad input or state."""
