"""Batched stiffness / modal sweeps over driving tension and configuration (paper Sec. 5.2-5.3).

The paper evaluates its stiffness model point by point; here every (configuration, tension)
sample of a sweep goes through one `jit(vmap(...))` function, in chunks of fixed size so that the
memory held at once is bounded (the last chunk is padded, so one compilation serves all chunks).

A study is a TOML file (see configs/studies/*.toml and `load_study`); `SweepRun` (run by
`app.runner.run_command`, which writes ``summary.json``: inputs, seed, versions, key numbers)
writes to its output folder ``results.npz`` (arrays indexed [configuration, tension]),
``results.csv`` (one row per sample) and the figures.

Assumption (the paper does not say otherwise): "the driving cable tension" of a sweep is the same
tension in all W driving cables.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.batch import map_samples
from sccm_jax.config.fields import number, read_toml
from sccm_jax.errors import ConfigError
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import joint_angles
from sccm_jax.model.modal import modes
from sccm_jax.model.stiffness import critical_tension, directional_stiffness, end_stiffness

TENSION_ASSUMPTION = "the same tension in all driving cables (assumed reading of the paper)"


# ------------------------------------------------------------------------------------------
# Chunked jit + vmap
# ------------------------------------------------------------------------------------------


def _row_sample(fn, data, i):
    """``fn(arm, *rows i)`` of ``data = (arm, batched)``: one sample for `batch.map_samples`."""
    arm, batched = data
    return fn(arm, *(b[i] for b in batched))


def chunked_map(fn, arm: Arm, *batched, chunk_size: int = 1024) -> Any:
    """Apply ``fn(arm, *sample)`` to every row of the `batched` arrays (leading axis B).

    `batch.map_samples` with a vmap as wide as the chunk: one compilation; chunks of
    `chunk_size` samples (the last one padded) bound the memory, split over the devices;
    results come back as NumPy arrays with leading axis B. `fn` should be a module-level
    function (the compiled form is cached on it).
    """
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be positive, got {chunk_size}")
    batched = tuple(jnp.asarray(b) for b in batched)
    n = batched[0].shape[0]
    if any(b.shape[0] != n for b in batched):
        raise ValueError(f"batched inputs differ in length: {[b.shape[0] for b in batched]}")
    size = min(chunk_size, n)
    return map_samples(_row_sample, n, size, data=(arm, batched), static=fn, batch=size)


# ------------------------------------------------------------------------------------------
# Per-sample quantities
# ------------------------------------------------------------------------------------------

_AXES = np.eye(3)


def stiffness_sample(arm: Arm, theta: jax.Array, tension: jax.Array) -> dict:
    """End-stiffness quantities of one (theta (2N,), tension (W,)) sample, flags included."""
    es = end_stiffness(arm, theta, tension)
    axes = jnp.asarray(_AXES, dtype=theta.dtype)
    return {
        "positive_definite": es.positive_definite,
        "log_sigma": es.log_sigma,
        "passive_log_sigma": es.passive_log_sigma,
        "end_stiffness": es.total,
        "principal_stiffness": linalg.eigvalsh(jnp.nan_to_num(es.total)),
        "axis_stiffness": jax.vmap(lambda u: directional_stiffness(es.compliance, u))(axes),
    }


def modal_sample(arm: Arm, theta: jax.Array, tension: jax.Array, tool: bool) -> dict:
    """Signed natural frequencies [Hz] (negative = buckled mode) and the buckled-mode count."""
    m = modes(arm, theta, tension, tool=tool)
    return {"frequencies_hz": m.frequencies_hz, "n_buckled": m.n_buckled}


def _modal_no_tool(arm, theta, tension):
    return modal_sample(arm, theta, tension, False)


def _modal_tool(arm, theta, tension):
    return modal_sample(arm, theta, tension, True)


def _critical_uniform(arm, theta):
    return critical_tension(arm, theta, 1.0)


# ------------------------------------------------------------------------------------------
# Study description
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Study:
    """A sweep: configurations x driving tensions (same tension in every cable)."""

    name: str
    description: str
    tensions_n: np.ndarray  # (T,) [N]
    paper_eq33: bool
    segment_angles_deg: np.ndarray  # (C_explicit, S, 2) or empty
    random_count: int
    random_max_deg: float
    seed: int
    chunk_size: int
    n_modes: int  # lowest frequencies stored; 0: no modal analysis
    tool: bool
    source: str

    def configurations(self, arm: Arm) -> tuple[np.ndarray, list[str]]:
        """(C, S, 2) segment angles [rad] and a label per configuration."""
        from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG

        s = arm.n_segments
        seg, labels = [], []
        if self.paper_eq33:
            if CONFIGURATION_EQ33_DEG.shape[0] != s:
                raise ConfigError(
                    self.source, "configurations.paper_eq33", f"needs a 5-segment arm, not {s}"
                )
            seg.append(np.deg2rad(CONFIGURATION_EQ33_DEG))
            labels.append("eq33")
        for i, cfg in enumerate(self.segment_angles_deg):
            if cfg.shape != (s, 2):
                raise ConfigError(
                    self.source,
                    "configurations.segment_angles_deg",
                    f"entry {i} has shape {cfg.shape}, the arm needs ({s}, 2)",
                )
            seg.append(np.deg2rad(cfg))
            labels.append(f"explicit{i}")
        rng = np.random.default_rng(self.seed)
        for i in range(self.random_count):
            seg.append(np.deg2rad(rng.uniform(-self.random_max_deg, self.random_max_deg, (s, 2))))
            labels.append(f"random{i}")
        return np.asarray(seg).reshape(-1, s, 2), labels


_STUDY_KEYS = {
    "": {"name", "description", "seed", "chunk_size"},
    "tension": {"start_n", "stop_n", "count", "values_n"},
    "configurations": {"paper_eq33", "segment_angles_deg", "random_count", "random_max_deg"},
    "modal": {"modes", "tool"},
}


def load_study(path: str | Path) -> Study:
    """Read and validate a study TOML; `ConfigError` names the file, the key and the reason."""
    data, src = read_toml(path)
    return study_from_dict(data, source=src)


def study_from_dict(data: dict, source: str = "<dict>") -> Study:
    """Validate a parsed study mapping (see `load_study`)."""
    for key, val in data.items():
        if isinstance(val, dict):
            if key not in _STUDY_KEYS or key == "":
                raise ConfigError(
                    source, key, "unknown section (known: tension, configurations, modal)"
                )
            for sub in val:
                if sub not in _STUDY_KEYS[key]:
                    raise ConfigError(source, f"{key}.{sub}", "unknown key")
        elif key not in _STUDY_KEYS[""]:
            raise ConfigError(source, key, "unknown key")

    def num(table: dict, key: str, where: str, default=None, integer=False, lo=None) -> float:
        if key not in table:
            if default is None:
                raise ConfigError(source, where, "missing required key")
            return default
        return number(table[key], source, where, lo=lo, integer=integer)

    name = data.get("name")
    if (
        not isinstance(name, str)
        or not name
        or not name.replace("_", "").replace("-", "").isalnum()
    ):
        raise ConfigError(source, "name", "must be a non-empty name of letters, digits, _ or -")
    ten = data.get("tension", {})
    if "values_n" in ten:
        vals = ten["values_n"]
        if not isinstance(vals, list) or not vals:
            raise ConfigError(source, "tension.values_n", "must be a non-empty list of numbers")
        tensions = np.asarray([num({"v": v}, "v", "tension.values_n", lo=0.0) for v in vals])
        if any(k in ten for k in ("start_n", "stop_n", "count")):
            raise ConfigError(
                source, "tension.values_n", "give either values_n or start/stop/count"
            )
    else:
        start = num(ten, "start_n", "tension.start_n", lo=0.0)
        stop = num(ten, "stop_n", "tension.stop_n", lo=0.0)
        count = num(ten, "count", "tension.count", integer=True, lo=1)
        tensions = np.linspace(start, stop, int(count))
    cfg = data.get("configurations", {})
    eq33 = cfg.get("paper_eq33", False)
    if not isinstance(eq33, bool):
        raise ConfigError(source, "configurations.paper_eq33", "must be true or false")
    explicit = cfg.get("segment_angles_deg", [])
    try:
        explicit = np.asarray(explicit, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(
            source, "configurations.segment_angles_deg", "must be a list of [[alpha, beta], ...]"
        ) from None
    if explicit.size and (explicit.ndim != 3 or not np.all(np.isfinite(explicit))):
        raise ConfigError(
            source,
            "configurations.segment_angles_deg",
            "must be a list of configurations, each a list of finite [alpha, beta] pairs [deg]",
        )
    n_random = int(num(cfg, "random_count", "configurations.random_count", 0, True, 0))
    max_deg = float(num(cfg, "random_max_deg", "configurations.random_max_deg", 20.0, lo=0.0))
    if not eq33 and explicit.size == 0 and n_random == 0:
        raise ConfigError(
            source,
            "configurations",
            "no configuration: set paper_eq33, segment_angles_deg or random_count",
        )
    modal = data.get("modal", {})
    tool = modal.get("tool", False)
    if not isinstance(tool, bool):
        raise ConfigError(source, "modal.tool", "must be true or false")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(source, "description", "must be a string")
    return Study(
        name=name,
        description=desc,
        tensions_n=tensions,
        paper_eq33=eq33,
        segment_angles_deg=explicit.reshape(-1, *explicit.shape[1:])
        if explicit.size
        else np.zeros((0, 0, 2)),
        random_count=n_random,
        random_max_deg=max_deg,
        seed=int(num(data, "seed", "seed", 0, True, 0)),
        chunk_size=int(num(data, "chunk_size", "chunk_size", 1024, True, 1)),
        n_modes=int(num(modal, "modes", "modal.modes", 10, True, 0)),
        tool=tool,
        source=source,
    )


# ------------------------------------------------------------------------------------------
# Running a study
# ------------------------------------------------------------------------------------------


def evaluate(
    arm: Arm,
    seg_angles: np.ndarray,
    tensions_n: np.ndarray,
    n_modes: int = 10,
    tool: bool = False,
    chunk_size: int = 1024,
) -> dict[str, np.ndarray]:
    """All sweep quantities on the grid configurations (C, S, 2) [rad] x tensions (T,) [N].

    Arrays are shaped (C, T, ...); ``critical_tension_n`` (C,) is the uniform tension at which
    K_theta loses positive definiteness. Frequencies are signed (negative = buckled mode).
    """
    seg_angles = np.asarray(seg_angles, dtype=float)
    tensions_n = np.asarray(tensions_n, dtype=float)
    n_c, n_t = seg_angles.shape[0], tensions_n.shape[0]
    thetas = jax.vmap(lambda s: joint_angles(arm, s))(jnp.asarray(seg_angles))  # (C, 2N)
    th = jnp.repeat(thetas, n_t, axis=0)
    ten = jnp.broadcast_to(
        jnp.tile(jnp.asarray(tensions_n), n_c)[:, None], (n_c * n_t, arm.n_cables)
    )
    out = chunked_map(stiffness_sample, arm, th, ten, chunk_size=chunk_size)
    if n_modes > 0:
        fn = _modal_tool if tool else _modal_no_tool
        m = chunked_map(fn, arm, th, ten, chunk_size=chunk_size)
        out["frequencies_hz"] = m["frequencies_hz"][:, :n_modes]
        out["n_buckled"] = m["n_buckled"]
    out = {k: v.reshape(n_c, n_t, *v.shape[1:]) for k, v in out.items()}
    out["critical_tension_n"] = chunked_map(_critical_uniform, arm, thetas, chunk_size=chunk_size)
    out["tension_n"] = tensions_n
    out["segment_angles_rad"] = seg_angles
    out["theta"] = np.asarray(thetas)
    return out


def _csv_rows(res: dict) -> tuple[list[str], np.ndarray]:
    n_c, n_t = res["log_sigma"].shape
    cols = {
        "configuration": np.repeat(np.arange(n_c), n_t),
        "tension_n": np.tile(res["tension_n"], n_c),
        "positive_definite": res["positive_definite"].reshape(-1).astype(float),
        "log10_sigma": res["log_sigma"].reshape(-1) / np.log(10),
        "k_x_n_per_m": res["axis_stiffness"][..., 0].reshape(-1),
        "k_y_n_per_m": res["axis_stiffness"][..., 1].reshape(-1),
        "k_z_n_per_m": res["axis_stiffness"][..., 2].reshape(-1),
        "critical_tension_n": np.repeat(res["critical_tension_n"], n_t),
    }
    if "frequencies_hz" in res:
        cols["n_buckled"] = res["n_buckled"].reshape(-1).astype(float)
        for i in range(res["frequencies_hz"].shape[-1]):
            cols[f"f{i + 1}_hz"] = res["frequencies_hz"][..., i].reshape(-1)
    return list(cols), np.stack(list(cols.values()), axis=1)


class SweepRun(NamedTuple):
    """`sccm sweep` as a `studies.base.CommandStudy` (run by `app.runner.run_command`):
    results.npz, results.csv and the figures."""

    arm: Arm
    study: Study
    config: str = ""
    command: str = "sweep"

    def inputs(self) -> dict:
        from sccm_jax.app import io

        return io.study_inputs(
            self.study,
            self.config,
            self.arm,
            tension_pattern=TENSION_ASSUMPTION,
            processes=jax.process_count(),
        )

    def run(self) -> tuple[np.ndarray, list, dict]:
        study, arm = self.study, self.arm
        seg, labels = study.configurations(arm)
        res = evaluate(arm, seg, study.tensions_n, study.n_modes, study.tool, study.chunk_size)
        return seg, labels, res

    def summarize(self, raw, seconds: float) -> dict:
        seg, _, res = raw
        n_samples = seg.shape[0] * self.study.tensions_n.shape[0]
        return {
            "samples": n_samples,
            "configurations": seg.shape[0],
            "seconds_including_compilation": seconds,
            "buckled_samples": int(np.sum(~res["positive_definite"])),
            "critical_tension_n": {
                "min": float(np.min(res["critical_tension_n"])),
                "median": float(np.median(res["critical_tension_n"])),
            },
        }

    def figures(self, raw, out_dir: Path) -> list[str]:
        from sccm_jax.app import io, plots

        _, labels, res = raw
        out_dir = Path(out_dir)
        io.write_npz(out_dir / "results.npz", **res, labels=np.asarray(labels))
        header, rows = _csv_rows(res)
        io.write_csv(out_dir / "results.csv", header, rows)
        title = f"{self.study.name}: {TENSION_ASSUMPTION}"
        figures = plots.sweep_figures(res, labels, out_dir, title)
        return ["results.npz", "results.csv", *[Path(f).name for f in figures]]

    def lines(self, res: dict) -> list[str]:
        """What `sccm sweep` prints."""
        return [
            f"study {self.study.name}: {res['samples']} samples ({res['configurations']} "
            f"configurations) in {res['seconds_including_compilation']:.1f} s (compilation "
            "included)",
            f"buckled samples (K_theta not positive definite): {res['buckled_samples']}; "
            f"critical uniform tension min {res['critical_tension_n']['min']:.1f} N",
        ]
