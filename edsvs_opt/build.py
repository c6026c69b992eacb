"""Build the model's Functions once, compile them to C, and cache the library on disk.

The cache key is a hash of the generated C source, the compiler command and the platform, so a
change to the physics can never load a stale library. Libraries are written to a temporary file and
renamed into place, so two processes that share the cache at worst both compile, never read a half
written file. The cache lives in ``$EDSVS_OPT_CACHE`` (default ``~/.cache/edsvs_opt``).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import platform
import shutil
import tempfile
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache, wraps
from pathlib import Path
from typing import Callable

import casadi as ca

from . import library_cache
from .cache import build_dir
from .dynamics import outputs_at_iterate
from .integrator import distance_step_function, outputs_function, step_function
from .model import ModelStructure

CHUNK_STEPS = 1000
"""Steps per call of the compiled simulation chunk (``step.mapaccum``)."""

OUTPUT_BLOCK = 100
"""Points per call of the compiled block of full outputs at the run's output rows
(:func:`~edsvs_opt.dynamics.outputs_at_iterate` mapped)."""

CFLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")

GCC_PASSES_OFF = ("-fno-tree-dse", "-fno-dse", "-fno-tree-pta", "-fno-tree-fre", "-fno-tree-ccp", "-fno-tree-forwprop",
                  "-fno-tree-dominator-opts", "-fno-forward-propagate", "-fno-tree-sra", "-fno-tree-copy-prop",
                  "-fno-tree-bit-ccp", "-fno-tree-sink", "-fno-tree-slsr", "-fno-tree-ch", "-fno-ssa-phiopt",
                  "-fno-guess-branch-probability", "-fno-ipa-pure-const", "-fno-ipa-reference", "-fno-ipa-modref",
                  "-fno-cprop-registers", "-fno-dce", "-fno-tree-dce")
"""gcc's -O1 passes that generated straight-line code does not need: CasADi's code has no dead stores,
no common subexpressions left (``ca.cse``), no pointers to follow and no branches to predict, and
these passes took a third of the compile of the interval libraries (measured on the EDR-record
example's three: 28.8 against 19.1 s of a core, the code as fast and every output the same to the
bit). Given to gcc only, as ``--param`` flags are (:func:`gcc_only`)."""


def gcc_only(flag: str) -> bool:
    """Whether ``flag`` is gcc's own (a ``--param`` or one of :data:`GCC_PASSES_OFF`), left out for
    another compiler."""
    return flag.startswith("--param") or flag in GCC_PASSES_OFF


def _cse(f: ca.Function) -> ca.Function:
    """The same Function with common subexpressions eliminated (fewer instructions per call); an MX
    Function is returned as it is (its SX parts are eliminated when built)."""
    if not f.is_a("SXFunction"):
        return f
    ins = f.sx_in()
    return ca.Function(f.name(), ins, ca.cse(f.call(ins)), f.name_in(), f.name_out())


def chunk_function(step: ca.Function, n: int, name: str, per_step: tuple[str, ...]) -> ca.Function:
    """``step.mapaccum`` over ``n`` steps (state accumulated), inputs not in ``per_step`` given once."""
    acc = step.mapaccum(f"{name}_acc", n, [0], [0])
    args, calls = [], []
    for i in range(step.n_in()):
        nm = step.name_in(i)
        if i == 0 or nm not in per_step:
            a = ca.MX.sym(nm, step.size1_in(i), 1)
            calls.append(a if i == 0 else ca.repmat(a, 1, n))
        else:
            a = ca.MX.sym(nm, step.size1_in(i), n)
            calls.append(a)
        args.append(a)
    return ca.Function(name, args, acc(*calls), step.name_in(), step.name_out())


def _inline_min_max(source: Path) -> None:
    """Use CasADi's own comparison form of ``casadi_fmax``/``casadi_fmin`` in a generated file.

    CasADi's C99 helpers call libm's ``fmax``/``fmin``, which gcc does not inline (they must return
    the other operand for a NaN); a call per max is about a tenth of a step's time. The comparison
    form (``x > y ? x : y``, CasADi's pre-C99 branch) is the same for every pair of numbers; for a
    NaN ``y`` it returns the NaN, which a run reports as a numerical failure anyway.
    """
    text = source.read_text()
    text = text.replace("return fmax(x, y);", "return x>y ? x : y;").replace("return fmin(x, y);", "return x<y ? x : y;")
    source.write_text(text)


@dataclass(frozen=True)
class Built:
    """The Functions of one model structure (compiled where a compiler is available)."""

    structure: ModelStructure
    step: ca.Function  # (x, u0, u1, p, dt) -> (x_next, y): SX, or MX of SX parts with a load tolerance; never compiled
    sim_chunk: ca.Function  # (x0, U0[n], U1[n], p, dt) -> (X[n], Y[n])
    outputs: ca.Function  # (x, u, p) -> (xdot, y)
    outputs_block: ca.Function  # (X[B], U[B], p, F[B]) -> (Xdot[B], Y[B]): outputs at B points and load iterates
    compiled: bool
    library: Path | None


def _compiler() -> str | None:
    cc = os.environ.get("CC", "gcc")
    return cc if shutil.which(cc) else None


MODEL_SOURCES = ("build.py", "dynamics.py", "integrator.py", "layout.py", "loads.py", "model.py", "ops.py",
                 "steering.py", "surface.py", "tables.py", "tire.py", "vehicle.py", "reconstruction/interval.py",
                 "reconstruction/hessian.py")
"""The modules whose code decides what is generated (the physics, its layouts and the generated
Functions): a change to any of them makes new cache keys. Loaders, writers and solvers are left out,
so that editing them does not recompile the model."""


@lru_cache(maxsize=1)
def source_hash() -> str:
    """Hash of the package's model sources (:data:`MODEL_SOURCES`)."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for name in MODEL_SOURCES:
        f = root / name
        h.update(name.encode())
        h.update(f.read_bytes() if f.exists() else b"")
    return h.hexdigest()


@lru_cache(maxsize=None)
def target_flags(cc: str) -> tuple[str, ...]:
    """Code for this machine's processor, named (``-march=rocketlake``, as gcc resolves ``native``), with
    ``-ffp-contract=off``: no fused multiply-adds, so every operation rounds as in a generic build;
    empty where the compiler cannot say. The name is part of the library's cache key: a cache shared
    by different processors never loads another's code. Measured: the interval Hessian at -O1 0.87
    against 1.31 ms a call (the same numbers); a 5.6 s spin simulated at 1 ms differs from the generic
    build's by 2e-14 m (the instruction selection, not the arithmetic: no FMA).
    """
    import subprocess

    try:
        out = subprocess.run([shutil.which(cc) or cc, "-march=native", "-Q", "--help=target"], capture_output=True,
                             text=True, timeout=min(3.0, library_cache.compile_timeout()), check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return ()
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] == "-march=" and parts[1] not in ("native", ""):
            return (f"-march={parts[1]}", "-ffp-contract=off")
    return ()


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the platform has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _library_name(tag: str, cc: str, cflags: tuple[str, ...]) -> str:
    key_text = "\n".join([source_hash(), tag, cc, " ".join(cflags), platform.machine(), platform.system(),
                          ca.__version__])
    key = hashlib.sha256(key_text.encode()).hexdigest()[:20]
    return f"edsvs_{tag}_{key}.so"


def compiled_many(specs: list[tuple[str, list[str], Callable[[], list[ca.Function]], tuple[str, ...]]]
                  ) -> list[tuple[list[ca.Function], Path | None]]:
    """:func:`compiled` for several libraries: the missing ones are generated one after the other,
    then compiled side by side (one gcc process per usable core, the largest source first: it is the
    build's critical path), then loaded. On the EDR-record example the three sources took 14.3, 9.0
    and 6.0 s of a core each: 15.0 s in all this way, against 16.3 s with all three at once.

    ``specs`` holds ``(tag, names, make, cflags)`` per library; the result ``(functions, library)`` per
    spec, in order.
    """
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler found: running the model through CasADi's virtual machine (slower)")
        return [(make(), None) for _, _, make, _ in specs]
    gcc = bool(target_flags(cc))  # gcc answered for its target: its own flags apply
    specs = [(tag, names, make, (*(f for f in cflags if gcc or not gcc_only(f)), *target_flags(cc)))
             for tag, names, make, cflags in specs]
    names_ = [_library_name(tag, cc, cflags) for tag, _, _, cflags in specs]
    found = [library_cache.find(n) for n in names_]  # verified against their manifests: never a damaged dlopen
    todo = [i for i, lib in enumerate(found) if lib is None]
    folder = build_dir() if todo else None
    libs = [lib if lib is not None else folder / n for lib, n in zip(found, names_)]
    made: dict[int, list[ca.Function]] = {}
    works: dict[int, Path] = {}
    errors: dict[int, str | None] = {}
    if folder is not None:
        library_cache.clean_orphans(folder)
    try:
        for i in todo:
            made[i] = specs[i][2]()
            try:
                # a private build folder: the C file's name must be a valid CasADi name (a random temporary
                # file name can hold '__', which CasADi refuses), and nothing half-written is ever at ``lib``
                works[i] = Path(tempfile.mkdtemp(prefix=library_cache.BUILD_PREFIX, dir=folder))
                gen = ca.CodeGenerator("edsvs_model.c", {"with_header": False})
                for f in made[i]:
                    gen.add(f)
                gen.generate(str(works[i]) + os.sep)
                _inline_min_max(works[i] / "edsvs_model.c")
            except (OSError, RuntimeError) as exc:  # a full disk, a folder gone (CasADi raises RuntimeError)
                why = getattr(exc, "strerror", None) or " ".join(str(exc).split())[:200]
                errors[i] = f"cannot write the C source: {why}"

        def cc_one(i: int) -> str | None:
            w = works[i]  # relative names in the build folder: the same bytes from every build
            cmd = [shutil.which(cc) or cc, *specs[i][3], "edsvs_model.c", "-o", "edsvs_model.so", "-lm"]
            err = library_cache.run_compiler(cmd, w)
            if err is None:
                try:
                    library_cache.publish(w / "edsvs_model.so", libs[i])
                except OSError as exc:
                    err = f"cannot write the library: {exc.strerror or exc}"
            return err

        # the largest source first, one gcc per core: the largest file is the build's critical path
        run = sorted((i for i in todo if i not in errors), key=lambda i: -(works[i] / "edsvs_model.c").stat().st_size)
        with ThreadPoolExecutor(max(1, min(len(run), usable_cores()))) as pool:
            try:
                errors |= dict(zip(run, pool.map(cc_one, run)))
            except BaseException:  # interrupted: no compiler left running into a removed folder
                library_cache.kill_running()
                raise
    finally:
        for w in works.values():
            shutil.rmtree(w, ignore_errors=True)
    out = []
    for i, (tag, names, make, _) in enumerate(specs):
        if errors.get(i) is not None:  # a broken toolchain must not stop a simulation
            warnings.warn(f"compiling the model failed ({errors[i]}); using CasADi's VM")
            out.append((made[i], None))
            continue
        try:
            out.append(([ca.external(n, str(libs[i])) for n in names], libs[i]))
        except RuntimeError as exc:  # a library that matches its manifest but does not load
            warnings.warn(f"loading {libs[i].name} failed ({' '.join(str(exc).split())[:200]}); using CasADi's VM")
            out.append((made[i] if i in made else make(), None))
    return out


def compiled(tag: str, names: list[str], make: Callable[[], list[ca.Function]], cflags: tuple[str, ...] = CFLAGS
             ) -> tuple[list[ca.Function], Path | None]:
    """Functions ``names`` from the on-disk cache, or built by ``make()``, compiled and cached.

    The cache key hashes the model sources, the tag (the model's structure), the compiler command,
    the platform and the CasADi version, so a cache hit needs no symbolic build at all. Without a
    compiler, or when compiling fails, the Functions are returned uncompiled with a warning.
    """
    return compiled_many([(tag, names, make, cflags)])[0]


def built_once(f: Callable) -> Callable:
    """``f`` cached by its arguments (``functools.lru_cache``, defaults filled in), and run once for them
    when threads ask at the same time: the second waits for the first's result (a library built on a
    side thread while the main one asks for it too). ``f.done(*args)`` says whether a call with those
    arguments has returned (its result is at hand)."""
    cached = lru_cache(maxsize=None)(f)
    signature = inspect.signature(f)
    locks: dict[tuple, threading.Lock] = {}
    done: set[tuple] = set()
    guard = threading.Lock()

    def key(args: tuple, kwargs: dict) -> tuple:
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        return bound.args

    @wraps(f)
    def once(*args, **kwargs):  # type: ignore[no-untyped-def]
        k = key(args, kwargs)
        with guard:
            lock = locks.setdefault(k, threading.Lock())
        with lock:
            out = cached(*k)
            done.add(k)
            return out

    def cache_clear() -> None:
        cached.cache_clear()
        done.clear()

    once.cache_clear = cache_clear  # type: ignore[attr-defined]
    once.done = lambda *args, **kwargs: key(args, kwargs) in done  # type: ignore[attr-defined]
    return once


@built_once
def build(structure: ModelStructure, compile: bool = True, distance_rows: int = 0) -> Built:
    """Build (or load from the cache) the Functions of ``structure``.

    Parameters
    ----------
    structure : ModelStructure
        Exact or smooth model, rolloff rows, load iterations.
    compile : bool
        Compile to C (cached on disk); False evaluates in CasADi's virtual machine.
    distance_rows : int
        0 for time-indexed inputs; else the row count of a distance-indexed driver table, whose
        chunk Function reads the inputs at the travelled distance inside the step.
    """
    step = _cse(step_function(structure))

    def make() -> list[ca.Function]:
        outputs = _cse(outputs_function(structure))
        if distance_rows:
            sim = chunk_function(_cse(distance_step_function(structure, distance_rows)), CHUNK_STEPS, "sim_chunk_s", ())
        else:
            sim = chunk_function(step, CHUNK_STEPS, "sim_chunk", ("u0", "u1"))
        block = outputs_at_iterate(structure).map("outputs_block", "serial", OUTPUT_BLOCK, [2], [])
        return [sim, outputs, block]

    if not compile:
        sim, outputs, block = make()
        return Built(structure, step, sim, outputs, block, False, None)
    tag = f"{structure.key}_d{distance_rows}".replace("-", "_")
    (sim_c, out_c, block_c), lib = compiled(tag, ["sim_chunk_s" if distance_rows else "sim_chunk", "outputs",
                                                  "outputs_block"], make)
    return Built(structure, step, sim_c, out_c, block_c, lib is not None, lib)
