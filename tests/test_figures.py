"""The paper's figures are written as PNGs (without our synthesis, which is cached elsewhere)."""

import numpy as np
import pytest

from lpvctrl.netsim import network as netsim
from lpvctrl.app import figures
from lpvctrl.model.patterns import circulant

PNG = b"\x89PNG\r\n\x1a\n"


def test_all_figures_without_synthesis(tmp_path):
    paths = figures.make_figures(tmp_path, synthesis=False)
    names = sorted(p.name for p in paths)
    assert names == sorted(["fig1_eigenvalues.png", "fig2_unicycle_graphs.png", "fig3_unicycle_gains.png",
                            "fig4_unicycle_run.png", "fig5_vtol_graphs.png", "fig6_vtol_run.png"])
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 10_000
    assert not list(tmp_path.glob(".*tmp*"))


def test_unknown_figure_id_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match=r"unknown ids \['7'\]"):
        figures.make_figures(tmp_path, only=["7"])


@pytest.mark.parametrize("N", [5, 30, 31])
def test_fig1_data_sparse_rings_match_dense_and_closed_form(N):
    for s in range(1, (N - 1) // 2 + 1):
        S = netsim.sparse_circulant(N, s).toarray()
        assert np.array_equal(S, circulant(N, s))
        assert np.allclose(np.sort(netsim.circulant_eigenvalues(N, s)), np.linalg.eigvalsh(S), atol=1e-12)
