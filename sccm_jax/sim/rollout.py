"""Forward dynamics of the arm (paper Sec. 4.1, Eq. 28-32) and its time integration.

Equation of motion (Eq. 28), the rigid chain driven by the cable network::

    M(theta) theta_dd + bias(theta, theta_dot) = f(theta, theta_dot, t),

M and bias (Coriolis, centrifugal and gravity forces) from `sccm_jax.model.chain` (the tool fixed to
the last link when asked), f [N m] the generalized applied force: by default the cable network
of `sccm_jax.model.cables.cable_forces` (driving cables with capstan friction, Eq. 18, 30-32, and
linkage cables with damping, Eq. 29) at the motor take-up ``l_m(t)`` of the plan.

Integrators (one step of size h from (theta, v) = (theta_n, theta_dot_n); ``g = f - bias``):

* ``"semi_implicit_euler"`` (symplectic Euler, explicit forces):
  ``v' = v + h M^-1 g``, ``theta' = theta + h v'``. Stable only for h below ~2 / omega_max.
* ``"linear_implicit_euler"`` and ``"linear_implicit_midpoint"``: one Newton step of the
  implicit Euler (gamma = 1) or implicit midpoint (gamma = 1/2) rule, linearized with the
  force Jacobians ``K = -df/dtheta`` and ``D = -df/dtheta_dot`` (forward-mode autodiff)::

      (M + gamma h D + gamma^2 h^2 K) dv = h (g - gamma h K v),
      v' = v + dv,   theta' = theta + h (v + gamma dv).

  gamma = 1 is the scheme ``(M + h D + h^2 K) dv = h (f - h K v)``: L-stable, first order,
  damps fast modes numerically; it also damps the stiff regularized friction (kappa =
  tanh(v / v_s)), so it is the default. gamma = 1/2 is A-stable, second order and free of
  numerical damping for a linear system (energy-conserving: use it without friction); under
  friction its stiff sliding mode is not damped and chatters (docs/dynamics.md). M and the
  bias are evaluated at the rule's predicted point ``theta + gamma h v`` with velocity v. The
  Jacobians may be reused for `Settings.jacobian_every` steps (a W-method: still consistent
  and stable while K and D change slowly; they cost most of a step).

* ``"generalized_alpha"`` (`sim.integrators`): Chung-Hulbert generalized-alpha, second
  order, numerical dissipation set by `Settings.rho_inf`, Newton iterations to
  `Settings.newton_tol` with one LU of ``M + gamma' h D + beta' h^2 K`` reused over them (and
  over `jacobian_every` steps); the only integrator of the sticking friction law
  (`Settings.friction_law = "stick_slip"`, `model.stick_slip`), whose hole state it carries.
* ``"energy_midpoint"`` (`sim.energy_midpoint`): Gonzalez's discrete-gradient midpoint rule in
  (theta, p = M theta_dot): conserves H = kinetic + cable + gravity energy to the Newton
  tolerance for the nonlinear chain and cables; damping and friction (regularized law) are
  evaluated at the midpoint, so the energy falls exactly by their work.

Divergence is detected, not hidden: after every step the state must be finite, every joint
angle within `Settings.angle_limit` and the kinetic energy ``0.5 v'^T M v'`` within
`Settings.energy_limit`. The first step that fails is recorded (time and reason) and the state
is frozen at the last good one; `simulate` then raises `PhysicalFailure` naming the time.
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.cables import cable_energy, cable_forces, cable_state, rest_lengths
from sccm_jax.model.chain import bias_forces, gravity_potential, kinetic_energy, mass_matrix
from sccm_jax.model.kinematics import end_pose
from sccm_jax.sim.planning import Plan, motor_at

# integrator name -> gamma of the linearly implicit scheme (None: explicit)
INTEGRATORS: dict[str, float | None] = {
    "semi_implicit_euler": None,
    "linear_implicit_euler": 1.0,
    "linear_implicit_midpoint": 0.5,
    "generalized_alpha": None,  # sim.integrators (dispatched before gamma is used)
    "energy_midpoint": None,  # sim.energy_midpoint (dispatched before gamma is used)
}
DEFAULT_INTEGRATOR = "linear_implicit_euler"  # measured choice, docs/dynamics.md
FRICTION_LAWS = ("stick_slip", "regularized")  # model.stick_slip / cables.cable_forces
DEFAULT_FRICTION_LAW = "stick_slip"  # the law of generalized_alpha (docs/dynamics.md)

# failure codes of `Carry.failure`
FAILURES = {
    0: "none",
    1: "non-finite state",
    2: "joint angle limit",
    3: "kinetic energy limit",
    4: "Newton did not converge",
}

ForceFn = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class Settings:
    """How to integrate (static: hashable, fixes the compiled program).

    integrator: a key of `INTEGRATORS`; time_step: h [s]; output_every: steps per stored
    sample; jacobian_every: steps that share one force Jacobian (K, D) of the implicit schemes
    (a divisor or a multiple of output_every); tool: include the tool in M and bias;
    backend: chain backend ("recursive", "mjx"); angle_limit: largest |theta_i| before the
    rollout counts as diverged [rad]; energy_limit: largest kinetic energy before it counts as
    diverged [J]; checkpoint: rematerialize each Jacobian window in reverse mode (memory
    O(windows x state) instead of every intermediate of every step); unroll: steps per loop
    iteration of the innermost `lax.scan` (same arithmetic, longer compile; measured no faster
    on the CPU or an H100, docs/performance.md, hence 1). friction_law: "stick_slip" (hole
    slip states, generalized_alpha only) or "regularized" (kappa = tanh(v / v_s)); None: the
    former for generalized_alpha, the latter for the other integrators; rho_inf:
    generalized-alpha spectral radius at infinite frequency in [0, 1] (1: no numerical
    dissipation); newton_tol: generalized-alpha and energy_midpoint Newton tolerance on the
    (scaled) angle correction [rad];
    newton_max_iter: iterations after which a step counts as failed.
    """

    integrator: str = DEFAULT_INTEGRATOR
    time_step: float = 2e-3
    output_every: int = 5
    jacobian_every: int = 1
    tool: bool = True
    backend: str = "recursive"
    angle_limit: float = 1.0
    energy_limit: float = 10.0
    checkpoint: bool = True
    unroll: int = 1
    friction_law: str | None = None
    rho_inf: float = 0.8
    newton_tol: float = 1e-9
    newton_max_iter: int = 30

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise InputError(
                "integrator", f"must be one of {list(INTEGRATORS)}, got {self.integrator!r}"
            )
        if self.friction_law is None:  # the law each integrator supports best
            law = DEFAULT_FRICTION_LAW if self.integrator == "generalized_alpha" else "regularized"
            object.__setattr__(self, "friction_law", law)
        if self.friction_law not in FRICTION_LAWS:
            raise InputError(
                "friction_law", f"must be one of {list(FRICTION_LAWS)}, got {self.friction_law!r}"
            )
        if self.friction_law == "stick_slip" and self.integrator != "generalized_alpha":
            raise InputError(
                "friction_law",
                f"'stick_slip' needs the generalized_alpha integrator (got {self.integrator!r}); "
                "use friction_law = 'regularized' with the older integrators",
            )
        if not 0.0 <= self.rho_inf <= 1.0:
            raise InputError("rho_inf", f"must lie in [0, 1], got {self.rho_inf}")
        if not self.newton_tol > 0:
            raise InputError("newton_tol", f"must be positive, got {self.newton_tol}")
        if not (isinstance(self.newton_max_iter, int) and self.newton_max_iter >= 1):
            raise InputError(
                "newton_max_iter", f"must be an integer >= 1, got {self.newton_max_iter}"
            )
        if not (np.isfinite(self.time_step) and self.time_step > 0):
            raise InputError("time_step", f"must be a positive time [s], got {self.time_step}")
        for name in ("output_every", "jacobian_every", "unroll"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise InputError(name, f"must be an integer >= 1, got {value}")
        if self.output_every % self.jacobian_every and self.jacobian_every % self.output_every:
            raise InputError(
                "jacobian_every",
                f"{self.jacobian_every} must divide or be a multiple of output_every "
                f"({self.output_every})",
            )
        for name in ("angle_limit", "energy_limit"):
            value = getattr(self, name)
            if not value > 0:
                raise InputError(name, f"must be positive, got {value}")

    @property
    def output_dt(self) -> float:
        return self.time_step * self.output_every


class Carry(NamedTuple):
    """Integrator state between steps: joint angles and rates, step counter, failure record."""

    theta: jax.Array  # (2N,) [rad]
    theta_dot: jax.Array  # (2N,) [rad/s]
    step: jax.Array  # () int, steps taken
    failure: jax.Array  # () int, key of FAILURES (0 while healthy)
    failure_time: jax.Array  # () [s] time of the first failed step (inf while healthy)


def initial_carry(theta0, theta_dot0) -> Carry:
    theta0 = jnp.asarray(theta0, dtype=jnp.float64)
    theta_dot0 = jnp.zeros_like(theta0) if theta_dot0 is None else jnp.asarray(theta_dot0)
    return Carry(
        theta0, theta_dot0.astype(jnp.float64), jnp.asarray(0), jnp.asarray(0), jnp.asarray(jnp.inf)
    )


def force_jacobians(
    force_fn: ForceFn, theta: jax.Array, theta_dot: jax.Array, t: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``K = -df/dtheta`` [N m/rad] and ``D = -df/dtheta_dot`` [N m s/rad], (2N, 2N) each, by
    forward-mode autodiff of the generalized force (one pass each: the velocity tangents are
    much cheaper than the angle tangents, which move the cable geometry)."""
    df_dx = jax.jacfwd(force_fn, argnums=0)(theta, theta_dot, t)
    df_dv = jax.jacfwd(force_fn, argnums=1)(theta, theta_dot, t)
    return -df_dx, -df_dv


