"""Atomic output for experiments: ``results.json`` and PNG figures in an output folder.

Every file is written to a temporary name in the same folder and then renamed over the target, so
a run killed while saving leaves either the old file or the new one, never half of one.
"""
from __future__ import annotations

import functools
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .._version import __version__

__all__ = ["write_json_atomic", "write_bytes_atomic", "write_text_atomic", "save_figure_atomic", "to_jsonable",
           "remove_stale_temporaries", "run_header", "machine_info"]


def to_jsonable(obj):
    """Convert NumPy scalars and arrays (recursively) to plain Python for ``json``."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None  # JSON has no NaN/inf; such entries are reported separately by the caller
    return obj


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _temporary_affixes(name: str) -> tuple[str, str]:
    """(prefix, suffix) of the temporary files an atomic write of a file ``name`` makes: ``.NAME.`` and
    ``.tmp`` around ``tempfile.mkstemp``'s random part. ``remove_stale_temporaries`` finds them by the
    same two, so the two cannot drift apart."""
    return f".{name}.", ".tmp"


def _atomic_target(path: Path):
    """A temporary file beside ``path``, readable as a normal new file would be (0666 & ~umask)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix, suffix = _temporary_affixes(path.name)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=prefix, suffix=suffix)
    os.fchmod(fd, 0o666 & ~_umask())
    os.close(fd)
    return Path(tmp)


def remove_stale_temporaries(folder, name: str) -> int:
    """Delete the temporary files a killed writer of ``folder/name`` (``write_json_atomic``,
    ``write_bytes_atomic``, ``save_figure_atomic``) left behind; returns how many. Call it only where
    no other process may be writing that file (a run folder under its lock)."""
    prefix, suffix = _temporary_affixes(name)
    n = 0
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    for tmp in folder.iterdir():
        stale = tmp.name.startswith(prefix) and tmp.name.endswith(suffix) and len(tmp.name) > len(prefix + suffix)
        if stale and tmp.is_file():
            tmp.unlink(missing_ok=True)
            n += 1
    return n


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename); returns the path."""
    path = Path(path)
    tmp = _atomic_target(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (``write_bytes_atomic``)."""
    return write_bytes_atomic(path, text.encode())


def write_json_atomic(path, data) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically; returns the path."""
    path = Path(path)
    tmp = _atomic_target(path)
    try:
        tmp.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def save_figure_atomic(fig, path, **kwargs) -> Path:
    """``fig.savefig`` to ``path`` atomically (PNG); returns the path."""
    path = Path(path)
    tmp = _atomic_target(path)
    try:
        fig.savefig(tmp, format="png", **kwargs)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _git_commit(start: Path) -> str | None:
    """The commit of the git checkout holding ``start`` (None outside one or without git)."""
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=start, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


# ------------------------------------------------------------------------------ where a result was made
def _cpuinfo_first_block() -> dict:
    """``{field: value}`` of the first processor in /proc/cpuinfo ({} where there is none)."""
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read(65536)
    except OSError:
        return {}
    fields = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def _cpu() -> tuple:
    """(CPU model name, CPU identity: vendor, family, model, stepping or the ARM implementer and part)."""
    import platform

    info = _cpuinfo_first_block()
    name = info.get("model name") or info.get("Hardware") or None
    if "vendor_id" in info:
        ident = " ".join(f"{k.replace('cpu ', '')} {info[k]}" for k in ("cpu family", "model", "stepping") if k in info)
        ident = f"{info['vendor_id']} {ident}".strip()
    elif "CPU implementer" in info:
        ident = f"implementer {info['CPU implementer']} part {info.get('CPU part', '?')}"
    else:
        ident = None
    if name is None and platform.system() == "Darwin":
        import subprocess

        try:   # one sysctl read, a few milliseconds
            out = subprocess.run(["sysctl", "-n", "machdep.cpu.brand_string"], capture_output=True, text=True,
                                 timeout=2)
            name = out.stdout.strip() or None
        except (OSError, subprocess.SubprocessError):
            pass
    return name or platform.processor() or None, ident


def _numpy_simd() -> dict:
    """NumPy's SIMD levels: compiled-in baseline, the dispatch targets this CPU runs, the CPU's features."""
    import importlib

    mod = None
    for name in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):   # NumPy 2.x, 1.x
        try:
            mod = importlib.import_module(name)
            break
        except ImportError:
            continue
    baseline = getattr(mod, "__cpu_baseline__", None)
    dispatch = getattr(mod, "__cpu_dispatch__", None)
    features = getattr(mod, "__cpu_features__", None)
    features = dict(features) if isinstance(features, dict) else None
    return {"baseline": list(baseline) if baseline is not None else None,
            "dispatched": ([d for d in dispatch if features.get(d)]
                           if dispatch is not None and features is not None else None),
            "cpu_features": sorted(k for k, v in features.items() if v) if features is not None else None}


def _numpy_blas_build() -> dict:
    """The BLAS NumPy was built against (name, version), from ``numpy.show_config(mode="dicts")``."""
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return {"library": blas.get("name"), "version": blas.get("version")}
    except Exception:     # NumPy < 1.26 has no dict mode; the build record is optional
        return {"library": None, "version": None}


_OPENBLAS_SYMBOLS = {   # scipy-openblas (NumPy's wheels) first, then a plain OpenBLAS
    "corename": ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_",
                 "openblas_get_corename"),
    "threads": ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads64_",
                "openblas_get_num_threads"),
}


@functools.lru_cache(maxsize=1)
def _openblas_library():
    """ctypes handle of the OpenBLAS this process has loaded (Linux: from /proc/self/maps), or None."""
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line})
    except OSError:
        return None
    for path in paths:
        try:
            return ctypes.CDLL(path)
        except OSError:
            continue
    return None


def _openblas_call(what: str):
    """OpenBLAS's core name (str) or thread count (int) through its own C API, or None."""
    import ctypes

    lib = _openblas_library()
    for name in _OPENBLAS_SYMBOLS[what] if lib is not None else ():
        fn = getattr(lib, name, None)
        if fn is not None:
            fn.restype = ctypes.c_char_p if what == "corename" else ctypes.c_int
            value = fn()
            return value.decode(errors="replace") if isinstance(value, bytes) else value
    return None


