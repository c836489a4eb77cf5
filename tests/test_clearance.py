"""Slit geometry, body clearances and contact detection (`sccm_jax.model.clearance`, Sec. 5.5)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sccm_jax.model import clearance as C


def _sdf_box(p, lo, hi):
    """Exact signed distance of points (..., 2) to an axis-aligned rectangle (negative inside)."""
    c, h = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(p - c) - h
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def test_segment_box_distance_against_dense_sampling(rng):
    f = jax.jit(C.segment_box_distance)
    t = np.linspace(0, 1, 20001)[:, None]
    for i in range(300):
        lo = rng.uniform(-1, 0, 2)
        hi = lo + rng.uniform(0.1, 1, 2)
        a = rng.uniform(-2, 2, 2)
        b = a + rng.uniform(-1, 1, 2) * (i % 4 != 0)  # every 4th segment is a point
        d = float(f(*map(jnp.asarray, (a, b, lo, hi))))
        dense = _sdf_box(a + t * (b - a), lo, hi).min()
        if dense > 0:  # apart: the exact distance (dense sampling is within 1e-7 of it)
            assert d == pytest.approx(dense, abs=2e-7)
        else:  # overlapping: minus the penetration depth, at least the deepest point's depth
            assert d < 0 and -d >= -dense - 1e-12
            if i % 4 == 0:
                assert d == pytest.approx(dense, abs=1e-12)  # a point: its own depth


def straight_arm_slit(arm, mouth_z):
    """Slit along +z (the straight arm's axis), normal +x, centred on the axis."""
    return C.make_slit([-0.0235, 0.0, mouth_z], [0, 0, 1], [1, 0, 0], 0.047, 0.3, 0.005)


def test_clearance_of_the_centred_straight_arm(small_arm):
    """Centred in a 47 mm slit: the 35 mm tool has 6 mm each side, the 40 mm links 3.5 mm."""
    arm = small_arm
    length = float(jnp.sum(arm.link_length))
    slit = straight_arm_slit(arm, length - 0.05)
    c = np.asarray(C.body_clearances(arm, slit, jnp.zeros(2 * arm.n_joints)))
    assert c[-1] == pytest.approx([0.006, 0.006], abs=1e-12)  # tool
    assert c[-2] == pytest.approx([0.0035, 0.0035], abs=1e-12)  # last link
    assert np.all(c[:-3] > 0.0035)  # links before the mouth: farther (only corners count)
