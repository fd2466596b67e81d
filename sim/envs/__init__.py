"""The consensus task as PettingZoo and Gymnasium environments (optional extra ``env``).

* :func:`sim.envs.consensus_v0.parallel_env`: a PettingZoo ``ParallelEnv`` over the MuJoCo
  physics of a registered robot (:mod:`sim.robots`), one step per control period;
* :func:`sim.envs.consensus_v0.certified_policy`: the certified distributed controller as a
  decentralised policy, the baseline;
* ``gymnasium.make("lpvctrl/Consensus-v0", robot=..., n_agents=N)``: the whole team as one
  single-agent environment (observations and actions concatenated);
* ``python -m sim.envs.evaluate``: policies over seeds, a table and a plot.

Importing this package loads neither MuJoCo, Gymnasium nor PettingZoo: they load when an
environment is made. The Gymnasium id is registered by :func:`register`, which runs here when
Gymnasium is already imported (``import gymnasium`` then ``import sim.envs``); in any order,
``gymnasium.make("sim.envs.registration:lpvctrl/Consensus-v0", ...)`` imports
:mod:`sim.envs.registration`, which registers it.
"""

from __future__ import annotations

import sys

from .ids import ENV_ID

__all__ = ["ENV_ID", "register"]


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent; imports Gymnasium)."""
    from . import registration  # noqa: F401 - registers on import


if "gymnasium" in sys.modules:  # registering needs Gymnasium; never import it for that
    register()