def _threadpool_blas():
    """threadpoolctl's record of the first BLAS loaded (dict), or None without threadpoolctl / a BLAS."""
    try:
        import threadpoolctl
    except ImportError:
        return None
    try:
        return next((i for i in threadpoolctl.threadpool_info() if i.get("user_api") == "blas"), None)
    except Exception:
        return None


@functools.lru_cache(maxsize=1)
def _static_machine_info() -> dict:
    """The parts of ``machine_info`` that cannot change while the process runs (computed once)."""
    import platform

    def guarded(fn, default):
        try:
            return fn()
        except Exception:
            return default

    cpu, cpu_id = guarded(_cpu, (None, None))
    libc = guarded(platform.libc_ver, ("", ""))
    blas = guarded(_numpy_blas_build, {"library": None, "version": None})
    pool = guarded(_threadpool_blas, None)
    if pool is not None:
        blas = {"library": blas["library"] or pool.get("internal_api"), "version": pool.get("version") or blas["version"],
                "core": pool.get("architecture"), "threading_layer": pool.get("threading_layer")}
    else:
        blas = {**blas, "core": guarded(lambda: _openblas_call("corename"), None), "threading_layer": None}
    return {"cpu": cpu, "cpu_id": cpu_id, "cpu_count": os.cpu_count(),
            "arch": platform.machine() or None, "system": platform.system() or None,
            "platform": guarded(platform.platform, None),
            "libc": " ".join(libc).strip() or None,
            "python": platform.python_version(), "python_implementation": platform.python_implementation(),
            "simd": guarded(_numpy_simd, {"baseline": None, "dispatched": None, "cpu_features": None}),
            "blas": blas}


def _blas_threads():
    """The BLAS thread count now (it changes at run time, e.g. ``set_blas_threads(1)``), or None."""
    pool = _threadpool_blas()
    if pool is not None:
        return pool.get("num_threads")
    return _openblas_call("threads")


def machine_info() -> dict:
    """Where a result is made: the machine, NumPy's SIMD level and the BLAS, for a results.json header.

    The same code, seed and package versions give the same bits only on the same kind of machine:
    NumPy picks SIMD kernels at run time by the CPU's features, and OpenBLAS picks its kernels by the
    CPU's core type, so another CPU may round a product differently. Returns::

        {"cpu": model name, "cpu_id": vendor, family, model, stepping (x86) or implementer, part (ARM),
         "cpu_count", "arch", "system", "platform", "libc", "python", "python_implementation",
         "simd": {"baseline": NumPy's compiled-in SIMD targets,
                  "dispatched": its run-time dispatch targets this CPU supports (the kernels in use),
                  "cpu_features": the CPU features NumPy detected},
         "blas": {"library", "version", "core": the kernel type the BLAS chose for this CPU (OpenBLAS's
                  core name, e.g. "Haswell", "Zen", "SkylakeX"), "threading_layer", "threads"}}

    Any field that cannot be found here is None; the function never raises. The BLAS record comes
    from threadpoolctl when it is installed, else from NumPy's build record and OpenBLAS's own C API
    (core name and thread count; Linux only). Everything except the thread count is computed once per
    process; the thread count is the pool's at the time of the call (``set_blas_threads`` changes it;
    the deep trainers run under one thread whatever it is).
    """
    import copy

    info = copy.deepcopy(_static_machine_info())
    try:
        info["blas"]["threads"] = _blas_threads()
    except Exception:
        info["blas"]["threads"] = None
    return info


def library_versions(packages=("numpy", "gymnasium", "mujoco")) -> dict:
    """{"rvf": this project's version, then each package's ``__version__`` as imported now (None if it
    is not installed)}: what a deep run's results.json records as its ``versions``."""
    import importlib

    out = {"rvf": __version__}
    for name in packages:
        try:
            out[name] = importlib.import_module(name).__version__   # lazily: mujoco is optional and slow to import
        except ImportError:
            out[name] = None
    return out


def run_header(experiment: str, argv=None, seed=None) -> dict:
    """The header every results.json starts with: what ran, with which code, when, and where.

    {"experiment", "command", "seed", "rvf_version", "git_commit", "versions" (numpy, scipy,
    gymnasium, mujoco, matplotlib; None if not installed), "timestamp" (UTC, ISO 8601),
    "machine" (``machine_info()``: CPU, SIMD level, BLAS and its core type, Python, platform)}.
    """
    import datetime
    import importlib.metadata as md
    import shlex
    import sys

    def version(pkg):
        try:
            return md.version(pkg)
        except md.PackageNotFoundError:
            return None

    args = sys.argv[1:] if argv is None else list(argv)
    mod = f"python -m {experiment}" if "." in experiment else experiment

    return {"experiment": experiment, "command": " ".join([mod, *map(shlex.quote, map(str, args))]),
            "seed": seed, "rvf_version": __version__,
            "git_commit": _git_commit(Path(__file__).resolve().parent),
            "versions": {p: version(p) for p in ("numpy", "scipy", "gymnasium", "mujoco", "matplotlib")},
            "timestamp": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "machine": machine_info()}
