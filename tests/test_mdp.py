import numpy as np
import pytest
import scipy.sparse as sp

from robust_irl_cli.core.mdp import TabularMDP


def _valid(s=3, a=2, k=2):
    t = np.full((s, a, s), 1.0 / s)
    return t, np.zeros((s, a, k)), np.full(s, 1.0 / s)


def test_dense_and_sparse_inputs_store_the_same_matrix():
    rng = np.random.default_rng(0)
    t = rng.random((4, 3, 4))
    t /= t.sum(axis=2, keepdims=True)
    phi, p0 = np.zeros((4, 3, 1)), np.full(4, 0.25)
    a = TabularMDP(t, phi, p0)
    b = TabularMDP(sp.csr_array(t.reshape(12, 4)), phi, p0)
    c = TabularMDP(t.reshape(12, 4), phi, p0)
    for m in (a, b, c):
        assert sp.issparse(m.transitions) and m.transitions.shape == (12, 4)
        np.testing.assert_array_equal(m.dense_transitions(), t)
    assert (a.num_states, a.num_actions, a.num_features) == (4, 3, 1)


def test_support_lists_every_nonzero_in_storage_order():
    t = np.zeros((2, 2, 2))
    t[0, 0, 1] = t[0, 1, 0] = 1.0
    t[1, 0] = [0.25, 0.75]
    t[1, 1, 1] = 1.0
    m = TabularMDP(t, np.zeros((2, 2, 1)), np.array([1.0, 0.0]))
    s, a, s2 = m.support()
    assert m.nnz == 5
    np.testing.assert_array_equal(m.transitions.data, t[s, a, s2])


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t, f, p: (t[:, :, :2], f, p), "transitions"),
        (lambda t, f, p: (t * 1.1, f, p), "sums to"),
        (lambda t, f, p: (np.where(t > 0, -t, t), f, p), "negative"),
        (lambda t, f, p: (np.full_like(t, np.nan), f, p), "NaN"),
        (lambda t, f, p: (t, f[:, :1], p), "features"),
        (lambda t, f, p: (t, f * np.nan, p), "features"),
        (lambda t, f, p: (t, f, p[:2]), "initial"),
        (lambda t, f, p: (t, f, p * 2), "initial"),
        (lambda t, f, p: (t, f, -p), "initial"),
    ],
)
def test_invalid_input_raises_value_error_naming_the_problem(mutate, message):
    args = mutate(*_valid())
    with pytest.raises(ValueError, match=message):
        TabularMDP(*args)


def test_names_are_checked_and_defaulted():
    t, f, p = _valid()
    m = TabularMDP(t, f, p)
    assert m.state_names == ("s0", "s1", "s2") and m.action_names == ("a0", "a1")
    with pytest.raises(ValueError, match="state_names"):
        TabularMDP(t, f, p, state_names=("x", "y"))


def test_arrays_are_read_only():
    m = TabularMDP(*_valid())
    with pytest.raises(ValueError):
        m.features[0, 0, 0] = 1.0
