"""Layer 1, the data every later layer shares: plants and plant files, pattern families, modal
closed loops and controllers. Imports nothing else from lpvctrl but :mod:`lpvctrl.atomic` and
:mod:`lpvctrl.options`."""

from lpvctrl.model.controller import CONTROLLER_FORMAT, GAIN_KEYS, Controller, load_controller
from lpvctrl.model.modal import ClosedLoop, closed_loop, open_loop_delay_system
from lpvctrl.model.patterns import PatternFamily, circulant, normalized_laplacian, ring_family
from lpvctrl.model.plant import PART_KEYS, AssumptionError, Delay, ParameterBox, Plant
from lpvctrl.model.plantfile import EXAMPLES, example_path, load_plant, plant_from_dict

__all__ = [
    "CONTROLLER_FORMAT", "GAIN_KEYS", "Controller", "load_controller", "ClosedLoop", "closed_loop",
    "open_loop_delay_system", "PatternFamily", "circulant", "normalized_laplacian", "ring_family",
    "PART_KEYS", "AssumptionError", "Delay", "ParameterBox", "Plant", "EXAMPLES", "example_path",
    "load_plant", "plant_from_dict",
]
