"""Layer 5, the networked closed loop: the N-agent DDE simulator (network), signals (schedules,
switching, disturbances), the one delay buffer, and rerun recordings."""

from lpvctrl.netsim.delaybuffer import DelayBuffer
from lpvctrl.netsim.network import (
    RESULT_FIELDS, DivergenceError, Network, SimResult, check_step, circulant_family,
    controller_for, default_step, load_run, network_patterns, run, run_to_file, simulate, sparse_circulant,
)

__all__ = [
    "DelayBuffer", "RESULT_FIELDS", "DivergenceError", "Network", "SimResult",
    "check_step", "circulant_family", "controller_for", "default_step", "load_run", "network_patterns", "run",
    "run_to_file", "simulate", "sparse_circulant",
]
