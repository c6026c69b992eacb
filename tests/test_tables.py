"""lerp_table (tables.py) against numpy.interp, which also holds the end values outside the table; lerp_column
against lerp_table."""

import casadi as ca
import numpy as np
import pytest

from edsvs_opt.ops import EXACT, Smooth
from edsvs_opt.tables import lerp_column, lerp_table


def lerp(x, xs, ys):
    return float(lerp_table(EXACT, float(x), [float(v) for v in xs], [float(v) for v in ys]))


@pytest.mark.parametrize("seed", range(8))
def test_matches_numpy_interp_random_tables(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    xs = np.cumsum(rng.uniform(0.05, 3.0, n)) + rng.uniform(-5, 5)
    ys = rng.uniform(-10.0, 10.0, n)
    span = xs[-1] - xs[0]
    probes = np.concatenate([rng.uniform(xs[0] - span, xs[-1] + span, 40), xs, [xs[0] - 1e3, xs[-1] + 1e3]])
    for x in probes:
        assert lerp(x, xs, ys) == pytest.approx(float(np.interp(x, xs, ys)), rel=1e-9, abs=1e-9)


def test_seed_rolloff_table_by_hand():
    s, r = [0.0, 0.05, 0.10, 0.15, 0.20], [1.0, 0.88, 0.64, 0.46, 0.33]
    assert lerp(0.075, s, r) == pytest.approx(0.76, rel=1e-12)  # 0.88 + (0.64-0.88)/2
    assert lerp(0.025, s, r) == pytest.approx(0.94, rel=1e-12)  # 1 + (0.88-1)/2
    assert lerp(0.19, s, r) == pytest.approx(0.46 + (0.33 - 0.46) * 0.8, rel=1e-12)  # 0.356
    assert lerp(0.5, s, r) == pytest.approx(0.33, rel=1e-12)  # held beyond the last slip
    assert lerp(-0.1, s, r) == pytest.approx(1.0, rel=1e-12)  # held below zero
    for si, ri in zip(s, r):
        assert lerp(si, s, r) == pytest.approx(ri, rel=1e-12)


def test_single_entry_table_is_constant():
    for x in (-3.0, 0.0, 7.0):
        assert lerp(x, [1.0], [4.2]) == 4.2


def test_symbolic_table_entries():
    # breakpoints and values as symbols: one Function for every table of that length
    xs, ys, x = ca.SX.sym("xs", 3), ca.SX.sym("ys", 3), ca.SX.sym("x")
    f = ca.Function("f", [x, xs, ys], [lerp_table(EXACT, x, [xs[i] for i in range(3)], [ys[i] for i in range(3)])])
    tx, ty = [0.0, 2.0, 3.0], [1.0, 5.0, -1.0]
    for q in (-1.0, 0.5, 2.0, 2.25, 9.0):
        assert float(f(q, tx, ty)) == pytest.approx(float(np.interp(q, tx, ty)), rel=1e-12, abs=1e-12)


def test_mismatched_lengths_rejected():
    with pytest.raises(ValueError):
        lerp_table(EXACT, 0.0, [0.0, 1.0], [1.0])
    with pytest.raises(ValueError):
        lerp_table(EXACT, 0.0, [], [])


@pytest.mark.parametrize("n", [1, 2, 3, 9, 40])
@pytest.mark.parametrize("smooth", [False, True])
def test_column_form_rounds_as_the_table(n, smooth):
    # the vector-built sum of hinges: the same operations in the same order, so equal to the last bit
    ops = Smooth(0.004) if smooth else EXACT
    x, xs, ys = ca.SX.sym("x"), ca.SX.sym("xs", n), ca.SX.sym("ys", n)
    a = ca.Function("a", [x, xs, ys], [lerp_table(ops, x, [xs[i] for i in range(n)], [ys[i] for i in range(n)])])
    b = ca.Function("b", [x, xs, ys], [lerp_column(ops, x, xs, ys)])
    rng = np.random.default_rng(n)
    for _ in range(100):
        tx, ty, q = np.sort(rng.uniform(-1.0, 3.0, n)), rng.normal(size=n), rng.uniform(-1.5, 3.5)
        assert float(b(q, tx, ty)) == float(a(q, tx, ty))
    assert float(b(0.5, np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, n))) == pytest.approx(
        0.5 if n > 1 else 0.0, abs=0.01 if smooth else 1e-12)


def test_column_form_mismatched_lengths_rejected():
    with pytest.raises(ValueError, match="equal, non-zero lengths, got 2 and 1"):
        lerp_column(EXACT, 0.0, ca.DM([0.0, 1.0]), ca.DM([1.0]))
