"""The controllers published in Zakwan & Ahmed (2020), read as MATH §5.2 and §6 say.

Example 1 (unicycle), (17): Ma(rho1) = c1 Ma_max + c2 Ma_min with c1 = (5 - rho1)/10 and
c2 = (rho1 + 5)/10, the pairing as printed (MATH §6.2 FLAG: the labels look swapped; both
pairings certify the same gamma). 2 x 2 matrices row-major.
Example 2 (VTOL), (48)-(51): Ma, Mb in column halves, Ca, Cb row-major, affine in rho.
"""

from __future__ import annotations

import functools

import numpy as np

from lpvctrl.model.controller import Controller

__all__ = ["published_controller", "published_for"]

_CITE = "Zakwan & Ahmed, Int. J. Control (2020), doi 10.1080/00207179.2019.1710257"


def _unicycle() -> Controller:
    Ma_max = np.array([[-3.9444, 0.7274], [-2.1742, -3.2826]])
    Ma_min = np.array([[-4.0245, -0.8448], [2.5225, -3.2378]])
    Mb_max = np.array([[-0.1748, 0.0142], [-0.0759, 0.1355]])
    Mb_min = np.array([[-0.2324, -0.0040], [0.0571, 0.1506]])
    Ba = np.array([[-0.0043, -0.0001], [0.0008, -0.0074]])
    Ca = np.array([[-0.8658, 0.0178], [4.6066, 4.4232]])
    Cb = np.array([[0.6888, 0.0034], [-0.0556, -1.9649]])
    Da = np.array([[-3.7088, -0.0046], [-0.0046, -25.1133]])

    # c1 = (5 - rho1)/10, c2 = (rho1 + 5)/10  =>  G = (Gmax + Gmin)/2 + rho1 (Gmin - Gmax)/10
    def poly(gmax, gmin):
        return np.stack([(gmax + gmin) / 2, (gmin - gmax) / 10, np.zeros_like(gmax)])

    def const(g):
        return np.stack([g, np.zeros_like(g), np.zeros_like(g)])

    return Controller(
        plant_name="unicycle", params=("rho1", "rho2"), lower=[-5.0, 0.0], upper=[5.0, 1.0],
        gains={"Ma": poly(Ma_max, Ma_min), "Mb": poly(Mb_max, Mb_min), "Ba": const(Ba),
               "Ca": const(Ca), "Cb": const(Cb), "Da": const(Da)},
        gamma=None, info={"source": "published", "reference": _CITE + ", eq. (17)"},
    )


def _vtol() -> Controller:
    # (const, rho) coefficient pairs, rows as in MATH §6.3
    Ma0 = [[0.10356, 1.7844, 0.55014, -0.82897], [-0.37396, -2.2639, 1.2721, 1.2429],
           [-0.59394, -9.1123, -3.7061, 2.2789], [0.36721, 7.7879, 2.6305, -2.8824]]
    Ma1 = [[-0.12051, -1.6518, -0.44949, 0.52978], [0.77118, 10.502, 1.1878, -4.4767],
           [-0.41125, -5.4494, 3.0683, 4.7685], [1.1705, 15.844, -0.55895, -8.3141]]
    Mb0 = [[0.067396, 0.066363, -0.0065472, -0.050077], [-0.25125, -0.32972, 0.023699, 0.26138],
           [0.047081, 0.1053, 0.034154, -0.092001], [-0.33285, -0.51, 0.038485, 0.41192]]
    Mb1 = [[-0.014851, -0.0092064, 0.006335, 0.0055668], [0.077171, 0.047841, -0.032919, -0.028928],
           [-0.0019904, -0.0012339, 0.00084904, 0.00074609], [0.092147, 0.057125, -0.039308, -0.034541]]
    Ba0 = [[-0.012871], [0.1449], [-0.30301], [0.41548]]
    Ba1 = [[-0.034353], [0.17851], [-0.0046041], [0.21315]]
    Ca = np.array([[-4.0464, -55.1292, -6.8387, 23.0990], [-0.2280, 0.0813, -3.6125, 2.3946]])
    Cb = np.array([[-0.4113, -0.2550, 0.1755, 0.1542], [-0.7599, -0.9569, 0.0670, 0.7577]])
    Da = np.array([[-0.9515], [0.5475]])
    z = np.zeros_like
    return Controller(
        plant_name="vtol", params=("rho",), lower=[0.0], upper=[1.0],
        gains={"Ma": np.array([Ma0, Ma1]), "Mb": np.array([Mb0, Mb1]), "Ba": np.array([Ba0, Ba1]),
               "Ca": np.stack([Ca, z(Ca)]), "Cb": np.stack([Cb, z(Cb)]), "Da": np.stack([Da, z(Da)])},
        gamma=None, info={"source": "published", "reference": _CITE + ", eqs. (48)-(51), column-half reading (MATH §5.2)"},
    )


def published_controller(name: str) -> Controller:
    """The paper's published controller for "unicycle" or "vtol" (gamma None: not certified here)."""
    if name == "unicycle":
        return _unicycle()
    if name == "vtol":
        return _vtol()
    raise ValueError(f"published_controller: expected 'unicycle' or 'vtol', got {name!r}")


def _dynamics_sha256(plant) -> str:
    """sha256 of a plant's data without its labels (name, description, units)."""
    from lpvctrl.model.plantfile import data_sha256, plant_to_dict

    return data_sha256({k: v for k, v in plant_to_dict(plant).items() if k not in ("name", "description", "units")})


@functools.lru_cache(maxsize=None)
def _example_dynamics_sha256(name: str) -> str:
    """:func:`_dynamics_sha256` of a shipped example plant (its file read once per process)."""
    from lpvctrl.model.plantfile import load_plant

    return _dynamics_sha256(load_plant(name))


def published_for(plant) -> Controller:
    """The published controller of the paper example whose plant data ``plant`` has (compared by
    content: a sha256 over its data without name, description and units); ValueError otherwise."""
    sha = _dynamics_sha256(plant)
    for name in ("unicycle", "vtol"):
        if _example_dynamics_sha256(name) == sha:
            return published_controller(name)
    raise ValueError(f"controller: the paper's published gains are for its two example plants only (the data of "
                     f"lpvctrl/examples/unicycle.toml and vtol.toml); plant {plant.name!r} has other data: "
                     "give a controller file (lpvctrl synth PLANT --out C.json)")
