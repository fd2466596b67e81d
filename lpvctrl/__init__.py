"""lpvctrl: certified distributed LPV output-feedback control with delay and switching topology.

Implements (and corrects, see the spec's §4.5) Zakwan & Ahmed, Int. J. Control (2020).

The library is laid out as its pipeline, each layer importing only the layers before it::

    options  the option types (DelayRate, AnalysisOptions, SynthesisOptions, the choices)
    model    plants, plant files, pattern families, modal loops, controllers
    paper    the published gains (data)
    lmi      LMI building, synthesis and analysis LMIs, recovery, solvers
    certify  the independent certificate, DDE spectra and H-inf sweeps
    synth    build -> solve -> condition -> recover -> certify, cache, centralised problem
    netsim   the N-agent DDE simulator, signals, delay buffer, recordings
    campaign Monte Carlo campaigns and the falsifier on Dask (optional extra "campaign")
    app      command line, examples table, figures

The public names below are loaded lazily on first use (in the manner of scikit-image), so
``import lpvctrl`` is cheap and imports neither cvxpy nor matplotlib.
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0"

#: public name -> module that defines it
_NAMES: dict[str, str] = {}
for _mod, _names in {
    "lpvctrl.atomic": ["atomic_output", "save_figure", "write_json_atomic"],
    "lpvctrl.options": ["AnalysisOptions", "DelayRate", "OptionError", "SynthesisOptions"],
    "lpvctrl.model.controller": ["CONTROLLER_FORMAT", "GAIN_KEYS", "Controller", "Provenance", "load_controller"],
    "lpvctrl.model.modal": ["ClosedLoop", "closed_loop", "open_loop_delay_system"],
    "lpvctrl.model.patterns": ["PatternFamily", "circulant", "normalized_laplacian", "ring_family"],
    "lpvctrl.model.plant": ["PART_KEYS", "AssumptionError", "Delay", "ParameterBox", "Plant"],
    "lpvctrl.model.diagnose": ["PlantDiagnosis", "check_plant"],
    "lpvctrl.model.plantfile": ["EXAMPLES", "example_path", "load_plant", "plant_from_dict"],
    "lpvctrl.paper.published": ["published_controller", "published_for"],
    "lpvctrl.lmi.solvers": ["CERTIFY_SOLVER", "DEFAULT_SOLVER", "Infeasible", "SolverFailed"],
    "lpvctrl.lmi.analysis": ["analyze", "analyze_controller", "largest_mismatch", "max_delay"],
    "lpvctrl.certify.certificate": ["Certificate", "Check", "Coverage", "certify"],
    "lpvctrl.synth.pipeline": ["CertificationError", "SynthesisResult", "synthesize"],
    "lpvctrl.synth.cache": ["cache_key", "cached_synthesis"],
    "lpvctrl.netsim.delaybuffer": ["DelayBuffer"],
    "lpvctrl.netsim.network": ["DivergenceError", "Network", "SimResult", "load_run", "run_to_file", "simulate"],
    "lpvctrl.netsim.coverage": ["run_coverage"],
    "lpvctrl.campaign.spec": ["CampaignSpec", "load_spec"],
    "lpvctrl.campaign.runner": ["run_campaign"],
    "lpvctrl.campaign.report": ["make_report"],
    "lpvctrl.campaign.falsify": ["falsify"],
    "lpvctrl.app.api": ["certify_controller", "examples_table"],
    "lpvctrl.app.figures": ["make_figures"],
}.items():
    for _n in _names:
        _NAMES[_n] = _mod

#: namespaces kept from the flat layout: lpvctrl.patterns, lpvctrl.signals
_ALIASES = {"patterns": "lpvctrl.model.patterns", "signals": "lpvctrl.netsim.signals"}
_SUBPACKAGES = ("model", "paper", "lmi", "certify", "synth", "netsim", "campaign", "app", "atomic", "options")

__all__ = sorted([*_NAMES, *_ALIASES, *_SUBPACKAGES])


def __getattr__(name: str):
    if name in _NAMES:
        value = getattr(importlib.import_module(_NAMES[name]), name)
    elif name in _ALIASES:
        value = importlib.import_module(_ALIASES[name])
    elif name in _SUBPACKAGES:
        value = importlib.import_module(f"lpvctrl.{name}")
    else:
        raise AttributeError(f"module 'lpvctrl' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
