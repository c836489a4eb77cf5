"""The sample axis of a batched study, sharded over devices and run in memory-bounded chunks.

A study is a function of one sample *index* (``fn(i) -> pytree of arrays``, pure jnp; the
sample's inputs are drawn from the index inside it, so nothing large travels from the host).
`map_samples` evaluates it for ``i = 0 .. n - 1``: chunk by chunk (a Python loop over one
compiled program, so memory is bounded by the chunk), each chunk `vmap`-ed and split over the
devices of a one-axis `Mesh` by `shard_map` (no communication: samples are independent). The
result for sample i does not depend on the chunk size or on the device count.

Multi-host: start every process with ``jax.distributed.initialize()`` (coordinator address,
process count and id from the arguments or the cluster's environment) before anything else;
``jax.devices()`` then lists every device of every host, each process builds the global index
array for its own shards (`jax.make_array_from_callback`) and the results are gathered to every
process (`multihost_utils.process_allgather`). See docs/studies.md for the command lines.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from sccm_jax.errors import InputError

AXIS = "samples"


def sample_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """One-axis mesh named ``"samples"`` over `devices` (default: every visible device)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise InputError("devices", "no device to run on")
    return Mesh(np.asarray(devs), (AXIS,))


def chunk_size(requested: int, n_devices: int) -> int:
    """The chunk actually used: `requested` rounded up to a multiple of the device count."""
    if requested < 1:
        raise InputError("chunk", f"must be a positive number of samples, got {requested}")
    return -(-requested // n_devices) * n_devices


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


def sharded_batch(fn: Callable, mesh: Mesh) -> Callable:
    """jit of ``vmap(fn)`` over a 1-D index array, split over the mesh's devices (shard_map)."""
    batched = jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=P(AXIS), out_specs=P(AXIS))
    return jax.jit(batched)


def map_samples(
    fn: Callable[[jax.Array], object],
    n: int,
    chunk: int,
    mesh: Mesh | None = None,
    progress: Callable[[int, int], None] | None = None,
    batch: Callable | None = None,
):
    """``fn(i)`` for i = 0 .. n - 1, stacked along a leading axis (NumPy arrays on the host).

    chunk: samples per compiled call (rounded up to a multiple of the device count; the last
    chunk is padded with extra indices whose results are dropped). mesh: default every device.
    progress(done, n) is called after each chunk. batch: a `sharded_batch(fn, mesh)` to reuse
    (skips recompilation across calls).
    """
    if n < 1:
        raise InputError("samples", f"must be a positive number, got {n}")
    mesh = sample_mesh() if mesh is None else mesh
    size = chunk_size(min(chunk, n), mesh.devices.size)
    run = sharded_batch(fn, mesh) if batch is None else batch
    parts = []
    for start in range(0, n, size):
        parts.append(_to_host(run(_indices(mesh, start, size))))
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


def as_index(i) -> jax.Array:
    """An int32 scalar sample index (for calling a per-sample function directly)."""
    return jnp.asarray(i, dtype=jnp.int32)
