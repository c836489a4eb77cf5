"""`sccm kinematics` and `sccm export-mjcf`: one configuration of the arm, and the arm as MJCF."""

from __future__ import annotations

import argparse
import json

from sccm_jax.app.commands import command, out_dir, parse_floats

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
