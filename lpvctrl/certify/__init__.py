"""Layer 3, the independent certificate of a fixed controller: the analysis LMI re-solved (on the
whole box and on a grid), the synthesis LMIs re-checked, the LKF transfer, frozen spectra and
frozen H-infinity sweeps (dde); what it covers (Coverage)."""

from lpvctrl.certify.certificate import Certificate, Check, Coverage, certify, hold_certificate

__all__ = ["Certificate", "Check", "Coverage", "certify", "hold_certificate"]
