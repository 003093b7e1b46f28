"""The blocked recurrence solver (issue 13: numpy only) against the sequential loop."""

import numpy as np
import pytest

from fesapp.control.recurrence import LinearRecurrence


def loop(F, g):
    x = np.zeros((F.shape[0], F.shape[1] + 1, *g.shape[2:]))
    for t in range(F.shape[1]):
        x[:, t + 1] = np.einsum("bij,bj...->bi...", F[:, t], x[:, t]) + g[:, t]
    return x


@pytest.mark.parametrize("N", [1, 2, 3, 17, 37, 400])
@pytest.mark.parametrize("n", [1, 2, 4])
def test_blocked_solve_equals_the_loop(N, n):
    rng = np.random.default_rng(N * 10 + n)
    F = rng.normal(size=(3, N, n, n)) * (0.9 / np.sqrt(n))
    rec = LinearRecurrence(F)
    g = rng.normal(size=(3, N, n))
    np.testing.assert_allclose(rec.solve(g), loop(F, g), rtol=1e-12, atol=1e-12)
    G = rng.normal(size=(3, N, n, 5))  # several right-hand sides
    np.testing.assert_allclose(rec.solve(G), loop(F, G), rtol=1e-12, atol=1e-12)


def test_time_varying_growth_is_followed():
    # an unstable stretch then a contracting one: the block transitions must carry both
    N = 60
    F = np.empty((1, N, 2, 2))
    F[0, :30] = [[1.2, 0.1], [0.0, 1.1]]
    F[0, 30:] = [[0.5, 0.0], [0.2, 0.4]]
    g = np.ones((1, N, 2))
    want = loop(F, g)
    np.testing.assert_allclose(LinearRecurrence(F).solve(g), want, rtol=1e-12, atol=0)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="batch, N, n, n"):
        LinearRecurrence(np.zeros((4, 2, 2)))
    with pytest.raises(ValueError, match="g must have shape"):
        LinearRecurrence(np.zeros((1, 5, 2, 2))).solve(np.zeros((1, 4, 2)))


def test_the_short_products_are_the_multiply_adds_bit_for_bit(monkeypatch):
    """For a short W `_apply` sums the n products in one call; numpy adds them in the loop's
    order (j = 0..n-1), so the numbers are the loop's exactly, zeros' signs included."""
    from fesapp.control import recurrence

    rng = np.random.default_rng(11)
    for n, W, r, lead in ((2, 20, 1, ()), (5, 20, 2, ()), (7, 9, 3, (21,)), (4, 1, 1, (3,))):
        M = rng.standard_normal((*lead, n, n, W, 1))
        v = rng.standard_normal((*lead, n, W, r))
        M[..., 0, 0, :2, :] = 0.0
        v[..., 0, :1, :] = -0.0
        short = recurrence._apply(M, v)
        monkeypatch.setattr(recurrence, "_REDUCE_MAX", 0)
        loop = recurrence._apply(M, v)
        monkeypatch.setattr(recurrence, "_REDUCE_MAX", 256)
        assert np.array_equal(short, loop)
        assert np.array_equal(np.signbit(short), np.signbit(loop))
