"""Layer 2, the LMIs: vectorised building (affine), the corrected synthesis LMI (MATH §4.3), the
analysis LMI (§3.3), controller recovery (§4.4) and the one place that calls SDP solvers."""
