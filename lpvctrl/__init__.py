"""lpvctrl: certified distributed LPV output-feedback control with delay and switching topology.

Implements (and corrects, see the spec's §4.5) Zakwan & Ahmed, Int. J. Control (2020).
Public names are listed explicitly; submodules are private unless named here.
"""

from . import patterns
from .delaybuffer import DelayBuffer
from .controller import CONTROLLER_FORMAT, GAIN_KEYS, Controller, load_controller
from .patterns import PatternFamily, circulant, normalized_laplacian, ring_family
from .plant import PART_KEYS, AssumptionError, Delay, ParameterBox, Plant
from .plantfile import EXAMPLES, example_path, load_plant, plant_from_dict
from .published import published_controller

__version__ = "0.1.0"

__all__ = [
    "AssumptionError", "CONTROLLER_FORMAT", "Controller", "Delay", "DelayBuffer", "EXAMPLES", "GAIN_KEYS", "PART_KEYS",
    "ParameterBox", "PatternFamily", "Plant", "circulant", "example_path", "load_controller", "load_plant",
    "normalized_laplacian", "patterns", "plant_from_dict", "published_controller", "ring_family",
]
