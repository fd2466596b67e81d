"""Layer 3, the independent certificate of a fixed controller: the analysis LMI re-solved, the
synthesis LMIs re-checked, the LKF transfer, frozen spectra and frozen H-infinity sweeps (dde)."""

from lpvctrl.certify.certificate import Certificate, Check, certify

__all__ = ["Certificate", "Check", "certify"]
