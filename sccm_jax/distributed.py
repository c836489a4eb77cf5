"""One study over several processes (hosts), on JAX's own multi-process runtime.

Every process runs the same command with its own process id. `initialize` connects them through
`jax.distributed.initialize` (a coordinator at HOST:PORT, the process count and this process's
id; or, with ``auto=True``, what jax detects from the cluster: Slurm, Open MPI, the
``JAX_COORDINATOR_ADDRESS`` / ``JAX_LOCAL_DEVICE_IDS`` variables). It must run before anything
starts the JAX backend (importing `sccm_jax` does not). After it, `jax.devices()` lists every
device of every process, and:

* `sharding.map_samples` (Monte Carlo) builds its one-axis mesh over all of them: each process
  creates the global sample indices of its own devices' shards only (so it draws and runs only
  those samples: a contiguous block of every chunk), and every chunk's results are all-gathered
  (`multihost_utils.process_allgather`);
* a chunked map over host arrays (the sweep) gives process p the chunks p, p + P, p + 2P, ...
  (`own_chunks`), run on its own devices, and `gather_chunks` all-gathers them once.

A sample's inputs depend on (seed, global index) only and every chunk is computed by the same
program whatever the process count, so the results do not depend on it. Every process ends with
all results; only process 0 (`is_writer`) writes files. On CPUs the cross-process collectives are
gloo (jax's default ``jax_cpu_collectives_implementation`` since 0.4.3x; nothing to set).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Sequence

import jax
import numpy as np

from sccm_jax.errors import InputError

_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[^\s:\[\]]+):(\d{1,5})$")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The multi-process options of a command (`initialize_from_args` reads them)."""
    g = parser.add_argument_group(
        "several processes (jax.distributed; docs/user-guide.md)",
        "start the same command once per process; process 0 writes the output",
    )
    g.add_argument("--coordinator", default=None, help="HOST:PORT of process 0's coordinator")
    g.add_argument("--num-processes", type=int, default=None, help="number of processes")
    g.add_argument("--process-id", type=int, default=None, help="this process, 0 .. P - 1")
    g.add_argument(
        "--distributed",
        action="store_true",
        help="take what the three options above leave unset from the cluster's environment "
        "(jax's auto-detection: Slurm, Open MPI, JAX_COORDINATOR_ADDRESS)",
    )


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    auto: bool = False,
) -> bool:
    """Connect this process to the others (`jax.distributed.initialize`); False: nothing given,
    one process. Without `auto` the three arguments go together; with it jax fills what is
    missing from the cluster's environment. InputError names the option that is wrong."""
    given = {
        "--coordinator": coordinator,
        "--num-processes": num_processes,
        "--process-id": process_id,
    }
    if not auto and all(v is None for v in given.values()):
        return False
    if not auto:
        missing = [k for k, v in given.items() if v is None]
        if missing:
            raise InputError(
                missing[0], "needed with the other multi-process options (or --distributed)"
            )
    if coordinator is not None:
        m = _HOST_PORT.match(coordinator)
        if m is None or not 0 < int(m.group(2)) < 65536:
            raise InputError("--coordinator", f"expected HOST:PORT, got {coordinator!r}")
    if num_processes is not None and num_processes < 1:
        raise InputError("--num-processes", f"must be at least 1, got {num_processes}")
    if process_id is not None and process_id < 0:
        raise InputError("--process-id", f"must be >= 0, got {process_id}")
    if None not in (process_id, num_processes) and process_id >= num_processes:
        raise InputError("--process-id", f"must be below --num-processes {num_processes}")
    try:
        jax.distributed.initialize(
            coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
        )
    # nothing detected, no coordinator answered, or the backend already started
    except (ValueError, RuntimeError) as e:
        option = "--distributed" if auto and coordinator is None else "--coordinator"
        raise InputError(option, f"jax.distributed.initialize failed: {e}") from e
    return True


def initialize_from_args(args: argparse.Namespace) -> bool:
    """`initialize` from the options of `add_arguments`."""
    return initialize(args.coordinator, args.num_processes, args.process_id, args.distributed)


def is_writer() -> bool:
    """True on the process that writes the output (process 0; the only one when alone)."""
    return jax.process_index() == 0


def own_chunks(n_chunks: int) -> range:
    """Chunk numbers of this process: p, p + P, p + 2P, ... (all of them for one process)."""
    return range(jax.process_index(), n_chunks, jax.process_count())


def gather_chunks(parts: Sequence, n_chunks: int, template: Callable[[], object]) -> list:
    """All `n_chunks` chunk results in chunk order, on every process.

    parts: this process's results (pytrees of host arrays) of `own_chunks(n_chunks)`, in order;
    template: returns the shapes and dtypes of one chunk's result (e.g. `jax.eval_shape`),
    called only with several processes (to pad a process that has fewer chunks than others).
    """
    parts = list(parts)
    n_proc = jax.process_count()
    if n_proc == 1:
        return parts
    from jax.experimental import multihost_utils

    per_process = -(-n_chunks // n_proc)
    zeros = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template())
    parts += [zeros] * (per_process - len(parts))
    stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *parts)
    every = multihost_utils.process_allgather(stacked, tiled=False)  # (P, per_process, ...)
    return [
        jax.tree.map(lambda g, c=c: np.asarray(g[c % n_proc, c // n_proc]), every)
        for c in range(n_chunks)
    ]
