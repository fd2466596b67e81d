"""Registers ``lpvctrl/Consensus-v0`` with Gymnasium on import (this module imports Gymnasium),
so that ``gymnasium.make("sim.envs.registration:lpvctrl/Consensus-v0", ...)`` works whatever was
imported before."""

from __future__ import annotations

import gymnasium

from .ids import ENV_ID

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="sim.envs.consensus_v0:gym_env")
