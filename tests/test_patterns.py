"""Pattern families: circulants (45), common diagonalisation, block diagonalisation (property tests)."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from lpvctrl import PatternFamily, circulant, normalized_laplacian, ring_family


@given(N=st.integers(3, 60), data=st.data())
@settings(max_examples=60, deadline=None)
def test_circulant_spectrum_closed_form_in_0_2(N, data):
    sigma = data.draw(st.integers(1, (N - 1) // 2))
    P = circulant(N, sigma)
    lam = np.sort(np.linalg.eigvalsh(P))
    k = np.arange(N)
    closed = 1 - np.cos(2 * np.pi * np.outer(k, np.arange(1, sigma + 1)) / N).sum(axis=1) / sigma
    np.testing.assert_allclose(lam, np.sort(closed), atol=1e-10)
    assert lam.min() >= -1e-12 and lam.max() <= 2 + 1e-12
    assert abs(lam.min()) < 1e-10  # lambda = 0 always (the consensus direction)


def test_circulant_reaches_two_only_for_sigma1_even_N():
    assert np.linalg.eigvalsh(circulant(30, 1)).max() == pytest.approx(2.0)
    assert np.linalg.eigvalsh(circulant(5, 1)).max() == pytest.approx(1.809017, abs=1e-6)
    assert np.linalg.eigvalsh(circulant(31, 1)).max() < 2 - 1e-3


def test_paper_families_match_published_spectra(unicycle, vtol):
    np.testing.assert_allclose(np.sort(unicycle.patterns.eigenvalues[0]), [0, 0.690983, 0.690983, 1.809017, 1.809017], atol=1e-6)
    np.testing.assert_allclose(np.sort(unicycle.patterns.eigenvalues[1]), [0, 1.25, 1.25, 1.25, 1.25], atol=1e-12)
    for ev in vtol.patterns.eigenvalues:
        np.testing.assert_allclose(np.sort(ev), [0, 1, 1, 2], atol=1e-12)
    # the paper's N = 5 matrices are exactly the circulants (45) with sigma = 1, 2
    np.testing.assert_allclose(unicycle.patterns.matrices[0], circulant(5, 1))
    np.testing.assert_allclose(unicycle.patterns.matrices[1], circulant(5, 2))


def test_ring_family_and_laplacian_regular_graph():
    fam = ring_family(12)
    assert fam.m == 5 and fam.lam_min == pytest.approx(0, abs=1e-12) and fam.lam_max <= 2 + 1e-12
    A = np.isin(np.subtract.outer(np.arange(6), np.arange(6)) % 6, (1, 5)).astype(float)  # 6-ring adjacency
    np.testing.assert_allclose(normalized_laplacian(A), circulant(6, 1), atol=1e-12)


def random_family(rng, N, m):
    U, _ = np.linalg.qr(rng.standard_normal((N, N)))
    lams = rng.uniform(0, 2, size=(m, N))
    return np.stack([U @ np.diag(l) @ U.T for l in lams]), lams


@given(seed=st.integers(0, 10_000), N=st.integers(2, 9), m=st.integers(1, 4), p=st.integers(1, 4), q=st.integers(1, 3))
@example(seed=4, N=6, m=4, p=1, q=1)  # once broke an off-diagonal norm computed by cancellation
@settings(max_examples=40, deadline=None)
def test_network_matrices_block_diagonal_under_U(seed, N, m, p, q):
    """(U (x) I)^T (I (x) Ma + P (x) Mb) (U (x) I) = blockdiag(Ma + lam_i Mb) for every member."""
    rng = np.random.default_rng(seed)
    mats, _ = random_family(rng, N, m)
    fam = PatternFamily(mats)
    Ma, Mb = rng.standard_normal((p, q)), rng.standard_normal((p, q))
    U = fam.U
    np.testing.assert_allclose(U.T @ U, np.eye(N), atol=1e-10)
    for s, P in enumerate(fam.matrices):
        T = np.kron(U, np.eye(p)).T @ (np.kron(np.eye(N), Ma) + np.kron(P, Mb)) @ np.kron(U, np.eye(q))
        expect = np.zeros_like(T)
        for i, li in enumerate(fam.eigenvalues[s]):
            expect[i * p:(i + 1) * p, i * q:(i + 1) * q] = Ma + li * Mb
        np.testing.assert_allclose(T, expect, atol=1e-9)


def test_circulant_bad_arguments():
    with pytest.raises(ValueError, match=r"sigma must be an integer in \[1, 2\] for N = 5, got 3"):
        circulant(5, 3)
    with pytest.raises(ValueError, match="N must be an integer >= 3"):
        circulant(2, 1)
