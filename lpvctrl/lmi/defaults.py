"""The default SDP solvers, as names: light enough for the command line's parsers (``--help``
answers without importing cvxpy). :mod:`lpvctrl.lmi.solvers` re-exports them."""

#: SDPA works on the Schur complement in the decision variables and was 7-8x faster than
#: Clarabel on the VTOL synthesis; see the docs' "Solvers".
DEFAULT_SOLVER = "SDPA"
#: Certificate default: a different algorithm from the synthesis default, and one that reports
#: "optimal" (not "optimal_inaccurate") on the analysis LMIs of both examples.
CERTIFY_SOLVER = "CLARABEL"
