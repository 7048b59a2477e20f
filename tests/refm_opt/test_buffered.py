"""CasADi Functions through the buffer interface: the plain call's values, bit for bit, and clear errors."""

import casadi as ca
import numpy as np
import pytest

from refm_opt.energy.buffered import BufferedFunction


def _function():
    Q, R = ca.MX.sym("Q", 4, 5), ca.MX.sym("R", 3, 5)
    e = ca.sumsqr(ca.sin(Q)) + ca.sum2(R[0, :] * R[1, :])
    return ca.Function("f", [Q, R], [e, ca.gradient(e, Q), ca.cos(R)], ["Q", "R"], ["e", "grad", "c"])


def test_same_values_as_a_plain_call_for_any_memory_layout():
    f = _function()
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(5, 4))
    R = rng.normal(size=(3, 5))
    for Q in (rows.T, np.ascontiguousarray(rows.T), np.asfortranarray(rows.T)):  # F view, C copy, F copy
        got = BufferedFunction(f)(Q, R)
        want = f(Q, R)
        assert [g.shape for g in got] == [(1, 1), (4, 5), (3, 5)]
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, np.array(w))


def test_outputs_are_fresh_arrays():
    f = BufferedFunction(_function())
    Q, R = np.ones((4, 5)), np.ones((3, 5))
    first = f(Q, R)[1]
    kept = first.copy()
    f(2 * Q, R)
    np.testing.assert_array_equal(first, kept)


def test_reverse_function_takes_none_for_its_empty_nominal_output():
    x = ca.SX.sym("x", 3)
    g = ca.Function("g", [x], [x * x]).reverse(1)
    x0, seed = np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 2.0])
    got = BufferedFunction(g)(x0, None, seed)
    np.testing.assert_array_equal(got[0], np.array(g(x0, np.zeros(3), seed)))
    np.testing.assert_array_equal(got[0].ravel(), 2 * x0 * seed)


def test_errors_name_the_function():
    f = BufferedFunction(_function())
    with pytest.raises(ValueError, match="f: input Q has 3 values, expected 20"):
        f(np.ones(3), np.ones((3, 5)))
    with pytest.raises(TypeError, match="takes 2 inputs"):
        f(np.ones((4, 5)))

    class Failing(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("failing", {})

        def eval(self, arg):
            raise ValueError("boom")

    failing = Failing()
    x = ca.MX.sym("x")
    with pytest.raises(RuntimeError, match="boom"):
        BufferedFunction(ca.Function("h", [x], [failing(x) + x]))(np.array([1.0]))
