"""No silent NaN from the public API (issue 17): non-finite or misshaped inputs raise InputError
naming the argument (eager), random finite inputs give finite outputs, and under tracing a
non-finite input is flagged by non-finite outputs (checkify turns that into an error)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jax.experimental import checkify

import sccm_jax as sj
from sccm_jax.errors import InputError
from sccm_jax.model.checks import check_theta, real_array, vector

FUZZ = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


# name -> (call(arm, **arrays), the arrays it takes, as (name, shape(arm)))
def _api():
    n2 = lambda arm: (2 * arm.n_joints,)  # noqa: E731
    w = lambda arm: (arm.n_cables,)  # noqa: E731
    return {
        "end_pose": (lambda arm, theta: sj.end_pose(arm, theta), [("theta", n2)]),
        "link_frames": (lambda arm, theta: sj.link_frames(arm, theta), [("theta", n2)]),
        "cable_lengths": (lambda arm, theta: sj.cable_lengths(arm, theta), [("theta", n2)]),
        "crossing_lengths": (lambda arm, theta: sj.crossing_lengths(arm, theta), [("theta", n2)]),
        "cable_jacobian": (lambda arm, theta: sj.cable_jacobian(arm, theta), [("theta", n2)]),
        "end_jacobian": (lambda arm, theta: sj.end_jacobian(arm, theta), [("theta", n2)]),
        "segment_angles": (lambda arm, theta: sj.segment_angles(arm, theta), [("theta", n2)]),
        "joint_angles": (
            lambda arm, seg_angles: sj.joint_angles(arm, seg_angles),
            [("seg_angles", lambda arm: (arm.n_segments, 2))],
        ),
        "mass_matrix": (lambda arm, theta: sj.mass_matrix(arm, theta, tool=True), [("theta", n2)]),
        "natural_frequencies": (
            lambda arm, theta, tension: sj.natural_frequencies(arm, theta, tension),
            [("theta", n2), ("tension", w)],
        ),
        "joint_stiffness": (
            lambda arm, theta, tension: sj.joint_stiffness(arm, theta, tension),
            [("theta", n2), ("tension", w)],
        ),
        "cable_forces": (
            lambda arm, theta, theta_dot, motor: sj.cable_forces(arm, theta, theta_dot, motor),
            [("theta", n2), ("theta_dot", n2), ("motor", w)],
        ),
        "cable_state": (
            lambda arm, theta, theta_dot, motor: sj.cable_state(arm, theta, theta_dot, motor),
            [("theta", n2), ("theta_dot", n2), ("motor", w)],
        ),
        "equilibrium": (
            lambda arm, motor: sj.equilibrium(arm, motor),
            [("motor", w)],
        ),
    }


API = _api()


def _valid(arm, name, shape):
    """A representative finite value of each argument (tensions positive, motors small)."""
    if name == "tension":
        return np.full(shape, 30.0)
    if name == "motor":
        return np.full(shape, 1e-4)
    return np.full(shape, 0.02)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("func", list(API))
def test_non_finite_inputs_raise_input_error_naming_the_argument(small_arm, func, bad):
    call, params = API[func]
    for target, _ in params:
        args = {n: _valid(small_arm, n, s(small_arm)) for n, s in params}
        args[target] = args[target].copy()
        args[target].flat[args[target].size // 2] = bad
        with pytest.raises(InputError, match=target):
            call(small_arm, **args)


@pytest.mark.parametrize("func", list(API))
def test_wrong_shapes_raise_input_error_naming_the_argument(small_arm, func):
    call, params = API[func]
    for target, shape in params:
        if target == "tension":
            continue  # a scalar tension is allowed (every cable)
        args = {n: _valid(small_arm, n, s(small_arm)) for n, s in params}
        args[target] = np.zeros((shape(small_arm)[0] + 1,))
        with pytest.raises(InputError, match=target):
            call(small_arm, **args)


def test_non_numeric_and_complex_inputs_are_input_errors(small_arm):
    n2 = 2 * small_arm.n_joints
    with pytest.raises(InputError, match="theta"):
        sj.end_pose(small_arm, ["a"] * n2)
    with pytest.raises(InputError, match="theta"):
        sj.end_pose(small_arm, np.zeros(n2, complex))
    with pytest.raises(InputError, match="theta"):
        sj.end_pose(small_arm, [[0.0, 1.0], [2.0]])  # ragged
    assert real_array([1, 2], "x").dtype == jnp.float64  # ints promoted
    assert real_array(np.zeros(2, np.float32), "x").dtype == jnp.float32  # float32 kept


def _finite_tree(tree) -> bool:
    return all(
        bool(np.all(np.isfinite(np.asarray(leaf))))
        for leaf in jax.tree.leaves(tree)
        if np.issubdtype(np.asarray(leaf).dtype, np.floating)
    )


angles = st.floats(-3.0, 3.0, allow_nan=False)
_JITTED: dict = {}


def _jitted(arm, func):
    """`API[func]` on `arm`, compiled once for all the examples (the eager checks pass finite
    inputs through unchanged, so the compiled values are the eager ones)."""
    key = (func, id(arm))
    if key not in _JITTED:
        call = API[func][0]
        _JITTED[key] = jax.jit(lambda *a: call(arm, *a))
    return _JITTED[key]


@FUZZ
@given(data=st.data())
def test_random_finite_angles_give_finite_outputs(small_arm, data):
    """Any finite pose within a turn of straight (and the straight pose itself: 0 is drawn)."""
    n2 = 2 * small_arm.n_joints
    theta = np.asarray(data.draw(st.lists(angles, min_size=n2, max_size=n2)))
    for func in (
        "end_pose",
        "link_frames",
        "cable_lengths",
        "cable_jacobian",
        "end_jacobian",
        "mass_matrix",
        "segment_angles",
    ):
        assert _finite_tree(_jitted(small_arm, func)(theta)), func


@FUZZ
@given(data=st.data())
def test_random_finite_states_give_finite_forces_and_frequencies(small_arm, data):
    n2, w = 2 * small_arm.n_joints, small_arm.n_cables
    theta = np.asarray(data.draw(st.lists(st.floats(-0.5, 0.5), min_size=n2, max_size=n2)))
    rates = np.asarray(data.draw(st.lists(st.floats(-5.0, 5.0), min_size=n2, max_size=n2)))
    motor = np.asarray(data.draw(st.lists(st.floats(-2e-3, 2e-3), min_size=w, max_size=w)))
    tension = np.asarray(data.draw(st.lists(st.floats(0.0, 200.0), min_size=w, max_size=w)))
    assert _finite_tree(_jitted(small_arm, "cable_forces")(theta, rates, motor))
    assert _finite_tree(_jitted(small_arm, "cable_state")(theta, rates, motor))
    assert _finite_tree(_jitted(small_arm, "joint_stiffness")(theta, tension))
    # buckled modes are negative frequencies, never NaN
    assert _finite_tree(_jitted(small_arm, "natural_frequencies")(theta, tension))


def test_traced_non_finite_inputs_are_flagged(small_arm):
    """Under jit the value is unknown at trace time: a NaN input gives non-finite outputs (the
    flag), and checkify's NaN checks turn it into an error."""
    n2 = 2 * small_arm.n_joints
    bad = jnp.zeros(n2).at[1].set(jnp.nan)
    pos, rot = jax.jit(lambda t: sj.end_pose(small_arm, t))(bad)
    assert not bool(jnp.all(jnp.isfinite(pos)))
    checked = jax.jit(checkify.checkify(lambda t: sj.end_pose(small_arm, t), checkify.nan_checks))
    err, _ = checked(bad)
    assert err.get() is not None and "nan" in err.get().lower()
    err, _ = checked(jnp.zeros(n2))
    assert err.get() is None
    with pytest.raises(InputError, match="theta"):  # shapes are still checked at trace time
        jax.jit(lambda t: sj.end_pose(small_arm, t))(jnp.zeros(n2 + 1))


def test_check_helpers():
    class Arm:
        n_joints = 2

    assert check_theta(Arm(), [0, 0, 0, 0]).shape == (4,)
    with pytest.raises(InputError, match=r"q: must have shape \(3,\)"):
        vector(np.zeros(2), (3,), "q")
