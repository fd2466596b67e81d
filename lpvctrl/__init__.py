"""lpvctrl: certified distributed LPV output-feedback control with delay and switching topology.

Implements (and corrects, see the spec's §4.5) Zakwan & Ahmed, Int. J. Control (2020).
Public names are listed explicitly; the submodules ``patterns``, ``signals`` and ``netsim`` are
public as namespaces, the others are private unless their names are re-exported here.
"""

from . import netsim, patterns, signals
from .api import certify_controller, examples_table
from .atomic import atomic_output, save_figure, write_json_atomic
from .cache import cache_key, cached_synthesis
from .certificate import Certificate, Check, certify
from .controller import CONTROLLER_FORMAT, GAIN_KEYS, Controller, load_controller
from .delaybuffer import DelayBuffer
from .figures import make_figures
from .lmi.analysis import analyze, analyze_controller, max_delay
from .modal import ClosedLoop, closed_loop, open_loop_delay_system
from .netsim import DivergenceError, Network, SimResult, load_run, run_to_file, simulate
from .patterns import PatternFamily, circulant, normalized_laplacian, ring_family
from .plant import PART_KEYS, AssumptionError, Delay, ParameterBox, Plant
from .plantfile import EXAMPLES, example_path, load_plant, plant_from_dict
from .published import published_controller
from .solvers import CERTIFY_SOLVER, DEFAULT_SOLVER, Infeasible, SolverFailed
from .synth import CertificationError, SynthesisResult, synthesize

__version__ = "0.1.0"

__all__ = [
    "AssumptionError", "CERTIFY_SOLVER", "CONTROLLER_FORMAT", "CertificationError", "Certificate", "Check",
    "ClosedLoop", "Controller", "DEFAULT_SOLVER", "Delay", "DelayBuffer", "DivergenceError", "EXAMPLES",
    "GAIN_KEYS", "Infeasible", "Network", "PART_KEYS", "ParameterBox", "PatternFamily", "Plant", "SimResult",
    "SolverFailed", "SynthesisResult", "analyze", "analyze_controller", "atomic_output", "cache_key",
    "cached_synthesis", "certify", "certify_controller", "examples_table", "make_figures", "circulant", "closed_loop", "example_path", "load_controller", "load_plant",
    "load_run", "max_delay", "netsim", "normalized_laplacian", "open_loop_delay_system", "patterns",
    "plant_from_dict", "published_controller", "ring_family", "run_to_file", "save_figure", "signals", "simulate", "synthesize",
    "write_json_atomic",
]
