"""A network simulation inside what a certificate covers stays below its gamma (issue 9 item 1):
an adversarial sampled exchange (sawtooth age with lost rounds, tau_bar_eff within the
certificate's delay bound, any delay rate) and per-agent rho_i within dbar of rho_bar."""

import numpy as np
import pytest

from lpvctrl.lmi.analysis import analyze_controller
from lpvctrl.netsim.network import run
from lpvctrl.netsim.signals import SampledExchange, pulse


@pytest.mark.slow
def test_sawtooth_delay_and_per_agent_rho_below_certified_gamma(unicycle, synth_unicycle):
    ctrl = synth_unicycle.controller
    dbar = np.array([0.5, 0.0])
    cert = analyze_controller(unicycle, ctrl, region="box", delay_rate="any", mismatch=dbar, controller_rho="own")
    assert cert.max_eig < 0 and cert.box_bound < 0
    # every round lost with probability 1/2, never two in a row: tau(t) < 0.02 + 2 * 0.03 = 0.08 <= 0.09
    ex = SampledExchange(period=0.03, transport=0.02, packet_loss=0.5, max_losses=1, seed=3)
    assert ex.tau_bar_eff <= unicycle.delay.tau_bar
    res = run(unicycle, ctrl, duration=12.0, agents=5, seed=1, initial="zero", delay=ex,
              rho_mismatch=dbar, mismatch_period=0.25, controller_rho="own",
              disturbance=pulse(1.0, 0.0, 4.0))
    # the run stayed inside the coverage: delay, mismatch (and rho_bar in the box, its rate bound)
    assert np.max(res.tau) <= unicycle.delay.tau_bar + 1e-12
    assert np.max(np.abs(res.tau[1:] - res.tau[:-1])) > 0  # the delay varies (sawtooth with jumps)
    delta = res.rho - res.rho_common[:, None, :]
    assert np.all(np.abs(delta) <= dbar + 1e-12) and np.max(np.abs(delta[..., 0])) > 0.4
    assert res.w_l2 > 0
    assert res.gain < cert.gamma