def step(
    arm: Arm,
    force_fn: ForceFn,
    theta: jax.Array,
    theta_dot: jax.Array,
    t: jax.Array,
    settings: Settings,
    jacobians: tuple[jax.Array, jax.Array] | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One step of Eq. 28 (module docstring). Returns theta', theta_dot' and the kinetic energy
    ``0.5 v'^T M v'`` [J] (M as used in the step).

    jacobians: (K, D) to use in the implicit schemes (default: `force_jacobians` at this state).
    """
    h = settings.time_step
    gamma = INTEGRATORS[settings.integrator]
    chain_args = dict(tool=settings.tool, backend=settings.backend)
    force = force_fn(theta, theta_dot, t)
    if gamma is None:
        mass = mass_matrix(arm, theta, **chain_args)
        bias = bias_forces(arm, theta, theta_dot, **chain_args)
        theta_dot_new = theta_dot + h * linalg.solve(mass, force - bias)
        theta_new = theta + h * theta_dot_new
    else:
        # the chain terms at the predicted theta of the rule (midpoint or end), velocity v
        theta_rule = theta + gamma * h * theta_dot
        mass = mass_matrix(arm, theta_rule, **chain_args)
        bias = bias_forces(arm, theta_rule, theta_dot, **chain_args)
        if jacobians is None:
            jacobians = force_jacobians(force_fn, theta, theta_dot, t)
        stiffness, damping = jacobians
        lhs = mass + gamma * h * damping + (gamma * h) ** 2 * stiffness
        rhs = h * (force - bias - gamma * h * stiffness @ theta_dot)
        dv = linalg.solve(lhs, rhs)
        theta_dot_new = theta_dot + dv
        theta_new = theta + h * (theta_dot + gamma * dv)
    energy = 0.5 * theta_dot_new @ mass @ theta_dot_new
    return theta_new, theta_dot_new, energy


def advance(
    arm: Arm, force_fn: ForceFn, carry: Carry, n_samples: int, settings: Settings, t0=0.0
) -> tuple[Carry, tuple[jax.Array, jax.Array]]:
    """Integrate ``n_samples * settings.output_every`` steps with `lax.scan` from `carry`.

    Time of step k (counted in `carry.step`) is ``t0 + k h``. Returns the final carry and the
    stored samples (theta, theta_dot), each (n_samples, 2N), taken after every
    `output_every` steps. The implicit schemes refresh the force Jacobians every
    `jacobian_every` steps (when that is a multiple of `output_every`, `n_samples` must be a
    multiple of the samples per Jacobian window). A failed step freezes the state and records
    `failure` (module docstring); later steps keep it. generalized_alpha: `force_fn` may be an
    `integrators.ForceModel` (with a state) and `carry` an `integrators.AlphaCarry`
    (`start_carry`); a plain `Carry` is converted.
    """
    if settings.integrator == "generalized_alpha":
        carry, (theta, theta_dot, _) = _alpha_advance(arm, force_fn, carry, n_samples, settings, t0)
        return carry, (theta, theta_dot)
    if settings.integrator == "energy_midpoint":
        from sccm_jax.sim import energy_midpoint

        return energy_midpoint.advance(arm, force_fn, carry, n_samples, settings, t0)
    h = settings.time_step
    implicit = INTEGRATORS[settings.integrator] is not None

    def one(carry: Carry, jacobians):
        t = t0 + carry.step * h
        theta, theta_dot, energy = step(
            arm, force_fn, carry.theta, carry.theta_dot, t, settings, jacobians
        )
        finite = jnp.all(jnp.isfinite(theta)) & jnp.all(jnp.isfinite(theta_dot))
        code = jnp.where(
            ~finite,
            1,
            jnp.where(
                jnp.max(jnp.abs(theta)) > settings.angle_limit,
                2,
                jnp.where(energy > settings.energy_limit, 3, 0),
            ),
        )
        fresh = (carry.failure == 0) & (code > 0)
        healthy = (carry.failure == 0) & (code == 0)
        return Carry(
            jnp.where(healthy, theta, carry.theta),
            jnp.where(healthy, theta_dot, carry.theta_dot),
            carry.step + 1,
            jnp.where(fresh, code, carry.failure),
            jnp.where(fresh, t + h, carry.failure_time),
        )

    def steps(carry: Carry, jacobians, n: int) -> Carry:
        body = lambda c, _: (one(c, jacobians), None)  # noqa: E731
        return jax.lax.scan(body, carry, None, length=n, unroll=min(settings.unroll, n))[0]

    def jacobians_at(carry: Carry):
        if not implicit:
            return None
        return force_jacobians(force_fn, carry.theta, carry.theta_dot, t0 + carry.step * h)

    every, reuse = settings.output_every, settings.jacobian_every
    if reuse <= every:  # samples of (every / reuse) Jacobian windows

        def window(carry: Carry, _):
            return steps(carry, jacobians_at(carry), reuse), None

        if settings.checkpoint:
            window = jax.checkpoint(window)

        def sample(carry: Carry, _):
            carry, _ = jax.lax.scan(window, carry, None, length=every // reuse)
            return carry, (carry.theta, carry.theta_dot)

        return jax.lax.scan(sample, carry, None, length=n_samples)

    per_window = reuse // every  # Jacobian windows of (reuse / every) samples
    if n_samples % per_window:
        raise InputError(
            "n_samples",
            f"{n_samples} is not a multiple of the {per_window} samples per Jacobian window",
        )

    def long_window(carry: Carry, _):
        jacobians = jacobians_at(carry)

        def sample(c: Carry, _):
            c = steps(c, jacobians, every)
            return c, (c.theta, c.theta_dot)

        return jax.lax.scan(sample, carry, None, length=per_window)

    if settings.checkpoint:
        long_window = jax.checkpoint(long_window)
    carry, (theta, theta_dot) = jax.lax.scan(
        long_window, carry, None, length=n_samples // per_window
    )
    n2 = theta.shape[-1]
    return carry, (theta.reshape(n_samples, n2), theta_dot.reshape(n_samples, n2))


def _as_model(force_fn):
    from sccm_jax.sim import integrators

    return (
        force_fn
        if isinstance(force_fn, integrators.ForceModel)
        else integrators.stateless(force_fn)
    )


def start_carry(arm: Arm, force_fn, theta0, theta_dot0, settings: Settings, t0=0.0):
    """The integrator's carry at (theta0, theta_dot0): `Carry`, or for generalized_alpha an
    `integrators.AlphaCarry` (acceleration and force-model state at the start)."""
    if settings.integrator != "generalized_alpha":
        return initial_carry(theta0, theta_dot0)
    from sccm_jax.sim import integrators

    return integrators.initial_carry(arm, _as_model(force_fn), theta0, theta_dot0, settings, t0)


def _alpha_advance(arm, force_fn, carry, n_samples, settings, t0):
    from sccm_jax.sim import integrators

    model = _as_model(force_fn)
    if isinstance(carry, Carry):
        carry = integrators.initial_carry(arm, model, carry.theta, carry.theta_dot, settings, t0)
    return integrators.advance(arm, model, carry, n_samples, settings, t0)


def cable_force_model(arm: Arm, plan_time: jax.Array, motor: jax.Array, settings: Settings):
    """The cable network as the integrator takes it: `cable_force_fn` for the older
    integrators, an `integrators.ForceModel` of `Settings.friction_law` for generalized_alpha,
    an `energy_midpoint.ConservativeSplit` (force and cable energy) for energy_midpoint."""
    if settings.integrator == "energy_midpoint":
        from sccm_jax.sim import energy_midpoint

        return energy_midpoint.cable_split(arm, plan_time, motor)
    if settings.integrator != "generalized_alpha":
        return cable_force_fn(arm, plan_time, motor)
    from sccm_jax.sim import integrators

    return integrators.cable_force_model(arm, plan_time, motor, settings.friction_law)


def cable_force_fn(arm: Arm, plan_time: jax.Array, motor: jax.Array) -> ForceFn:
    """f(theta, theta_dot, t) of the cable network (`cables.cable_forces`) driven by the motor
    take-up knots `motor` (K, W) [m] at `plan_time` (K,) [s], linear in between (`motor_at`).
    The arm-only rest lengths l0 (Eq. 32) are computed once here, not in every force call."""
    rest = rest_lengths(arm)

    def force(theta, theta_dot, t):
        return cable_forces(arm, theta, theta_dot, motor_at(plan_time, motor, t), rest=rest)

    return force


def motor_rollout(
    arm: Arm,
    plan_time: jax.Array,
    motor: jax.Array,
    theta0: jax.Array,
    theta_dot0: jax.Array | None,
    n_samples: int,
    settings: Settings,
) -> tuple[Carry, tuple[jax.Array, jax.Array]]:
    """Rollout of Eq. 28 under the cable network and a motor profile, from t = 0 (`advance`).

    Differentiable in every arm leaf (pretension, friction, ...), the motor knots `motor`
    (K, W) and the initial state; jit with `n_samples` and `settings` static.
    """
    force_fn = cable_force_model(arm, plan_time, motor, settings)
    carry = start_carry(arm, force_fn, theta0, theta_dot0, settings)
    return advance(arm, force_fn, carry, n_samples, settings)


def _chunk_advance(arm, plan_time, motor, carry, n_samples, settings):
    """Samples (theta, theta_dot, force-model state: (n, 0) without one) of one chunk."""
    force_fn = cable_force_model(arm, plan_time, motor, settings)
    if settings.integrator == "generalized_alpha":
        return _alpha_advance(arm, force_fn, carry, n_samples, settings, 0.0)
    carry, (theta, theta_dot) = advance(arm, force_fn, carry, n_samples, settings)
    return carry, (theta, theta_dot, jnp.zeros((n_samples, 0)))


_start_jit = jax.jit(
    lambda arm, plan_time, motor, theta0, settings: start_carry(
        arm, cable_force_model(arm, plan_time, motor, settings), theta0, None, settings
    ),
    static_argnames="settings",
)


_chunk = jax.jit(_chunk_advance, static_argnames=("n_samples", "settings"))


def _chunk_runner(arm: Arm, settings: Settings):
    """The jit-compiled chunk: the arm is a traced argument (one compile for every arm of the
    same structure), except for the MJX chain backend, which needs it concrete (closed over)."""
    if settings.backend != "mjx":
        return _chunk
    return jax.jit(
        lambda _, *args, **kw: _chunk_advance(arm, *args, **kw),
        static_argnames=("n_samples", "settings"),
    )


class Simulation(NamedTuple):
    """Time series of a simulated plan (numpy arrays), sampled every `Settings.output_dt`."""

    time: np.ndarray  # (T,) [s], starting at 0
    theta: np.ndarray  # (T, 2N) [rad]
    theta_dot: np.ndarray  # (T, 2N) [rad/s]
    theta_plan: np.ndarray  # (T, 2N) [rad]
    motor: np.ndarray  # (T, W) take-up l_m [m]
    motor_tension: np.ndarray  # (T, W) driving tension at the motor end [N]
    anchor_tension: np.ndarray  # (T, W) driving tension at the anchor [N]
    linkage_tension: np.ndarray  # (T, P, 2, 2) pair, direction (t1, t2), side (+, -) [N]
    end_position: np.ndarray  # (T, 3) P_N [m]
    end_position_plan: np.ndarray  # (T, 3) [m]
    kinetic_energy: np.ndarray  # (T,) [J]
    elastic_energy: np.ndarray  # (T,) cable network [J]
    gravity_energy: np.ndarray  # (T,) [J]
    failure: str  # "none" or the reason of the divergence
    failure_time: float  # [s], inf when none
    wall_time: float  # [s] of the rollout (compile included)


def _interp_rows(t_new, t_old, rows):
    rows = np.asarray(rows)
    flat = rows.reshape(rows.shape[0], -1)
    out = np.stack([np.interp(t_new, t_old, col) for col in flat.T], axis=-1)
    return out.reshape((len(t_new),) + rows.shape[1:])


def _hole_states(friction):
    """The q of a stick-slip `FrictionState` (samples or one), else the empty array."""
    return getattr(friction, "q", friction)


def _observe(arm: Arm, theta, theta_dot, motor, q, tool: bool):
    """Per-sample cable tensions, end position and energies (vmap over samples); `q`
    (T, W, N, 2) the hole states of the stick-slip law, or (T, 0) for the regularized law."""
    from sccm_jax.model.stick_slip import kappa_of

    def one(th, td, m, s):
        sliding = None if s.ndim == 1 else kappa_of(arm, th, s)
        state, elastic = cable_state(arm, th, td, m, sliding), cable_energy(arm, th, m)
        return (
            state.motor_tension,
            state.anchor_tension,
            state.linkage_tension,
            end_pose(arm, th)[0],
            kinetic_energy(arm, th, td, tool=tool),
            elastic,
            gravity_potential(arm, th, tool=tool),
        )

    return jax.vmap(one)(theta, theta_dot, motor, q)


_observe_jit = jax.jit(_observe, static_argnames=("tool",))


def simulate_plan(
    arm: Arm,
    plan: Plan,
    settings: Settings = Settings(),
    end_time: float | None = None,
    chunks: int = 1,
    progress: Callable[[str], None] | None = None,
    raise_on_failure: bool = True,
) -> Simulation:
    """Simulate the arm following `plan` with the motors on `plan.motor` (Sec. 5.4, Fig. 10).

    Starts at rest on the plan's first posture; runs to `end_time` [s] (default: the plan's
    end; the motors hold after it) in `chunks` jit-compiled pieces (the same program each),
    reporting "t = ... s" lines to `progress` after each. Raises `PhysicalFailure` with the time
    of divergence unless `raise_on_failure` is False (then `Simulation.failure` says it).
    """
    plan_time = jnp.asarray(plan.time)
    t_end = float(plan_time[-1]) if end_time is None else float(end_time)
    if not (np.isfinite(t_end) and t_end > 0):
        raise InputError("end_time", f"must be a positive time [s], got {end_time}")
    if not (isinstance(chunks, int) and chunks >= 1):
        raise InputError("chunks", f"must be an integer >= 1, got {chunks}")
    n_total = int(np.ceil(t_end / settings.output_dt - 1e-9))
    per_window = max(1, settings.jacobian_every // settings.output_every)
    per_chunk = per_window * int(np.ceil(n_total / (chunks * per_window)))
    motor = jnp.asarray(plan.motor)
    if settings.backend == "mjx":
        force_fn = cable_force_model(arm, plan_time, motor, settings)
        carry = start_carry(arm, force_fn, plan.joint_angles[0], None, settings)
    else:
        carry = _start_jit(arm, plan_time, motor, jnp.asarray(plan.joint_angles[0]), settings)
    slip0 = _hole_states(getattr(carry, "friction", jnp.zeros((0,))))
    thetas, rates, slips = [], [], []
    run = _chunk_runner(arm, settings)
    wall0 = _time.perf_counter()
    for c in range(chunks):
        carry, (th, td, sl) = run(
            arm, plan_time, motor, carry, n_samples=per_chunk, settings=settings
        )
        thetas.append(np.asarray(th))
        rates.append(np.asarray(td))
        slips.append(np.asarray(_hole_states(sl)))
        if progress is not None:
            t_now = min((c + 1) * per_chunk, n_total) * settings.output_dt
            wall = _time.perf_counter() - wall0
            progress(
                f"t = {t_now:7.3f} / {n_total * settings.output_dt:.3f} s simulated, "
                f"{wall:6.1f} s wall"
            )
        if int(carry.failure) != 0:
            break
    wall = _time.perf_counter() - wall0
    theta0 = np.asarray(plan.joint_angles[0])[None]
    theta = np.concatenate([theta0] + thetas)[: n_total + 1]
    theta_dot = np.concatenate([np.zeros_like(theta0)] + rates)[: n_total + 1]
    slip = np.concatenate([np.asarray(slip0)[None]] + slips)[: n_total + 1]
    t = np.arange(theta.shape[0]) * settings.output_dt
    failure, failure_time = FAILURES[int(carry.failure)], float(carry.failure_time)
    if failure != "none":
        keep = t < failure_time
        t, theta, theta_dot, slip = t[keep], theta[keep], theta_dot[keep], slip[keep]
        if raise_on_failure:
            raise PhysicalFailure(
                f"simulation diverged at t = {failure_time:.4f} s ({failure}; integrator "
                f"{settings.integrator}, h = {settings.time_step:g} s): try a smaller time_step "
                "or an implicit integrator"
            )
    motor_t = np.asarray(jax.vmap(lambda s: motor_at(plan_time, motor, s))(jnp.asarray(t)))
    obs = _observe_jit(
        arm,
        jnp.asarray(theta),
        jnp.asarray(theta_dot),
        jnp.asarray(motor_t),
        jnp.asarray(slip),
        settings.tool,
    )
    obs = [np.asarray(o) for o in obs]
    plan_t = np.asarray(plan_time)
    return Simulation(
        time=t,
        theta=theta,
        theta_dot=theta_dot,
        theta_plan=_interp_rows(t, plan_t, plan.joint_angles),
        motor=motor_t,
        motor_tension=obs[0],
        anchor_tension=obs[1],
        linkage_tension=obs[2],
        end_position=obs[3],
        end_position_plan=_interp_rows(t, plan_t, plan.end_position),
        kinetic_energy=obs[4],
        elastic_energy=obs[5],
        gravity_energy=obs[6],
        failure=failure,
        failure_time=failure_time,
        wall_time=wall,
    )


# ------------------------------------------------------------------------------------------
# Scenarios: a plan and how to simulate it (configs/scenarios/*.toml)
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A task to simulate: waypoints for `planning.plan_trajectory` and the integration.

    friction / linkage_damping: keep the arm's hole_mu / linkage_damping (False: set to 0);
    gravity: overrides the arm's [m/s^2] (None: keep); end_time: simulated span [s] (None: the
    last waypoint); chunks: compiled pieces of the rollout (progress is reported between them).
    """

    name: str
    waypoints: tuple
    settings: Settings = Settings()
    sample_dt: float = 0.01
    ik_damping: float = 1e-3
    ik_tolerance: float = 1e-4
    joint_limit: float | None = None
    end_time: float | None = None
    friction: bool = True
    linkage_damping: bool = True
    gravity: tuple | None = None
    chunks: int = 1
    source: str = "<dict>"

    def arm_for(self, arm: Arm) -> Arm:
        """The arm as this scenario simulates it (friction, damping and gravity switches)."""
        changes = {}
        if not self.friction:
            changes["hole_mu"] = jnp.zeros_like(arm.hole_mu)
        if not self.linkage_damping:
            changes["linkage_damping"] = jnp.zeros_like(arm.linkage_damping)
        if self.gravity is not None:
            changes["gravity"] = jnp.asarray(self.gravity, dtype=jnp.float64)
        return arm.replace(**changes) if changes else arm

    def for_segments(self, n_segments: int) -> Scenario:
        """The scenario on an arm of `n_segments` segments (a reduced test arm, say).

        Each waypoint's segment angles are cut to (or padded with straight segments to)
        `n_segments`; waypoints given as end points are kept as they are.
        """

        def fit(wp):
            if wp.segment_angles is None or wp.segment_angles.shape[0] == n_segments:
                return wp
            seg = np.zeros((n_segments, 2))
            k = min(n_segments, wp.segment_angles.shape[0])
            seg[:k] = wp.segment_angles[:k]
            return wp._replace(segment_angles=seg)

        return dataclasses.replace(self, waypoints=tuple(fit(wp) for wp in self.waypoints))


