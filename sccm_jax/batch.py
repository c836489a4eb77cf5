"""The sample axis of a batched study, sharded over devices and run in memory-bounded chunks.

A study is a function of one sample *index* (``fn(static, data, i) -> pytree of arrays``, pure
jnp; the sample's inputs are drawn from the index inside it, so nothing large travels from the
host; `data` is shared by all samples). `map_samples` evaluates it for ``i = 0 .. n - 1``, chunk
by chunk (a Python loop over one compiled program), each chunk split over the devices of a
one-axis `Mesh` by `shard_map` (no communication: samples are independent) and, on each device,
`vmap`-ed over `batch` samples at a time (`lax.map`; the batch bounds the memory). Every sample
goes through a vmap of the same width whatever the chunk size and the device count, so results
agree to round-off (XLA promises no bit-identity between differently shaped programs; a vmap of
another width rounds differently, and stiff friction dynamics can amplify a last-bit difference).

Several processes (hosts): every process calls ``jax.distributed.initialize`` before anything
else (`app.distributed`); ``jax.devices()`` then lists every device of every process, each
process builds the global index array for its own shards only (`jax.make_array_from_callback`:
it draws and runs only those samples) and the results are gathered to every process
(`multihost_utils.process_allgather`); the sweep goes through the same mapper
(`sweep.chunked_map`). Only `is_writer` writes files. Command lines: docs/user-guide.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from sccm_jax.errors import InputError

AXIS = "samples"

# A process setting, as jax's compilation cache: where `map_samples` keeps its traced programs
# (`app.program_store`, set by `app.compile_cache.setup`); None: every run traces them.
_program_store: Callable | None = None


def set_program_store(store: Callable | None) -> None:
    """Keep `map_samples`' programs in `store` (``store(program, fn, static, batch, batched,
    mesh)`` -> the callable to run instead; `app.program_store.ProgramStore`), or None."""
    global _program_store
    _program_store = store


def sample_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """One-axis mesh named ``"samples"`` over `devices` (default: every visible device)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise InputError("devices", "no device to run on")
    return Mesh(np.asarray(devs), (AXIS,))


def chunk_size(requested: int, batch: int, n_devices: int) -> int:
    """Samples per compiled call: `requested` rounded up to a multiple of batch x devices."""
    if requested < 1:
        raise InputError("chunk", f"must be a positive number of samples, got {requested}")
    if batch < 1:
        raise InputError("batch", f"must be a positive number of samples, got {batch}")
    step = batch * n_devices
    return -(-requested // step) * step


def _indices(mesh: Mesh, start: int, size: int) -> jax.Array:
    """Global array ``start .. start + size - 1`` sharded over the mesh (multi-host safe)."""
    sharding = NamedSharding(mesh, P(AXIS))
    host = np.arange(start, start + size, dtype=np.int32)
    return jax.make_array_from_callback((size,), sharding, lambda idx: host[idx])


def _to_host(tree):
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
    return jax.tree.map(np.asarray, tree)


@functools.lru_cache(maxsize=16)
def sharded_batch(fn: Callable, static, mesh: Mesh, batch: int, batched: bool = False) -> Callable:
    """Compiled ``fn(static, data, i)`` over a 1-D index array: split over the mesh's devices
    (`shard_map`, `data` replicated), each device `vmap`-ing `batch` samples at a time in a
    `lax.map` loop over its share. batched: `fn` takes the (batch,) indices of one such group
    and returns the group's results (it vmaps itself, and may compute what the group shares:
    `studies.montecarlo_run`). Cached on (fn, static, mesh, batch, batched): a rerun with other
    data of the same shapes (another seed, other spreads) reuses the compiled program."""

    def per_device(data, indices):
        if batched:
            groups = jax.lax.map(lambda g: fn(static, data, g), indices.reshape(-1, batch))
            return jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), groups)
        return jax.lax.map(lambda i: fn(static, data, i), indices, batch_size=batch)

    # check_vma=False: per-sample loops start from replicated data and become per-device values;
    # nothing is communicated, so the varying-axes typing has nothing to protect.
    sharded = jax.shard_map(
        per_device, mesh=mesh, in_specs=(P(), P(AXIS)), out_specs=P(AXIS), check_vma=False
    )
    return jax.jit(sharded)


def map_samples(
    fn: Callable,
    n: int,
    chunk: int,
    data=None,
    static=None,
    mesh: Mesh | None = None,
    progress: Callable[[int, int], None] | None = None,
    batch: int = 1,
    batched: bool = False,
):
    """``fn(static, data, i)`` for i = 0 .. n - 1, stacked along a leading axis (NumPy arrays).

    fn: a module-level function (it keys the compilation cache); static: hashable, fixed at
    trace time (e.g. `dynamics.Settings`); data: a pytree of arrays shared by every sample.
    batch: samples `vmap`-ed together on one device (bounds the memory held at once);
    chunk: samples per compiled call (rounded up to a multiple of batch x devices; the last
    chunk is padded with extra indices whose results are dropped). Every sample is computed by a
    vmap of width `batch` whatever the chunk and the device count (module docstring). mesh:
    default every device. progress(done, n) after each chunk. batched: `fn` takes the (batch,)
    indices of a group (`sharded_batch`).
    """
    if n < 1:
        raise InputError("samples", f"must be a positive number, got {n}")
    mesh = sample_mesh() if mesh is None else mesh
    size = chunk_size(min(chunk, n), batch, mesh.devices.size)
    run = sharded_batch(fn, static, mesh, batch, batched)
    if _program_store is not None:
        run = _program_store(run, fn, static, batch, batched, mesh)
    parts = []
    for start in range(0, n, size):
        parts.append(_to_host(run(data, _indices(mesh, start, size))))
        if progress is not None:
            progress(min(start + size, n), n)
    return jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *parts)


def device_summary(mesh: Mesh) -> dict:
    """Devices of the mesh, for the study's summary."""
    devs = list(mesh.devices.flat)
    return {
        "platform": devs[0].platform,
        "device_count": len(devs),
        "devices": [str(d) for d in devs],
        "process_count": jax.process_count(),
    }


# ------------------------------------------------------------------------------------------
# Several processes (jax.distributed; connected by app/distributed.py)
# ------------------------------------------------------------------------------------------


def is_writer() -> bool:
    """True on the process that writes the output (process 0; the only one when alone)."""
    return jax.process_index() == 0
