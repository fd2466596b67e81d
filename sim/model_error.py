"""The model-error gain of the robots whose measurement is not in their own module (issue 19):
the VTOL's, for ``python -m sim.fidelity vtol`` (the unicycle's is
:func:`sim.robots.unicycle.model_error_report`).

VTOL (``vtol_physical``): one control period (10 ms, u held, no gust) of the rigid body
(:class:`sim.robots.vtol.VtolGust`, common schedule: its forces from its own airspeed's rho_i and
body-axis velocities, as in the runs) from a state that reads x, against the plant's exact step
at that body's own rho_i (the plant-side mismatch |rho_i - rho_bar| <= delta_bar is the
certificate's mismatch channel, so the model error is what is left beyond it: the rotation of the
body axes by the pitch angle and the airspeed's dependence on the vertical speed). The gain and
residual are :func:`sim.fidelity.model_error_gain`'s. The VTOL's certificate does not cover it yet
(its plant file is being changed for the rotors; the held VTOL solve is ~1000 s): measured only.
"""

from __future__ import annotations

import numpy as np

__all__ = ["VTOL_REGION", "vtol_model_error_samples", "vtol_model_error_report", "REPORTS"]

#: the state region of the VTOL's measurement: |x1|, |x2| (ft/s), |x3| (deg/s), |x4| (deg), |u1|,
#: |u2| (collective, cyclic), rho_bar anywhere in the box, each body's rho_i within the plant's
#: declared mismatch of it
VTOL_REGION = {"x1_ft_s": 15.0, "x2_ft_s": 15.0, "x3_deg_s": 15.0, "x4_deg": 15.0, "u1": 3.0, "u2": 3.0}


def vtol_model_error_samples(plant, n_samples: int = 2000, rng=0, region=None):
    """(x, u, x_rig, x_lpv, hidden) samples of the VTOL rig against ``plant`` (n = 4)."""
    import mujoco

    from sim.lpvfit import lpv_period_step
    from sim.robots.vtol import S_DIAG, VtolGust, airspeed_to_rho, rho_to_airspeed

    if plant.n != 4 or plant.nu != 2:
        raise ValueError(f"plant {plant.name!r}: the VTOL measurement expects n = 4, nu = 2 (no rotor states), "
                         f"got n = {plant.n}, nu = {plant.nu}")
    reg = dict(VTOL_REGION if region is None else region)
    rng = np.random.default_rng(rng)
    dbar = float(np.max(plant.design.mismatch or [0.0])) if plant.design is not None else 0.0
    lo, hi = float(plant.box.lower[0]), float(plant.box.upper[0])
    xb = np.array([reg["x1_ft_s"], reg["x2_ft_s"], reg["x3_deg_s"], reg["x4_deg"]])
    ub = np.array([reg["u1"], reg["u2"]])
    h = 0.01
    out = []
    rhos = np.linspace(lo, hi, 3)
    for rho_bar in rhos:
        ag = VtolGust(1, plant, rho_trim=float(rho_bar), gust_agents=(), schedule="common")
        m = ag.model
        data = mujoco.MjData(m)
        k = int(round(h / m.opt.timestep))
        U0 = float(rho_to_airspeed(rho_bar))
        i = ag.iface
        for j in range(n_samples // len(rhos)):
            rest = j % 10 == 0
            x = np.zeros(4) if rest else rng.uniform(-1, 1, 4) * xb
            u = np.zeros(2) if rest else rng.uniform(-1, 1, 2) * ub
            xs = x / S_DIAG
            xd, zd = U0 + xs[0], -xs[1]
            rho_i = float(airspeed_to_rho(np.hypot(xd, zd)))
            if abs(rho_i - rho_bar) > dbar + 1e-12 or not lo - dbar <= rho_i <= hi + dbar:
                continue  # outside the mismatch the certificate covers: the envelope's mismatch refuses it
            mujoco.mj_resetData(m, data)
            data.qvel[i.dof_x[0]], data.qvel[i.dof_z[0]], data.qvel[i.dof_th[0]] = xd, zd, xs[2]
            data.qpos[i.qpos_th[0]] = xs[3]
            mujoco.mj_forward(m, data)
            ag.actuate(data, 0.0, u[None])
            for s in range(k):
                ag.physics_substep(data, s * m.opt.timestep)
                mujoco.mj_step(m, data)
            xr = ag.measure(data, h)[0][0]
            xl = lpv_period_step(plant, [rho_i], x, u, h)
            out.append((x, u, xr, xl, {"rho_bar": float(rho_bar), "rho_i": rho_i}))
    return out


def vtol_model_error_report(plant=None, quick: bool = False) -> dict:
    """The VTOL's model-error gain over :data:`VTOL_REGION` (:func:`sim.fidelity.model_error_gain`)."""
    import lpvctrl
    from sim.lpvfit import model_error_gain

    plant = plant or lpvctrl.load_plant("vtol_physical")
    if plant.n != 4:
        # the sampler sets the four aerodynamic states of the rig; the plant with its rotor lag (n = 6)
        # adds the lagged inputs as states, which it does not set: no measurement, said as such
        return {"gain": None, "residual": None, "plant": plant.name, "measured": False, "certified": False,
                "why": f"the VTOL's model-error sampler takes the aerodynamic plant (n = 4); {plant.name!r} has "
                       f"n = {plant.n} (the rotor lag's states): not measured for it (1.34 1/s on the plant "
                       "before the rotor)"}
    rep = model_error_gain(vtol_model_error_samples(plant, 300 if quick else 3000), 0.01)
    rep.update(plant=plant.name, region=dict(VTOL_REGION), on="state",
               certified=False, note="measured only: the VTOL's certificate with this channel is not solved here",
               what="one control period (10 ms, u held, no gust) of the rigid body from a state that reads (x, u), "
                    "against the plant's exact step at the body's own rho_i; region: " + ", ".join(
                        f"|{k}| <= {v:g}" for k, v in VTOL_REGION.items()) + ", |rho_i - rho_bar| <= delta_bar")
    return rep


#: robot name -> its model-error report (for the robots whose fidelity_report does not include one)
REPORTS = {"vtol": vtol_model_error_report}
