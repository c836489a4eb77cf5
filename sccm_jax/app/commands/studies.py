"""`sccm montecarlo`, `sccm tune`, `sccm identify`, `sccm reproduce`: the studies of issue 6 and
the report."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sccm_jax.app.commands import _phase, command, out_dir, write_animation
from sccm_jax.errors import InputError

# ------------------------------------------------------------------------------------------
# sccm montecarlo, sccm tune (studies of issue 6)
# ------------------------------------------------------------------------------------------


def _montecarlo_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--study", required=True, help="study TOML, e.g. configs/studies/slit_mc.toml")
    p.add_argument("--samples", type=int, default=None, help="override the study's samples")
    p.add_argument("--seed", type=int, default=None, help="override the study's seed")
    p.add_argument("--chunk", type=int, default=None, help="override samples per compiled call")
    p.add_argument("--batch", type=int, default=None, help="override samples vmap-ed per device")
    p.add_argument(
        "--sensitivity-samples", type=int, default=None, help="override sensitivity_samples"
    )
    p.add_argument("--quick", action="store_true", help="use the scenario's [quick] settings")
    p.add_argument(
        "--animate-sample",
        default=None,
        metavar="I",
        help="also simulate sample I again and write sample_I.npz and sample_I.gif "
        "('worst': the sample with the smallest clearance)",
    )
    p.add_argument(
        "--plan",
        choices=("open_loop", "feedforward", "refined", "compensated"),
        default=None,
        help="override the study's plan (friction-aware plan of the nominal arm: feedforward, "
        "refined = feedforward + refinement, compensated = the scenario's [compensation] table)",
    )
    p.add_argument(
        "--plan-file",
        default=None,
        help="take the plan's take-ups from a plans.npz made earlier (time, motor_<plan>)",
    )
    p.add_argument(
        "--compare-plans",
        action="store_true",
        help="also run the same samples under the plan's simpler stages (open loop, feedforward)",
    )
    from sccm_jax.app import distributed

    distributed.add_arguments(p)


@command(
    "montecarlo",
    "Monte-Carlo robustness of the slit crossing, sharded over all devices",
    _montecarlo_args,
)
def cmd_montecarlo(args: argparse.Namespace) -> int:
    import dataclasses

    import sccm_jax as sj
    from sccm_jax.app import distributed
    from sccm_jax.app.runner import print_result, run_command
    from sccm_jax.batch import is_writer
    from sccm_jax.studies.montecarlo import MonteCarloRun, load_study, prepare

    distributed.initialize_from_args(args)
    arm = sj.load_arm(args.config)
    study = load_study(args.study, arm)
    changes = {
        k: v
        for k, v in {
            "samples": args.samples,
            "seed": args.seed,
            "chunk": args.chunk,
            "batch": args.batch,
            "sensitivity_samples": args.sensitivity_samples,
        }.items()
        if v is not None
    }
    for k, v in changes.items():
        if v < (0 if k in ("seed", "sensitivity_samples") else 1):
            raise InputError(f"--{k.replace('_', '-')}", f"must not be {v}")
    study = dataclasses.replace(study, quick=study.quick or args.quick, **changes)
    if args.plan is not None:
        study = dataclasses.replace(study, plan=args.plan)
    if args.plan_file is not None:
        study = dataclasses.replace(study, plan_file=args.plan_file)
    if args.compare_plans:
        study = dataclasses.replace(study, compare_plans=True)
    out = out_dir(args)

    from sccm_jax.app.progress import Progress

    bar = Progress("samples (the first chunk includes compilation)", study.samples)

    def progress(done: int, n: int) -> None:
        bar.update(done, n)

    n_sens = min(study.sensitivity_samples, study.samples)
    sens_bar = Progress("sensitivities (reverse mode, first chunk compiles)", max(n_sens, 1))
    setup = prepare(study, arm)
    writer = is_writer()
    study_run = MonteCarloRun(
        study,
        arm,
        args.config,
        progress=progress if writer else None,
        setup=setup,
        sensitivity_progress=(lambda done, n: sens_bar.update(done, n)) if writer else None,
        phase=(lambda label, name: _phase(args, label, args.study, name, study.samples, n_sens))
        if writer
        else None,
    )
    print_result(run_command(study_run, out), out)
    if writer and args.animate_sample is not None:
        _animate_sample(args, study, setup, out)
    return 0


def _animate_sample(args, study, setup, out: Path) -> None:
    """Simulate one Monte-Carlo sample again (its series are not kept) and animate it."""
    from sccm_jax.app import io
    from sccm_jax.app.progress import phase
    from sccm_jax.studies.montecarlo import sample_rollout
    from sccm_jax.studies.slit import SLIT_FIELDS

    if args.animate_sample == "worst":
        with np.load(out / "samples.npz") as z:
            clearance = np.where(z["failure"] == 0, z["min_clearance"], np.inf)
        index = int(np.argmin(clearance))
    else:
        try:
            index = int(args.animate_sample)
        except ValueError:
            raise InputError("--animate-sample", "a sample index or 'worst'") from None
    if not 0 <= index < study.samples:
        raise InputError("--animate-sample", f"sample {index} is not in 0..{study.samples - 1}")
    with phase(f"sample {index}: simulating it again (compilation included)"):
        r = sample_rollout(study, setup, index)
    path = out / f"sample_{index}.npz"
    slit = {f"slit_{f}": np.asarray(getattr(r["slit"], f)) for f in SLIT_FIELDS}
    io.write_npz(path, time=r["time"], theta=r["theta"], **slit)
    write_animation(args, r["arm"], path, out / f"sample_{index}.gif")


def _tune_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--study", required=True, help="tuning TOML, e.g. configs/studies/tune_*.toml")
    p.add_argument("--steps", type=int, default=None, help="override the optimizer's steps")
    p.add_argument("--seed", type=int, default=None, help="override the random-search seed")
    p.add_argument("--quick", action="store_true", help="use the scenario's [quick] settings")


@command("tune", "gradient-based tension tuning against a random search", _tune_args)
def cmd_tune(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app.runner import print_result, run_command
    from sccm_jax.studies.tune import TuneRun, load_study

    arm = sj.load_arm(args.config)
    study = load_study(args.study, arm, steps=args.steps, seed=args.seed, quick=args.quick)
    out = out_dir(args)
    with _phase(args, f"tune {study.name}: Adam and the random search", args.study):
        res = run_command(TuneRun(study, arm, config=args.config), out)
    print_result(res, out)
    return 0


# ------------------------------------------------------------------------------------------
# sccm identify
# ------------------------------------------------------------------------------------------


def _identify_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--targets",
        default="configs/studies/identify_paper.toml",
        help="parameters (bounds) and target numbers TOML (default: the paper's Eq. 35, "
        "Table 3, Fig. 9 in configs/studies/identify_paper.toml)",
    )
    p.add_argument("--steps", type=int, default=None, help="override the Adam steps")
    p.add_argument("--quick", action="store_true", help="use the file's [quick] settings")


@command(
    "identify",
    "fit unstated arm values (disc offset, cable area, ...) to target stiffness / frequencies",
    _identify_args,
)
def cmd_identify(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app.runner import print_result, run_command
    from sccm_jax.studies.identify import IdentifyStudy
    from sccm_jax.studies.identify_problem import load_problem

    if args.steps is not None and args.steps < 1:
        raise InputError("--steps", f"must be at least 1, got {args.steps}")
    arm = sj.load_arm(args.config)
    problem = load_problem(args.targets, arm, quick=args.quick, steps=args.steps)
    out = out_dir(args)
    with _phase(args, f"identify {problem.name}", args.targets):
        res = run_command(IdentifyStudy(arm, problem, args.config), out)
    print_result(res, out)
    return 0


# ------------------------------------------------------------------------------------------
# sccm reproduce
# ------------------------------------------------------------------------------------------


def _reproduce_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="coarser sweeps and shorter horizons")
    p.add_argument("--only", default="", help="comma-separated study names to run (default: all)")


@command("reproduce", "run the paper's studies and write out/reproduce/report.md", _reproduce_args)
def cmd_reproduce(args: argparse.Namespace) -> int:
    from sccm_jax.app.report import reproduce

    only = [s for s in args.only.split(",") if s]
    report = reproduce(args.config, out_dir(args), quick=args.quick, only=only)
    return 0 if report["complete"] else 1  # every study ran and filled its paper rows
