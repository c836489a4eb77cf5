"""How a rollout is integrated: the `Settings` dataclass, its validation, and the names of the
integrators, friction laws and failure codes (`sim.linear_implicit`, `sim.integrators`).

`Settings.__post_init__` is the one place that checks an integrator / friction-law combination;
`INTEGRATORS` is the one table of integrator names (dispatch: `linear_implicit.advance`,
`linear_implicit.start_carry`, `linear_implicit.cable_force_model`).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError
from sccm_jax.model.stick_slip import DEFAULT_HOLE_LAW, HOLE_LAWS

# integrator name -> gamma of the linearly implicit scheme (None: explicit)
INTEGRATORS: dict[str, float | None] = {
    "semi_implicit_euler": None,
    "linear_implicit_euler": 1.0,
    "linear_implicit_midpoint": 0.5,
    "generalized_alpha": None,  # sim.integrators (dispatched before gamma is used)
    "energy_midpoint": None,  # sim.energy_midpoint (dispatched before gamma is used)
}
# measured choice (docs/dynamics.md "Defaults"): second order, keeps the resolved vibrations
# (rho_inf 0.8 damps only the unresolved cable modes); the implicit Euler removes 98.8 % of a
# resolved vibration's energy in 1 s at 2 ms
DEFAULT_INTEGRATOR = "generalized_alpha"
FRICTION_LAWS = ("stick_slip", "regularized")  # model.stick_slip / cables.cable_forces
# the friction law when none is named, for every integrator (stick_slip under generalized-alpha
# takes ~4x the regularized law's time on the CPU and ~8x on one H100, session 15:
# docs/performance.md section 16; docs/dynamics.md "Defaults")
DEFAULT_FRICTION_LAW = "regularized"

# failure codes of `Carry.failure`
FAILURES = {
    0: "none",
    1: "non-finite state",
    2: "joint angle limit",
    3: "kinetic energy limit",
    4: "Newton did not converge",
}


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
    slip states, generalized_alpha only) or "regularized" (kappa = tanh(v / v_s)); None:
    `DEFAULT_FRICTION_LAW` whatever the integrator; rho_inf:
    generalized-alpha spectral radius at infinite frequency in [0, 1] (1: no numerical
    dissipation); newton_tol: generalized-alpha and energy_midpoint Newton tolerance on the
    (scaled) angle correction [rad] (the default 1e-9 keeps a stopped stick_slip arm vibrating
    and creeping by ~1e-6 rad over 10 s under generalized-alpha; holding studies need <= 1e-11,
    docs/dynamics.md);
    newton_max_iter: iterations after which a step counts as failed; presliding_length: Dahl
    presliding length sigma [m] of the stick_slip law in series with the cable's elasticity
    (`stick_slip.update`; 0: the cable-elastic law; larger values are cheaper but move the
    results, docs/dynamics.md); hole_law: the stick_slip law's update of a hole state, a key
    of `stick_slip.HOLE_LAWS`: "elastoplastic" (the default: elastic inside the bound, return
    mapping onto it; no creep: docs/dynamics.md "Elasto-plastic hole law") or "dahl" (Dahl's
    law, relaxes a sticking hole under vibration); breakaway: share z in [0, 1] of the bound
    below which an "elastoplastic" hole is purely elastic (Dahl's approach beyond; 1: the pure
    return mapping, no smoothing).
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
    presliding_length: float = 0.0
    hole_law: str = DEFAULT_HOLE_LAW
    breakaway: float = 1.0

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise InputError(
                "integrator", f"must be one of {list(INTEGRATORS)}, got {self.integrator!r}"
            )
        if self.friction_law is None:  # the default law, independent of the integrator
            object.__setattr__(self, "friction_law", DEFAULT_FRICTION_LAW)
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
        if not (np.isfinite(self.presliding_length) and self.presliding_length >= 0):
            raise InputError(
                "presliding_length", f"must be a length >= 0 [m], got {self.presliding_length}"
            )
        if self.hole_law not in HOLE_LAWS:
            raise InputError("hole_law", f"must be one of {list(HOLE_LAWS)}, got {self.hole_law!r}")
        if not 0.0 <= self.breakaway <= 1.0:
            raise InputError("breakaway", f"must lie in [0, 1], got {self.breakaway}")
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


def failure_code(theta, theta_dot, energy, settings: Settings, converged=True):
    """The `FAILURES` code of one step's end state: 1 non-finite (theta, theta_dot), 2 some
    |theta_i| > `angle_limit` [rad], 3 kinetic `energy` > `energy_limit` [J], 4 Newton not
    `converged`, else 0 (the first that applies, in that order)."""
    finite = jnp.all(jnp.isfinite(theta)) & jnp.all(jnp.isfinite(theta_dot))
    return jnp.where(
        ~finite,
        1,
        jnp.where(
            jnp.max(jnp.abs(theta)) > settings.angle_limit,
            2,
            jnp.where(energy > settings.energy_limit, 3, jnp.where(converged, 0, 4)),
        ),
    )
