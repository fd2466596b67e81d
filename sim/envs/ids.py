"""The Gymnasium id of the consensus environment, in a module of its own so that both the package
(:mod:`sim.envs`) and :mod:`sim.envs.registration` take it from here (neither imports the other back)."""

from __future__ import annotations

__all__ = ["ENV_ID"]

#: the Gymnasium id of the single-agent (whole team) environment
ENV_ID = "lpvctrl/Consensus-v0"
