"""`sccm` command line: argument parsing, output folders and summaries; the work is the library's.

Conventions of every command: ``--config`` (default configs/paper.toml), ``--out DIR`` (default
``out/<command>``) holding ``summary.json`` with the inputs and key numbers, exit code 0 only on
success, errors as one line unless ``--debug``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sccm_jax.app import interrupt
from sccm_jax.config.arm import DEFAULT_CONFIG
from sccm_jax.errors import InputError, SccmError

Handler = Callable[[argparse.Namespace], int]
_COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Handler, str]] = {}


def command(name: str, help: str, args: Callable[[argparse.ArgumentParser], None] | None = None):
    """Register a handler as ``sccm <name>``; `args` adds the command's own options."""

    def register(handler: Handler) -> Handler:
        _COMMANDS[name] = (args or (lambda p: None), handler, help)
        return handler

    return register


def parse_floats(text: str, name: str, count: int | None = None) -> np.ndarray:
    """'1,2,3' -> array; InputError naming the option when malformed or of the wrong length."""
    try:
        vals = np.asarray([float(v) for v in text.replace(" ", "").split(",") if v != ""])
    except ValueError:
        raise InputError(name, f"expected comma-separated numbers, got {text!r}") from None
    if count is not None and vals.size != count:
        raise InputError(name, f"expected {count} numbers, got {vals.size}")
    if not np.all(np.isfinite(vals)):
        raise InputError(name, "values must be finite")
    return vals


def write_animation(args: argparse.Namespace, arm, rollout: Path, out: Path) -> Path | None:
    """`render.animate_file` of a saved rollout into `out` (unless --no-animation); one line."""
    if getattr(args, "no_animation", False):
        return None
    import time

    from sccm_jax.app import render

    start = time.perf_counter()
    res = render.animate_file(arm, rollout, out)
    how = res["backend"] + (" (no OpenGL: matplotlib fallback)" if res["fallback_reason"] else "")
    print(
        f"animation {res['path']}: {res['frames']} frames, {how}, "
        f"{time.perf_counter() - start:.1f} s"
    )
    return res["path"]


def _animation_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-animation", action="store_true", help="skip the GIF of the rollout (animation.gif)"
    )


def _phase(args: argparse.Namespace, label: str, *inputs):
    """A progress phase of this command: heartbeat lines, ETA from its last run with the same
    config, inputs and --quick (app.progress)."""
    from sccm_jax.app.progress import phase

    quick = "quick" if getattr(args, "quick", False) else "full"
    return phase(label, key=":".join([args.command, str(args.config), *map(str, inputs), quick]))


def out_dir(args: argparse.Namespace) -> Path:
    return Path(args.out) if args.out else Path("out") / args.command


# ------------------------------------------------------------------------------------------
# sccm kinematics
# ------------------------------------------------------------------------------------------


def _kinematics_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--segment-angles-deg",
        required=True,
        help="bending angles per segment, 'alpha_0,beta_0,alpha_1,beta_1,...' [deg]; "
        "each joint of segment s turns alpha_s/n_s about its y axis and beta_s/n_s about x",
    )
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")


