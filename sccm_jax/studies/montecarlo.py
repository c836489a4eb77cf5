"""Monte-Carlo robustness of the slit crossing (`sccm montecarlo --study ...slit_mc.toml`).

Every sample is the whole crossing (`slit.crossing_sample`: static equilibrium, rollout of
Eq. 28 under the nominal plan's motor profile, clearances) on an arm whose parameters are drawn
from the study's distributions with `jax.random`. The motors follow the plan made for the
nominal arm: the controller does not know the sample's errors.

Parameters (each optional; absent = nominal):

* ``hole_mu`` (Eq. 30), ``cable_modulus``, ``cable_area``, ``tool_mass``, ``pretension``:
  drawn in absolute units around the arm's (mean) value and applied as a factor on the arm's
  leaf (per-cable arrays keep their pattern; the tool inertia scales with its mass);
* ``link_mass``: a factor on every link's mass and inertia;
* ``hole_position``: manufacturing error of every hole of every disc, independently per
  crossing (W, N): radial ``dr ~ N(0, std)`` on ``hole_radius`` and tangential
  ``dt ~ N(0, std)`` on the circle (``hole_angle += dt / r``);
* ``joint_offset``: assembly error of every joint, modelled as a clocking error of the joint's
  discs about the link axis: ``hole_angle[:, j] += delta_j``, ``delta_j ~ N(0, std)`` (chosen
  so that every model - stiffness, friction, dynamics - sees it through the Arm's existing
  per-crossing leaves; a zero offset of the cross-axis angles themselves would need a new leaf).

Sample i draws from ``fold_in(fold_in(PRNGKey(seed), i), parameter index)``: its parameters
depend on (seed, i) only, not on the chunk size, the device count or the number of samples (the
first 100 samples of a 1000-sample run are those of the 100-sample run); results agree to
round-off across chunkings, devices and processes (`batch.map_samples`).

Sensitivities: ``d min_clearance / d p`` by reverse-mode autodiff through the rollout up to the
time of the smallest clearance (`montecarlo_run._sensitivities`: nothing later changes it) for
the first `sensitivity_samples` samples (when every sample gets one, the same program gives the
metrics and the value-only rollouts are skipped), per parameter p of the scalar vector
below (for the two error fields, p scales the sample's error pattern, so the derivative is
the linearized effect of that sample's errors). Reported as the mean gradient and the
"one-sigma effect": mean gradient x standard deviation for scalar parameters, RMS of the
derivative for the fields.

Modules: the study file in `montecarlo_study`, the sampling in `montecarlo_sampling`, the plans
and the sharded runs in `montecarlo_run`, the figures in `montecarlo_figures`; here the summary
(`summarize`, `wilson_interval`) and the `MonteCarloRun` command, with their public names
re-exported.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from sccm_jax.batch import device_summary, sample_mesh
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import body_names
from sccm_jax.sim.settings import FAILURES
from sccm_jax.studies.montecarlo_figures import histograms, sensitivity_figure
from sccm_jax.studies.montecarlo_run import (  # noqa: F401 (re-exported)
    Setup,
    prepare,
    run_samples,
    run_sensitivities,
    sample_rollout,
    sample_sizes,
)
from sccm_jax.studies.montecarlo_sampling import (  # noqa: F401 (re-exported)
    Distributions,
    Draw,
    distributions,
    draw,
    perturbed_arm,
)
from sccm_jax.studies.montecarlo_study import (  # noqa: F401 (re-exported)
    FIELDS,
    MAX_FACTOR,
    PARAMETERS,
    PLANS,
    SCALARS,
    UNITS,
    Z95,
    Distribution,
    MonteCarloStudy,
    load_study,
    nominal_values,
    study_from_dict,
)
from sccm_jax.studies.slit import crossing_sample  # noqa: F401 (re-exported)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(study: MonteCarloStudy, arm: Arm, res: dict, grads: np.ndarray | None) -> dict:
    """Statistics of a run: P(contact) with its Wilson interval, distributions, failed samples,
    sensitivities."""
    n = res["values"].shape[0]
    diverged = res["failure"] != 0
    ok = ~diverged
    contact = res["contact"].astype(bool) & ok
    n_ok = int(ok.sum())
    lo, hi = wilson_interval(int(contact.sum()), n_ok)
    fail = contact | diverged
    flo, fhi = wilson_interval(int(fail.sum()), n)
    names = body_names(arm)

    def stats(x):
        x = np.asarray(x)[ok]
        if x.size == 0:
            return None
        q = np.quantile(x, [0.05, 0.5, 0.95])
        return {
            "mean": float(x.mean()),
            "std": float(x.std()),
            "min": float(x.min()),
            "max": float(x.max()),
            "q05": float(q[0]),
            "median": float(q[1]),
            "q95": float(q[2]),
        }

    failed = []
    for i in np.flatnonzero(fail):
        row = {
            "index": int(i),
            "parameters": dict(zip(PARAMETERS, res["values"][i].tolist(), strict=True)),
        }
        if diverged[i]:
            row["failure"] = (
                f"simulation {FAILURES[int(res['failure'][i])]} at "
                f"t = {float(res['failure_time'][i]):.3f} s"
            )
        else:
            b = int(res["first_contact_body"][i])
            row["failure"] = (
                f"contact of {names[b]} at t = {float(res['first_contact_time'][i]):.3f} s"
            )
            row["min_clearance_m"] = float(res["min_clearance"][i])
        failed.append(row)
    out = {
        "samples": n,
        "simulated": n_ok,
        "diverged": int(diverged.sum()),
        "contacts": int(contact.sum()),
        "p_contact": (int(contact.sum()) / n_ok) if n_ok else None,
        "p_contact_wilson95": [lo, hi],
        "p_failure": int(fail.sum()) / n,
        "p_failure_wilson95": [flo, fhi],
        "entered": int((res["entered"].astype(bool) & ok).sum()),
        "amplitude_m": stats(res["amplitude"]),
        "max_deviation_m": stats(res["max_deviation"]),
        "min_clearance_m": stats(res["min_clearance"]),
        "failed_samples": failed,
    }
    if grads is not None and grads.shape[0]:
        good = np.all(np.isfinite(grads), axis=1) & ok[: grads.shape[0]]
        g = grads[good]
        sens = {}
        for q, p in enumerate(PARAMETERS):
            d = study.distribution(p)
            mean = float(g[:, q].mean()) if g.size else float("nan")
            if d is None:
                effect = None
            elif p in FIELDS:
                effect = float(np.sqrt(np.mean(g[:, q] ** 2)))
            else:
                effect = mean * d.sigma * float(nominal_values(arm)[q])
            sens[p] = {
                "mean_gradient": mean,
                "unit": f"m per {UNITS[p]}",
                "one_sigma_effect_m": effect,
            }
        out["sensitivity_samples"] = int(good.sum())
        out["sensitivities"] = sens
    return out


class MonteCarloRun(NamedTuple):
    """`sccm montecarlo` as a `studies.base.CommandStudy` (run by `app.runner.run_command`):
    the samples (and sensitivities), samples.npz and the figures. mesh: default every device;
    progress(done, n) after each chunk (sensitivity_progress: of the sensitivities); setup: a
    prepared `Setup` (default: `prepare`). A batch wider than one device's share of the
    samples is narrowed to it (`sample_sizes`)."""

    study: MonteCarloStudy
    arm: Arm
    config: str = ""
    mesh: object = None
    progress: object = None
    setup: Setup | None = None
    sensitivity_progress: object = None
    command: str = "montecarlo"
    phase: object = None  # phase(label, name) -> context manager (app.progress heartbeat)

    def _phase(self, label: str, name: str):
        import contextlib

        return contextlib.nullcontext() if self.phase is None else self.phase(label, name)

    def _mesh(self):
        return sample_mesh() if self.mesh is None else self.mesh

    def _sizes(self) -> dict:
        s = self.study
        return sample_sizes(s.samples, s.chunk, s.batch, self._mesh().devices.size)

    def _sized(self) -> MonteCarloStudy:
        """The study with the batch it runs with (`sample_sizes`)."""
        return dataclasses.replace(self.study, batch=self._sizes()["batch_used"])

    def inputs(self) -> dict:
        from sccm_jax.app import io

        study, arm = self._sized(), self.arm
        return io.study_inputs(
            study,
            self.config,
            arm,
            samples=study.samples,
            chunk=study.chunk,
            batch=study.batch,
            devices=device_summary(self._mesh()),
            nominal_values=dict(
                zip(SCALARS, np.asarray(nominal_values(arm)).tolist(), strict=True)
            ),
        )

    def run(self) -> dict:
        study, arm, mesh = self._sized(), self.arm, self._mesh()
        t0 = time.perf_counter()
        setup = prepare(study, arm) if self.setup is None else self.setup
        t_plan = time.perf_counter() - t0
        t0 = time.perf_counter()
        stamps = []

        def tick(done: int, n: int) -> None:
            stamps.append((done, time.perf_counter() - t0))
            if self.progress is not None:
                self.progress(done, n)

        n_sens = min(study.sensitivity_samples, study.samples)
        res = grads = None
        if n_sens < study.samples:  # else the sensitivity pass gives every sample's metrics
            with self._phase(f"{study.samples} samples (the first chunk compiles)", "samples"):
                res = run_samples(study, setup, study.samples, study.chunk, mesh, tick)
        t_samples = 0.0 if res is None else time.perf_counter() - t0
        t0 = time.perf_counter()
        if n_sens:
            small = dataclasses.replace(study, batch=min(study.batch, n_sens))
            what = "samples and their" if res is None else "the first samples'"
            label = f"{n_sens} {what} sensitivities (reverse mode; the first chunk compiles)"
            with self._phase(label, "sensitivities"):
                res_sens, grads = run_sensitivities(
                    small, setup, n_sens, min(study.chunk, n_sens), mesh, self.sensitivity_progress
                )
            res = res_sens if res is None else res
        t_sens = time.perf_counter() - t0
        t0 = time.perf_counter()
        others = {}  # the same samples under the plan's simpler stages (compare_plans)
        plans = setup.plans or {}
        for name, motor in plans.items() if study.compare_plans else ():
            if name != study.plan and not np.array_equal(motor, plans[study.plan]):
                crossing = setup.crossing._replace(motor=jnp.asarray(motor))
                other = dataclasses.replace(setup, crossing=crossing)
                others[name] = run_samples(study, other, study.samples, study.chunk, mesh)
        seconds = {"plan": t_plan, "samples": t_samples, "sensitivities": t_sens}
        seconds["compared_plans"] = time.perf_counter() - t0
        return {
            "samples": res,
            "gradients": grads,
            "seconds": seconds,
            "stamps": stamps,
            "compared": others,
            "setup": setup,
        }

    def summarize(self, raw: dict, seconds: float) -> dict:
        study, stamps, t = self._sized(), raw["stamps"], raw["seconds"]
        summary = summarize(study, self.arm, raw["samples"], raw["gradients"])
        summary["plan"] = study.plan
        setup = raw.get("setup")
        if setup is not None and setup.plan_method is not None:
            summary["plan_method"] = setup.plan_method
        if raw.get("compared"):  # P(contact) of every plan on the same samples
            keys = ("p_contact", "p_contact_wilson95", "contacts", "simulated", "diverged")
            summary["plans"] = {study.plan: {k: summary[k] for k in keys}}
            for name, res in raw["compared"].items():
                s = summarize(study, self.arm, res, None)
                summary["plans"][name] = {k: s[k] for k in keys} | {
                    "max_deviation_m": s["max_deviation_m"],
                    "min_clearance_m": s["min_clearance_m"],
                }
        summary["seconds"] = t
        # compilation included; the sensitivity pass when it gave the samples
        summary["samples_per_second"] = study.samples / (t["samples"] or t["sensitivities"])
        n_sens = min(study.sensitivity_samples, study.samples)
        summary["sizes"] = self._sizes() | {"sensitivity_samples": n_sens}
        if len(stamps) > 1:  # the chunks after the first (compiled) one
            (n1, t1), (n2, t2) = stamps[0], stamps[-1]
            summary["samples_per_second_after_first_chunk"] = (n2 - n1) / (t2 - t1)
        raw["summary"] = summary  # the sensitivity figure draws from it
        return summary

    def figures(self, raw: dict, out_dir: Path) -> list[str]:
        from sccm_jax.app import io

        study, res, grads = self.study, raw["samples"], raw["gradients"]
        out_dir = Path(out_dir)
        io.write_npz(
            out_dir / "samples.npz",
            parameter_names=np.asarray(PARAMETERS),
            **res,
            **({"clearance_gradients": grads} if grads is not None else {}),
        )
        files = []
        setup = raw.get("setup")
        if setup is not None and setup.plans is not None and study.plan != "open_loop":
            motors = {f"motor_{k}": v for k, v in setup.plans.items()}
            io.write_npz(out_dir / "plans.npz", time=np.asarray(setup.crossing.time), **motors)
            files.append("plans.npz")
        figs = histograms(res, out_dir, f"{study.name}: {study.samples} samples, seed {study.seed}")
        figs += sensitivity_figure(raw["summary"], out_dir)
        return ["samples.npz", *files, *[Path(f).name for f in figs]]

    def lines(self, res: dict) -> list[str]:
        """What `sccm montecarlo` prints."""
        study = self.study
        lo, hi = res["p_contact_wilson95"]
        p = res["p_contact"]
        sizes, sec = res["sizes"], res["seconds"]
        padded = sizes["samples_computed"] - sizes["samples"]
        out = [
            f"study {study.name} ({study.plan} plan): {res['samples']} samples, seed "
            f"{study.seed}, {res['samples_per_second']:.2f} samples/s "
            f"({sec['samples'] or sec['sensitivities']:.1f} s, compilation included)"
        ]
        if sizes["batch_used"] != sizes["batch_requested"] or padded:
            out.append(
                f"  batch {sizes['batch_used']} per device (study: {sizes['batch_requested']}); "
                f"{sizes['samples_computed']} computed, {padded} padding samples dropped"
            )
        if sizes["sensitivity_samples"]:
            both = " (the samples' metrics from the same pass)" if not sec["samples"] else ""
            out.append(
                f"  sensitivities (reverse mode) of the first {sizes['sensitivity_samples']} "
                f"samples: {sec['sensitivities']:.1f} s{both}"
            )
        out.append(
            f"P(contact) = {'n/a' if p is None else f'{p:.4f}'} (95 % Wilson [{lo:.4f}, "
            f"{hi:.4f}]) over {res['simulated']} simulated samples; {res['diverged']} diverged"
        )
        for name, other in res.get("plans", {}).items():
            if name != study.plan:
                lo, hi = other["p_contact_wilson95"]
                p = other["p_contact"]
                out.append(
                    f"  same samples, {name} plan: P(contact) = "
                    f"{'n/a' if p is None else f'{p:.4f}'} (95 % Wilson [{lo:.4f}, {hi:.4f}])"
                )
        a = res["amplitude_m"]
        if a is not None:
            out.append(
                f"amplitude after entry: median {1e3 * a['median']:.2f} mm, q95 "
                f"{1e3 * a['q95']:.2f} mm"
            )
        return out
