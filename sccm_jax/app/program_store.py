"""The traced programs of `batch.map_samples` on disk (`jax.export`), so that a second run
skips tracing them as the compilation cache lets it skip compiling them.

jax's persistent compilation cache (`app.compile_cache`) keys an executable on the lowered
program, so every run traces and lowers its programs before it can look one up: for the
Monte-Carlo sensitivity program that is ~25 s of every run on the dev CPU, warm or cold
(docs/performance.md section 14). Here each program of `batch.map_samples` is exported once
(traced, lowered, its StableHLO serialized) into

    ``$XDG_CACHE_HOME/sccm_jax/programs/<key>.jaxexport``

and later runs deserialize it and call it (`jax.export.Exported.call`); the compilation cache
then serves its executable. The first run calls the exported program too, so the executable
it compiles is the one later runs look up.

The key is a SHA-256 of everything the trace depends on: the source of every module of the
sccm_jax package, the jax and jaxlib versions, the study function's name and its static
argument, the batch, the mesh's devices, the structure, shapes, dtypes and shardings of the
arguments, and the jax settings that change a trace (`TRACE_FLAGS`: x64, matmul precision,
random-number implementation, dtype promotion). A change of any of them stores a new
program; nothing is evicted (delete the folder to empty it). It is on and off with the
compilation cache (``--no-cache``, ``SCCM_NO_CACHE``). Traced as usual, without the store:
runs over several processes, static arguments without a stable name (a lambda, an object
printed with its address), and any program that `jax.export` cannot export or a file that
cannot be read (a warning says so).
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
import jaxlib
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

import sccm_jax
from sccm_jax.batch import AXIS

FORMAT = "sccm_jax programs 1"
SUFFIX = ".jaxexport"
# jax settings that change what a trace gives (dtypes, products, random draws, promotion)
TRACE_FLAGS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
    "jax_numpy_dtype_promotion",
)


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 of every ``*.py`` of the installed sccm_jax package (path and bytes)."""
    root = Path(sccm_jax.__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def stable_name(obj) -> str | None:
    """A name of `obj` that is the same in every process: module.qualname of a module-level
    function, else its repr; None where neither is stable (a lambda, a local function, a repr
    with an address)."""
    if callable(obj) and hasattr(obj, "__qualname__") and hasattr(obj, "__module__"):
        name = f"{obj.__module__}.{obj.__qualname__}"
        return None if "<" in name else name
    text = repr(obj)
    return None if " at 0x" in text else text


def _aval(x) -> tuple:
    return (tuple(jax.numpy.shape(x)), str(jax.numpy.result_type(x)))


def _symbol(prefix: str, name: str) -> str:
    """A program name for jax's logs: prefix and the study function's name, [A-Za-z0-9_]."""
    return prefix + "_" + "".join(c if c.isalnum() else "_" for c in name.rsplit(".", 1)[-1])


def _calling(exported, name: str) -> Callable:
    """jit of the exported program's call, named after the study function in jax's logs."""

    def call(*args):
        return exported.call(*args)

    call.__name__ = call.__qualname__ = _symbol("stored", name)
    return jax.jit(call)


class ProgramStore:
    """Exported programs in `folder` (module docstring). ``store(program, fn, static, batch,
    batched, mesh)`` returns the callable that `batch.map_samples` runs in place of
    ``program(data, indices)``, or `program` itself where the store does not apply."""

    def __init__(self, folder: Path | str):
        self.folder = Path(folder).expanduser()
        self._loaded: dict[str, tuple[Callable, object]] = {}

    def __call__(self, program, fn, static, batch: int, batched: bool, mesh: Mesh):
        names = (stable_name(fn), stable_name(static))
        if None in names or jax.process_count() > 1:
            return program

        def run(data, indices):
            key = self.key(names, batch, batched, mesh, data, indices)
            if key not in self._loaded:
                self._loaded[key] = self._program(key, names[0], program, mesh, data, indices)
            call, out_tree = self._loaded[key]
            if call is None:
                return program(data, indices)
            leaves = jax.tree.leaves(data)
            return jax.tree.unflatten(out_tree, call(*leaves, indices))

        return run

    def key(self, names, batch, batched, mesh: Mesh, data, indices) -> str:
        """The file name of a program (module docstring: what it covers)."""
        devices = list(mesh.devices.flat)
        leaves, tree = jax.tree.flatten(data)
        parts = (
            FORMAT,
            source_digest(),
            jax.__version__,
            jaxlib.__version__,
            names,
            batch,
            batched,
            mesh.axis_names,
            [(d.platform, d.device_kind, d.id) for d in devices],
            str(tree),
            [_aval(x) for x in leaves],
            _aval(indices),
            str(indices.sharding),
            [str(getattr(jax.config, flag)) for flag in TRACE_FLAGS],
        )
        return hashlib.sha256(repr(parts).encode()).hexdigest()

    def _program(self, key, name, program, mesh, data, indices):
        """(call of the exported program, the tree of its results), loaded or exported now;
        (None, None) where export fails (the plain program runs, with a warning)."""
        path = self.folder / f"{key}{SUFFIX}"
        if path.exists():
            try:
                with path.open("rb") as f:
                    stored = pickle.load(f)
                if stored["format"] != FORMAT:
                    raise ValueError(f"format {stored['format']!r}")
                exported = jax.export.deserialize(stored["exported"])
                return _calling(exported, name), stored["out_tree"]
            except Exception as e:  # noqa: BLE001 - an unreadable file is exported again
                warnings.warn(
                    f"stored program {path} not used ({e}); exporting it again", stacklevel=2
                )
        leaves, tree = jax.tree.flatten(data)
        out_trees = []

        def flat(*args):  # leaves in, leaves out: the stored trees need no registration
            out = program(jax.tree.unflatten(tree, args[:-1]), args[-1])
            out_leaves, out_tree = jax.tree.flatten(out)
            out_trees.append(out_tree)
            return out_leaves

        replicated, split = NamedSharding(mesh, P()), NamedSharding(mesh, P(AXIS))
        shardings = (replicated,) * len(leaves) + (split,)
        try:
            flat.__name__ = flat.__qualname__ = _symbol("exporting", name)  # jax's logs
            exported = jax.export.export(jax.jit(flat, in_shardings=shardings))(*leaves, indices)
            blob = exported.serialize()
        except Exception as e:  # noqa: BLE001 - the plain program still runs
            warnings.warn(f"program of {name} not stored ({e}); traced every run", stacklevel=2)
            return None, None
        self._write(path, {"format": FORMAT, "out_tree": out_trees[0], "exported": blob})
        return _calling(jax.export.deserialize(blob), name), out_trees[0]

    def _write(self, path: Path, stored: dict) -> None:
        """`stored` into `path` whole (a temporary file, then renamed), or a warning."""
        tmp = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.folder, suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                pickle.dump(stored, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, path)
        except OSError as e:
            warnings.warn(f"program not stored in {self.folder}: {e}", stacklevel=2)
            if tmp is not None and os.path.exists(tmp):
                os.remove(tmp)
