"""`sccm sweep`, `sccm simulate`, `sccm slit`: batched statics and the rollouts of Sec. 5."""

from __future__ import annotations

import argparse
from pathlib import Path

from sccm_jax.app.commands import _animation_arg, _phase, command, out_dir, write_animation

# ------------------------------------------------------------------------------------------
# sccm sweep
# ------------------------------------------------------------------------------------------


def _sweep_args(p: argparse.ArgumentParser) -> None:
    from sccm_jax.app import distributed

    p.add_argument(
        "--study",
        required=True,
        help="study TOML, e.g. configs/studies/tension_sweep.toml (output: out/sweep)",
    )
    distributed.add_arguments(p)


@command(
    "sweep",
    "batched end stiffness / frequency sweep over tension and configuration (Sec. 5.2-5.3)",
    _sweep_args,
)
def cmd_sweep(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app import distributed
    from sccm_jax.app.runner import print_result, run_command
    from sccm_jax.studies.sweep import SweepRun, load_study

    distributed.initialize_from_args(args)
    study = load_study(args.study)
    arm = sj.load_arm(args.config)
    out = out_dir(args)
    with _phase(args, f"sweep {study.name}", args.study):
        res = run_command(SweepRun(arm, study, args.config), out)
    print_result(res, out)
    return 0


# ------------------------------------------------------------------------------------------
# sccm simulate (task-trajectory dynamics, Sec. 5.4)
# ------------------------------------------------------------------------------------------


def _simulate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="configs/scenarios/paper_trajectory.toml",
        help="trajectory scenario TOML (waypoints, integrator, step; output: out/simulate)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the Fig. 12-21 figures")
    _animation_arg(p)


@command("simulate", "plan and simulate a task trajectory (Sec. 5.4, Fig. 10-21)", _simulate_args)
def cmd_simulate(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app.io import print_progress
    from sccm_jax.app.runner import print_result, run_command
    from sccm_jax.studies.trajectory import SimulateStudy

    arm = sj.load_arm(args.config)
    scenario = sj.load_scenario(args.scenario)
    out = out_dir(args)
    study = SimulateStudy(
        arm, scenario, args.config, args.scenario, print_progress, not args.no_figures
    )

    def animation(out: Path) -> list:
        path = write_animation(
            args, scenario.arm_for(arm), out / "trajectory.npz", out / "animation.gif"
        )
        return [path] if path else []

    with _phase(args, f"simulate {scenario.name} (compilation included)", args.scenario):
        res = run_command(study, out, extras=animation)
    print_result(res, out)
    return 0


# ------------------------------------------------------------------------------------------
# sccm slit
# ------------------------------------------------------------------------------------------


def _slit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="configs/scenarios/slit_crossing.toml",
        help="slit-crossing scenario TOML (output: out/slit)",
    )
    p.add_argument("--quick", action="store_true", help="the scenario's [quick] horizon and step")
    p.add_argument(
        "--plan",
        choices=("open_loop", "compensated"),
        default="open_loop",
        help="compensated: also the friction-aware plan (feedforward + refinement, the "
        "scenario's [compensation] table), in results['compensated']",
    )
    _animation_arg(p)


@command(
    "slit", "simulate a slit crossing and check the clearances (Sec. 5.5, Fig. 23)", _slit_args
)
def cmd_slit(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app.runner import print_result, run_command
    from sccm_jax.studies.slit import SlitRun, load_scenario

    scenario = load_scenario(args.scenario, quick=args.quick)
    arm = sj.load_arm(args.config)
    out = out_dir(args)
    with _phase(args, f"slit crossing {scenario.name} (compilation included)", args.scenario):
        res = run_command(SlitRun(arm, scenario, args.config, plan=args.plan), out)
    write_animation(args, arm, out / "series.npz", out / "animation.gif")
    print_result(res, out)
    return 0
