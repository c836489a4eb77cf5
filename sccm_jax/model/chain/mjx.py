"""Rigid chain model through MuJoCo MJX on the exported MJCF (paper Eq. 28, 36).

The same quantities as `sccm_jax.model.chain.recursive`, computed by MJX's own tree recursions on
``mjx.put_model(MjModel(mjcf.export_mjcf(arm, tool=tool)))``: the mass matrix from
``kinematics -> com_pos -> crb -> full_m`` and the bias forces from
``kinematics -> com_pos -> com_vel -> rne`` (MuJoCo's ``qfrc_bias``), permuted from qpos order
``[t2_j, t1_j]`` to theta order ``[t1_j, t2_j]`` (`mjcf.qpos_index`).

The arm's numbers are read when the function is traced (they become constants of the MJX
model), so this backend is differentiable in theta and theta_dot but NOT in arm parameters, and
it needs a concrete arm: close over the arm rather than passing it as a traced `jit` argument.
The exported model has no contacts, limits, equality or friction loss (no constraint rows) and
only the position/velocity stages are run, so no solver loop is traced. MJX unrolls its tree
recursion once per depth level, so its compile time grows steeply with the number of links on
CPU (docs/chain.md): use it on short chains.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm
from sccm_jax.model.mjcf import export_mjcf, qpos_index


@functools.lru_cache(maxsize=8)
def _compiled(xml: str):
    """(mjx.Model, mjx.Data template) for one MJCF text; cached by content."""
    model = mujoco.MjModel.from_xml_string(xml)
    device_model = mjx.put_model(model)
    data = mjx.make_data(device_model)
    # strong float64 time: a weak-typed scalar would make a second trace when it is replaced
    data = data.replace(time=jnp.zeros((), dtype=jnp.float64))
    return device_model, data


def _model(arm: Arm, tool: bool):
    leaves = jax.tree_util.tree_leaves(arm)
    if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
        raise InputError(
            "arm",
            "the MJX backend reads the arm's numbers at trace time and cannot take a traced arm "
            "(close over the arm instead of passing it to jit/vmap/grad, or use "
            'backend="recursive" for gradients in arm parameters)',
        )
    # export, put_model and make_data run jnp code: keep it concrete (and cacheable) under a trace
    with jax.ensure_compile_time_eval():
        return _compiled(export_mjcf(arm, tool=tool))


def _to_qpos(arm: Arm, x: jax.Array) -> jax.Array:
    return jnp.zeros_like(x).at[qpos_index(arm)].set(x)


def mass_matrix(arm: Arm, theta: jax.Array, tool: bool = False) -> jax.Array:
    """(2N, 2N) mass matrix M(theta) from MJX's composite rigid bodies, theta ordering [kg m^2]."""
    model, data = _model(arm, tool)
    data = data.replace(qpos=_to_qpos(arm, theta))
    data = mjx.crb(model, mjx.com_pos(model, mjx.kinematics(model, data)))
    idx = qpos_index(arm)
    return mjx.full_m(model, data)[jnp.ix_(idx, idx)]


def bias_forces(arm: Arm, theta: jax.Array, theta_dot: jax.Array, tool: bool = False) -> jax.Array:
    """(2N,) MJX ``qfrc_bias`` (Coriolis, centrifugal, gravity), theta ordering [N m]."""
    model, data = _model(arm, tool)
    data = data.replace(qpos=_to_qpos(arm, theta), qvel=_to_qpos(arm, theta_dot))
    data = mjx.com_pos(model, mjx.kinematics(model, data))
    data = mjx.rne(model, mjx.com_vel(model, data))
    return data.qfrc_bias[qpos_index(arm)]
