import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fesapp.control.gap import chordal_distance, directed_gap, gap_metric, gapmetric, nu_gap

S1 = ([1.0], [1.0, 1.0])  # 1/(s+1)


@pytest.mark.parametrize(
    ("p1", "p2", "dt", "gap", "nug"),
    [
        (S1, ([1.0], [1.0, 3.0]), None, 0.447217, 0.447214),
        (S1, ([1.0], [1.0, 10.0]), None, 0.633238, 0.633238),
        (([0.5], [1.0]), ([2.0], [1.0]), None, 0.6, 0.6),
        (([1.0], [1.0, -0.5]), ([1.0], [1.0, -0.7]), 1.0, 0.171351, 0.171341),
    ],
)
def test_matlab_anchors(p1, p2, dt, gap, nug):
    g, n = gapmetric(p1, p2, dt=dt)
    assert g == pytest.approx(gap, abs=1e-4)
    assert n == pytest.approx(nug, abs=1e-4)
    assert gap_metric(p1, p2, dt=dt) == pytest.approx(g, abs=1e-8)
    assert nu_gap(p1, p2, dt=dt) == pytest.approx(n, abs=1e-12)


def test_state_space_input_equals_transfer_function():
    ss = ([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    tf2 = ([2.0, 1.0], [1.0, 2.3, 0.6])
    assert gap_metric(ss, tf2) == pytest.approx(gap_metric(S1, tf2), abs=1e-8)
    assert nu_gap(ss, tf2) == pytest.approx(nu_gap(S1, tf2), abs=1e-12)


def test_discrete_metrics_do_not_depend_on_the_period_value():
    p1, p2 = ([0.1, 0.05], [1.0, -1.2, 0.5]), ([0.2], [1.0, -0.6])
    assert gap_metric(p1, p2, dt=1.0) == pytest.approx(gap_metric(p1, p2, dt=0.01), abs=1e-9)


def test_winding_condition_fails_between_these_stable_and_unstable_plants():
    # 1/(s-1) vs 1/(s+2): wno det(G2~ G1) = -1, so the nu-gap is 1, and so is the gap (the
    # directed gap P2 -> P1 is 1). The other directed gap is the chordal distance at DC, 3/sqrt(10),
    # attained by an explicit stable Q found numerically (see the tests' history).
    un, st_ = ([1.0], [1.0, -1.0]), ([1.0], [1.0, 2.0])
    assert nu_gap(un, st_) == 1.0
    assert gap_metric(un, st_) == 1.0
    assert directed_gap(un, st_) == pytest.approx(3 / np.sqrt(10), abs=1e-7)
    assert directed_gap(st_, un) == 1.0
    # Close enough, a stable and an unstable plant are near in both metrics.
    g, n = gapmetric(([1.0], [1.0, -0.1]), ([1.0], [1.0, 0.1]))
    assert n == pytest.approx(0.2 / 1.01, abs=1e-9)
    assert n <= g + 1e-9 < 1.0


def _graph_on_axis(plant, s):
    from fesapp.control.gap import _Graph

    g = _Graph(plant, None)
    q = np.polyval(g.q, s)
    return np.polyval(g.n, s) / q, np.polyval(g.d, s) / q


def _error_norm(p1, p2, Q, s):
    (n1, d1), (n2, d2) = _graph_on_axis(p1, s), _graph_on_axis(p2, s)
    return float(np.sqrt(np.max(np.abs(n1 - n2 * Q) ** 2 + np.abs(d1 - d2 * Q) ** 2)))


@pytest.mark.parametrize(
    ("p1", "p2", "Q"),
    [
        # A stable Q found by a numerical minimax search for 1/(s-1) -> 1/(s+2): it attains the
        # directed gap 3/sqrt(10) (to 1e-9 on this grid).
        (
            ([1.0], [1.0, -1.0]),
            ([1.0], [1.0, 2.0]),
            ([0.05143993, 3.34962954, -5.38038544], [1.0, 2.2279471, 17.01427259]),
        ),
        (([3.0], [1.0, 0.4, 4.0]), ([1.0], [1.0, 1.6, 2.0]), ([0.8], [1.0])),
        (([3.0], [1.0, 0.4, 4.0]), ([1.0], [1.0, 1.6, 2.0]), ([1.0, 1.0], [1.0, 2.0])),
    ],
)
def test_directed_gap_is_between_the_chordal_distance_and_any_explicit_q(p1, p2, Q):
    s = 1j * np.concatenate([[0.0], np.geomspace(1e-3, 1e5, 40000)])
    dg = directed_gap(p1, p2)
    assert dg >= chordal_distance(p1, p2) - 1e-12
    bound = _error_norm(p1, p2, np.polyval(Q[0], s) / np.polyval(Q[1], s), s)
    assert dg <= bound + 1e-8
    assert np.all(np.roots(Q[1]).real < 0)  # Q is in H_inf


def test_equal_plants_have_zero_distance():
    p = ([2.0, 1.0], [1.0, 0.5, 3.0])
    g, n = gapmetric(p, p)
    assert n == pytest.approx(0.0, abs=1e-7)
    assert g == pytest.approx(0.0, abs=1e-7)
    # A cancelled pole-zero pair is the same plant.
    q = (np.polymul([2.0, 1.0], [1.0, 4.0]), np.polymul([1.0, 0.5, 3.0], [1.0, 4.0]))
    assert gap_metric(p, q) == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize(
    ("plant", "message"),
    [
        (([1.0], [0.0]), "denominator"),
        (([1.0], [1.0, np.nan]), "finite"),
        (([1.0],), "plant is"),
        (([[0.0]], [[1.0, 1.0]], [[1.0]], [[0.0]]), "SISO"),
    ],
)
def test_bad_plants_are_rejected(plant, message):
    with pytest.raises((ValueError, TypeError), match=message):
        gap_metric(plant, S1)


def test_bad_period_is_rejected():
    with pytest.raises(ValueError, match="dt"):
        nu_gap(S1, S1, dt=-1.0)


coef = st.floats(-3.0, 3.0, allow_nan=False).filter(lambda x: abs(x) > 0.05)
pos = st.floats(0.1, 5.0)


@st.composite
def plants(draw):
    order = draw(st.sampled_from([0, 1, 2]))
    if order == 0:
        return ([draw(coef)], [1.0])
    if order == 1:
        return ([draw(coef)], [1.0, draw(coef)])
    return ([draw(coef), draw(coef)], [1.0, draw(coef), draw(pos)])


@settings(max_examples=40, deadline=None)
@given(plants(), plants())
def test_metric_properties(p1, p2):
    g12, n12 = gapmetric(p1, p2)
    g21, n21 = gapmetric(p2, p1)
    assert 0.0 <= n12 <= g12 + 1e-7
    assert g12 <= 1.0
    assert n12 == pytest.approx(n21, abs=1e-7)
    assert g12 == pytest.approx(g21, abs=1e-7)
    assert gap_metric(p1, p1) == pytest.approx(0.0, abs=1e-7)