@command("kinematics", "cable lengths and end pose of one configuration (Sec. 2)", _kinematics_args)
def cmd_kinematics(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app.runner import run_command
    from sccm_jax.studies.kinematics import KinematicsStudy

    arm = sj.load_arm(args.config)
    seg = parse_floats(args.segment_angles_deg, "--segment-angles-deg", 2 * arm.n_segments)
    res = run_command(KinematicsStudy(arm, seg.reshape(-1, 2), args.config), out_dir(args))
    if args.json:
        from sccm_jax.app.io import to_jsonable

        inputs = {"config": args.config, "segment_angles_deg": seg.reshape(-1, 2)}
        print(json.dumps(to_jsonable({"inputs": inputs, **res.raw}), indent=2))
    else:
        print("\n".join(res.lines))
        print(f"summary: {out_dir(args) / 'summary.json'}")
    return 0


# ------------------------------------------------------------------------------------------
# sccm export-mjcf
# ------------------------------------------------------------------------------------------


def _export_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-tool", action="store_true", help="leave out the end tool body")
    p.add_argument(
        "--springs",
        action="store_true",
        help="give the cable tendons their stiffness (driving: k_y [N/m], rest length at the "
        "configured pretension at theta = 0; linkage: fixed tendons, k_c [N m/rad])",
    )


@command(
    "export-mjcf",
    "write the arm as MuJoCo MJCF, <out>/arm.xml (python -m mujoco.viewer --mjcf FILE)",
    _export_args,
)
def cmd_export_mjcf(args: argparse.Namespace) -> int:
    import mujoco

    import sccm_jax as sj
    from sccm_jax.app import io
    from sccm_jax.model import mjcf

    arm = sj.load_arm(args.config)
    xml = mjcf.export_mjcf(arm, tool=not args.no_tool, springs=args.springs)
    model = mujoco.MjModel.from_xml_string(xml)  # compile before writing: never a broken file
    path = out_dir(args) / "arm.xml"
    io.write_text(path, xml)
    io.write_summary(
        out_dir(args),
        "export-mjcf",
        {"config": args.config, "tool": not args.no_tool, "springs": args.springs},
        {
            "file": str(path),
            "nq": model.nq,
            "nbody": model.nbody,
            "ntendon": model.ntendon,
            "nu": model.nu,
            "timestep_s": model.opt.timestep,
        },
    )
    print(
        f"wrote {path}: {model.nbody - 1} bodies, {model.nq} hinges, {model.ntendon} "
        f"tendons, {model.nu} motors, step {1e3 * model.opt.timestep:g} ms"
    )
    return 0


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
# sccm slit, sccm montecarlo, sccm tune (studies of issue 6)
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


# ------------------------------------------------------------------------------------------
# sccm configs, sccm replay
# ------------------------------------------------------------------------------------------


def _configs_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", help="a packaged config to print or copy, e.g. paper")
    p.add_argument("--copy", metavar="DEST", help="copy NAME to DEST (a file or a folder) to edit")
    p.add_argument("--force", action="store_true", help="overwrite DEST if it exists")


@command("configs", "list the packaged config files; print or copy one out to edit", _configs_args)
def cmd_configs(args: argparse.Namespace) -> int:
    from sccm_jax.app import io
    from sccm_jax.config import resources

    if args.name is None:
        if args.copy:
            raise InputError("--copy", "name the config to copy: sccm configs NAME --copy DEST")
        print(f"packaged configs (in {resources.packaged_root()}):")
        for name in resources.packaged_configs():
            print(f"  {name.removesuffix('.toml'):32s} {resources.description(name)}")
        print(
            "pass a name or a path to --config (arms), --scenario or --study; "
            "copy one out to edit: sccm configs NAME --copy DEST"
        )
        return 0
    src = resources.packaged_path(args.name)
    if src is None:
        raise InputError("name", f"no packaged config {args.name!r} (sccm configs lists them)")
    if not args.copy:
        sys.stdout.write(src.read_text())
        return 0
    dest = Path(args.copy)
    if dest.is_dir():
        dest = dest / src.name
    if dest.exists() and not args.force:
        raise InputError("--copy", f"{dest} exists (--force overwrites it)")
    io.write_text(dest, src.read_text())
    print(
        f"copied {args.name} to {dest}: edit it, then pass --config {dest} (or --study/--scenario)"
    )
    return 0


def _replay_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a saved rollout: trajectory.npz (simulate) or series.npz (slit)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (x real time)")
    p.add_argument("--loop", action="store_true", help="play again until the window is closed")
    p.add_argument(
        "--animation", metavar="FILE", help="write a .gif or .mp4 instead of opening the viewer"
    )


@command(
    "replay", "replay a saved rollout in the MuJoCo viewer (or write an animation)", _replay_args
)
def cmd_replay(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app import render

    arm = sj.load_arm(args.config)
    if args.speed <= 0:
        raise InputError("--speed", f"must be positive, got {args.speed}")
    if args.animation:
        rollout = render.load_rollout(args.file)
        res = render.render_rollout(
            arm,
            rollout["time"],
            rollout["theta"],
            args.animation,
            slit=rollout["slit"],
            speed=args.speed,
        )
        print(
            f"wrote {res['path']}: {res['frames']} frames, {res['width']} x {res['height']} "
            f"({res['backend']} renderer)"
        )
        return 0
    render.replay(args.file, arm, speed=args.speed, loop=args.loop)
    return 0


# ------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from sccm_jax import __version__

    parser = argparse.ArgumentParser(
        prog="sccm", description="Differentiable simulator of cable-driven continuous manipulators"
    )
    parser.add_argument("--version", action="version", version=f"sccm_jax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (add_args, _, help_text) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument(
            "--config", default=DEFAULT_CONFIG, help=f"arm config TOML (default {DEFAULT_CONFIG})"
        )
        p.add_argument("--out", default=None, help=f"output folder (default out/{name})")
        p.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
        p.add_argument(
            "--no-cache",
            action="store_true",
            help="no persistent compilation cache (default: on, in $XDG_CACHE_HOME/sccm_jax/jax "
            "or ~/.cache/sccm_jax/jax; SCCM_NO_CACHE=1 also turns it off)",
        )
        p.add_argument(
            "--quiet", action="store_true", help="no progress lines (results and errors only)"
        )
        add_args(p)
    return parser


def _join_negative_values(argv: list[str]) -> list[str]:
    """'--opt -1,2' -> '--opt=-1,2': argparse would read a leading '-' as an option."""
    out: list[str] = []
    for tok in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and re.match(r"^-[\d.]", tok):
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


def check_common_options(args: argparse.Namespace) -> None:
    """Options shared by several commands, checked before anything is loaded or computed:
    ``--out`` (not empty, not an existing file), ``--seed`` (0 .. 2**32 - 1, as in a study
    file), ``--samples`` (1 .. config.fields.SAMPLES_MAX)."""
    from sccm_jax.config.fields import SAMPLES_MAX, SEED_MAX

    out = getattr(args, "out", None)
    if out is not None:
        if not out.strip():
            raise InputError("--out", "must not be empty (leave it out for the default)")
        if Path(out).exists() and not Path(out).is_dir():
            raise InputError("--out", f"{out} exists and is not a folder")
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed <= SEED_MAX:
        raise InputError("--seed", f"must be an integer in [0, 2**32 - 1], got {seed}")
    samples = getattr(args, "samples", None)
    if samples is not None and not 1 <= samples <= SAMPLES_MAX:
        raise InputError("--samples", f"must be in [1, {SAMPLES_MAX:g}], got {samples}")


def main(argv: list[str] | None = None) -> int:
    """Run one command; exit status 0 on success, 2 on bad input, 130 / 143 when interrupted
    by SIGINT / SIGTERM (sccm_jax/app/interrupt.py: immediate, complete files only)."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(_join_negative_values(argv))
    _, handler, _ = _COMMANDS[args.command]
    from sccm_jax.app import compile_cache, progress

    compile_cache.setup(no_cache=args.no_cache)
    progress.set_quiet(args.quiet)
    ours = interrupt.install(f"sccm {args.command}")
    try:
        check_common_options(args)
        import contextlib

        from sccm_jax.app import distributed, io

        # one folder per run, owned by process 0 (the others write nothing)
        writer = distributed.writes_output(args)
        folder = io.run_folder(out_dir(args), args.command) if writer else contextlib.nullcontext()
        with folder:
            return handler(args)
    except (SccmError, OSError) as e:
        if args.debug:
            raise
        print(f"sccm {args.command}: error: {e}", file=sys.stderr)
        return 2
    finally:
        if ours:  # called in-process (tests): give the caller its handlers back
            interrupt.uninstall()


if __name__ == "__main__":
    sys.exit(main())