def plan_scenario(arm: Arm, scenario: Scenario) -> Plan:
    """The scenario's plan (`planning.plan_trajectory` with its waypoints and options)."""
    from sccm_jax.sim.planning import plan_trajectory

    return plan_trajectory(
        arm,
        scenario.waypoints,
        sample_dt=scenario.sample_dt,
        damping=scenario.ik_damping,
        tolerance=scenario.ik_tolerance,
        joint_limit=scenario.joint_limit,
    )


def simulate(
    arm: Arm,
    scenario: Scenario,
    progress: Callable[[str], None] | None = None,
    raise_on_failure: bool = True,
) -> tuple[Plan, Simulation]:
    """Plan and simulate a scenario (paper Sec. 5.4, Fig. 10): returns (plan, simulation).

    `scenario` is a `Scenario` or a path to its TOML. Raises InputError / ConfigError on bad
    input and PhysicalFailure when the plan is unreachable or the rollout diverges (with the
    time), unless `raise_on_failure` is False for the latter.
    """
    if not isinstance(scenario, Scenario):
        from sccm_jax.config.scenario import load_scenario  # a path: the config layer reads it

        scenario = load_scenario(scenario)
    arm = scenario.arm_for(arm)
    plan = plan_scenario(arm, scenario)
    sim = simulate_plan(
        arm,
        plan,
        scenario.settings,
        end_time=scenario.end_time,
        chunks=scenario.chunks,
        progress=progress,
        raise_on_failure=raise_on_failure,
    )
    return plan, sim
