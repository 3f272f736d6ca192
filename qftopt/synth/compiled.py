"""Compiled NLP pair functions: C code of a working pair's constraint and its Jacobian, cached on disk.

IPOPT spends a third of a round's CPU time in the constraint Jacobian when CasADi's virtual machine evaluates it
(the pump's first round: 31 ms per Jacobian of 3573 constraints, 30 evaluations). The pair function of one
spec kind (:mod:`.nlp`) depends on the structure only, not on the working set, which is mapped over it: its C
code (CasADi's code generator), with a hand-made Jacobian with respect to the NLP variables, is compiled once
into a shared library, and every later round, start and solve loads it (6.3 ms per Jacobian on the same round,
0.7 s of compiler time per kind on the loaded 2-core machine).

The cache is a folder named by QFTOPT_CACHE_DIR, else the platform's user cache folder (``$XDG_CACHE_HOME`` or
``~/.cache`` on Linux, ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows) under ``qftopt``; a library is
named by a hash of the serialised function, so a change of a formula or of the structure is a new file. The
compiler is ``$CC`` or the first of cc, gcc and clang on the path. Without one that works (or with
QFTOPT_COMPILE=0) the functions stay in the virtual machine, with one line on stderr the first time.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

FLAGS = ("-O2", "-fPIC", "-shared")
TIMEOUT = 120.0  # seconds for one compilation
_SUFFIX = ".dll" if sys.platform == "win32" else ".so"
_loaded: dict[str, ca.Function] = {}  # library path -> the function loaded from it (once per process)
_broken = False  # a compilation failed in this process: do not try again


def cache_dir() -> Path:
    """The folder of the compiled libraries (created on first use)."""
    env = os.environ.get("QFTOPT_CACHE_DIR")
    if env:
        return Path(env)
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "qftopt"


def compiler() -> str | None:
    """The C compiler's command, or None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return next((p for p in map(shutil.which, ("cc", "gcc", "clang")) if p), None)


def enabled() -> bool:
    return os.environ.get("QFTOPT_COMPILE", "1") != "0"


def _key(fn: ca.Function) -> str:
    """A hash of the serialised function, of the CasADi version and of the compiler flags."""
    return hashlib.sha256("\n".join([fn.serialize(), ca.__version__, *FLAGS]).encode()).hexdigest()[:20]


def functions(fns: list[ca.Function], compile: list[bool]) -> list[ca.Function]:
    """Each SX function of (x, data) -> g as a compiled external function whose Jacobian with respect to x is
    compiled too: from the cache (loading costs milliseconds), or compiled now where ``compile`` says so (the
    missing libraries are compiled in parallel processes). A function stays as it is where it is not cached and
    not to be compiled, or when compilation is off or fails."""
    out = list(fns)
    if not enabled():
        return out
    names = [f"{fn.name()}_{_key(fn)}" for fn in fns]  # one C symbol per library
    paths = [cache_dir() / f"{name}{_SUFFIX}" for name in names]
    todo = [i for i, (path, c) in enumerate(zip(paths, compile)) if c and str(path) not in _loaded and not path.exists()]
    if todo and not _broken:
        try:
            _compile([ca.Function(names[i], fns[i].sx_in(), fns[i].call(fns[i].sx_in())) for i in todo],
                     [paths[i] for i in todo])
        except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
            _fail(f"qftopt: the NLP functions run in CasADi's virtual machine (no compiled code: {_first_line(exc)})")
    for i, (name, path) in enumerate(zip(names, paths)):
        if str(path) not in _loaded and path.exists():
            _loaded[str(path)] = ca.external(name, str(path))
        out[i] = _loaded.get(str(path), fns[i])
    return out


def _jacobian(fn: ca.Function) -> ca.Function:
    """The Jacobian function that ``ca.external`` looks up as ``jac_<name>``: inputs (x, data, nominal output),
    outputs (dg/dx, dg/ddata). The data are constants of the NLP, never differentiated, so dg/ddata is declared
    structurally zero, which spares a quarter of the Jacobian's work."""
    x, d = fn.sx_in()
    g = fn.call([x, d])[0]
    return ca.Function(f"jac_{fn.name()}", [x, d, ca.SX.sym("out", g.sparsity())],
                       [ca.jacobian(g, x), ca.SX(g.numel(), d.numel())])


def _compile(fns: list[ca.Function], paths: list[Path]) -> None:
    """C code of each function and its Jacobian, compiled into ``paths`` by one compiler process each."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC)")
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=paths[0].parent) as tmp:
        jobs = []
        for fn, path in zip(fns, paths):
            source = f"{fn.name()}.c"
            gen = ca.CodeGenerator(source, {"with_header": False})
            gen.add(fn)
            gen.add(_jacobian(fn))
            gen.generate(tmp + os.sep)
            target = Path(tmp) / path.name
            jobs.append((subprocess.Popen([cc, *FLAGS, str(Path(tmp) / source), "-o", str(target)],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True), target, path))
        errors = []
        for proc, target, path in jobs:
            _, err = proc.communicate(timeout=TIMEOUT)
            if proc.returncode != 0:
                errors.append(f"{Path(cc).name} failed: {err.strip() or proc.returncode}")
                continue
            try:
                os.replace(target, path)  # atomic: a process that compiles the same function meanwhile loses nothing
            except OSError:
                if not path.exists():  # (Windows cannot replace a library another process has loaded)
                    raise
        if errors:
            raise RuntimeError(errors[0])


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _fail(line: str) -> None:
    global _broken
    if not _broken:
        _broken = True
        print(line, file=sys.stderr)
