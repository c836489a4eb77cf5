"""Process setup of a study over several processes (hosts), on JAX's own multi-process runtime.

Every process runs the same command with its own process id. `initialize` connects them through
`jax.distributed.initialize` (a coordinator at HOST:PORT, the process count and this process's
id; or, with ``auto=True``, what jax detects from the cluster: Slurm, Open MPI, the
``JAX_COORDINATOR_ADDRESS`` / ``JAX_LOCAL_DEVICE_IDS`` variables). It must run before anything
starts the JAX backend (importing `sccm_jax` does not). After it, `jax.devices()` lists every
device of every process, and:

* `batch.map_samples` (Monte Carlo, and the sweep through `sweep.chunked_map`) builds its
  one-axis mesh over all of them: each process creates the global sample indices of its own
  devices' shards only (so it computes only those samples: a contiguous block of every chunk),
  and every chunk's results are all-gathered (`multihost_utils.process_allgather`).

A sample's inputs depend on (seed, global index) only and every chunk is computed by the same
program whatever the process count, so the results do not depend on it. Every process ends with
all results; only process 0 (`batch.is_writer`) writes files. On CPUs the cross-process
collectives are gloo (jax's default ``jax_cpu_collectives_implementation``; nothing to set).
"""

from __future__ import annotations

import argparse
import re

import jax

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
    """`initialize` from the options of `add_arguments` (once: a second call returns the first
    call's answer)."""
    if not hasattr(args, "_distributed"):
        args._distributed = initialize(
            args.coordinator, args.num_processes, args.process_id, args.distributed
        )
    return args._distributed


def writes_output(args: argparse.Namespace) -> bool:
    """Whether this process owns the output folder: process 0, or the only process. Connects
    the processes first (`initialize_from_args`) when the command takes the options."""
    if not hasattr(args, "coordinator") or not initialize_from_args(args):
        return True
    return jax.process_index() == 0
