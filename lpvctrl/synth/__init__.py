"""Layer 4, synthesis as a compiler pass: build -> solve -> condition -> recover -> certify
(:mod:`lpvctrl.synth.pipeline`), the synthesis cache, and the centralised problem for checks."""

from lpvctrl.synth.cache import cache_key, cached_synthesis
from lpvctrl.synth.pipeline import CertificationError, SynthesisResult, synthesize

__all__ = ["CertificationError", "SynthesisResult", "synthesize", "cache_key", "cached_synthesis"]
