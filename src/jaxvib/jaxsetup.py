"""jaxvib's JAX configuration, the one owner of it: float64, CPU devices, compile cache.

Nothing here runs at import: importing jaxvib leaves JAX's global defaults alone (a user's
own JAX code in the same process keeps float32 and one device). :func:`configure` applies
jaxvib's settings; the CLI calls it before a command that computes, and so does each API
entry point that computes (``run_study``, ``run_sweep``, ``study_sensitivity``, ...). It
changes process-wide JAX settings, because JAX cannot scope them to jaxvib's computations:

- ``jax_enable_x64`` on: eigenvalues of springs from 3e2 to 4e6 N/m need float64.
- ``jax_num_cpu_devices``: one CPU device per core this process may use (XLA runs one batch
  on one device, so on about one core; the batch evaluators split each batch over the
  devices), unless ``JAXVIB_CPU_DEVICES`` says how many, the user chose a count already
  (``jax_num_cpu_devices``, ``JAX_NUM_CPU_DEVICES`` or
  ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS``), or JAX already started its
  backends (their devices are fixed then).
- the persistent compilation cache in :func:`cache_dir`, so a process reuses what an earlier
  one compiled, unless ``JAXVIB_NO_COMPILE_CACHE=1`` (the CLI's ``--no-compile-cache``) or
  the user set ``jax_compilation_cache_dir`` already; with either cache its entries are keyed
  without the CPU device a program was compiled for, so a program that runs on every device
  compiles once (:func:`_one_entry_for_every_device`). jaxvib's own cache keeps JAX's entries
  sealed and reads them safely (:mod:`jaxvib.compile_cache`; docs/trust.md), and its keys do
  not name the folder, so a moved cache is still hit (:func:`_checked_entries`).

The cache directory is keyed by the jax and jaxlib versions and a hash of the CPU's feature
flags: XLA compiles for the CPU it runs on, and an executable loaded on a CPU without those
features dies of SIGILL. This module's path helpers import no jax (``jaxvib cache info``
stays fast).
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import sys
import threading
import warnings
from importlib.metadata import version
from pathlib import Path

ENV_NO_CACHE = "JAXVIB_NO_COMPILE_CACHE"
ENV_CACHE_DIR = "JAXVIB_CACHE_DIR"
ENV_DEVICES = "JAXVIB_CPU_DEVICES"
CACHE_PREFIX = "xla-"

_LOCK = threading.Lock()
_APPLIED: dict | None = None


def cpu_flags_hash() -> str:
    """12 hex digits of sha256 over the CPU's feature flags (``/proc/cpuinfo``'s ``flags``
    line on Linux; elsewhere the processor name and machine type)."""
    text = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith(("flags", "Features")):  # x86 / ARM
                    text = " ".join(sorted(line.split(":", 1)[1].split()))
                    break
    except OSError:
        pass
    if not text:
        text = f"{platform.processor()}|{platform.machine()}"
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def cache_root() -> Path:
    """jaxvib's cache directory: ``JAXVIB_CACHE_DIR`` or the user's cache directory
    (``platformdirs.user_cache_dir("jaxvib")``)."""
    text = os.environ.get(ENV_CACHE_DIR, "").strip()
    if text:
        return Path(text).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("jaxvib"))


def cache_dir() -> Path:
    """This machine's and this JAX's compile cache: ``cache_root()/xla-jaxV-jaxlibV-FLAGS``."""
    name = f"{CACHE_PREFIX}jax{version('jax')}-jaxlib{version('jaxlib')}-{cpu_flags_hash()}"
    return cache_root() / name


def cache_disabled() -> bool:
    """Whether ``JAXVIB_NO_COMPILE_CACHE`` turns the compile cache off ("1"; "0" or unset:
    on)."""
    text = os.environ.get(ENV_NO_CACHE, "").strip()
    if text not in ("", "0", "1"):
        raise ValueError(f"environment variable {ENV_NO_CACHE} must be 0 or 1; got {text!r}")
    return text == "1"


def cpu_cores() -> int:
    """CPU cores this process may run on (its affinity mask; all cores where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - platforms without affinity masks
        return os.cpu_count() or 1


def wanted_devices() -> int:
    """CPU devices jaxvib asks for: ``JAXVIB_CPU_DEVICES``, or this process's cores."""
    text = os.environ.get(ENV_DEVICES, "").strip()
    if text:
        try:
            wanted = int(text)
        except ValueError:
            wanted = 0
        if wanted < 1:
            raise ValueError(
                f"environment variable {ENV_DEVICES} must be an integer >= 1; got {text!r}"
            )
        return wanted
    return cpu_cores()


# The XLA flags every jaxvib process computes with: in-process runs, pool workers (which
# inherit this environment) and Dask workers (which call configure too).
# - XLA's multi-threaded Eigen kernels do not give the single-threaded kernels' last bits: with
#   the flag in the workers only, their rows differed from in-process rows in
#   mlrf_frame_share and gradients.
# - XLA CPU's loop emitter instead of its MLIR fusion emitters, and LLVM's optimisation level
#   1 instead of 2: together they compile the evaluator in a little over half the time, and
#   it runs as fast (its time is the eigensolver's; benchmarks/throughput.py prints the first
#   compile and the rates).
XLA_FLAGS = (
    "--xla_cpu_multi_thread_eigen=false --xla_cpu_use_fusion_emitters=false "
    "--xla_backend_optimization_level=1"
)


def _xla_flags() -> None:
    """Add each flag of :data:`XLA_FLAGS` to the environment unless the user set that flag or
    this process has started JAX's backend already (too late for it: its workers then inherit
    the environment unchanged and compute as it does)."""
    flags = os.environ.get("XLA_FLAGS", "")
    missing = [f for f in XLA_FLAGS.split() if f.split("=", 1)[0] not in flags]
    if not missing:
        return
    started = True
    if "jax" not in sys.modules:
        started = False
    else:
        try:
            from jax._src import xla_bridge

            started = xla_bridge.backends_are_initialized()
        except (ImportError, AttributeError):  # pragma: no cover - another JAX layout
            pass
    if not started:
        os.environ["XLA_FLAGS"] = " ".join([flags, *missing]).strip()


def configure(*, compile_cache: bool | None = None) -> dict:
    """Apply jaxvib's JAX settings (see the module doc) once per process; later calls return
    what the first one did: ``{"x64": True, "cpu_devices": int | None, "compile_cache":
    str | None}`` (None: left as JAX or the user had it).

    ``compile_cache=False`` keeps the persistent cache off, as ``JAXVIB_NO_COMPILE_CACHE=1``
    does; None follows that variable.
    """
    global _APPLIED
    with _LOCK:
        if _APPLIED is not None:
            return dict(_APPLIED)
        use_cache = (not cache_disabled()) if compile_cache is None else bool(compile_cache)
        devices = wanted_devices()  # bad input fails before JAX is touched
        _xla_flags()
        level = _cpp_log_level()
        import jax

        if level is not None:
            _set_loaded_cpp_log_level(level)

        jax.config.update("jax_enable_x64", True)
        applied = {"x64": True, "cpu_devices": _set_devices(jax, devices), "compile_cache": None}
        if use_cache and jax.config.jax_compilation_cache_dir is None:
            path = cache_dir()
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:  # a read-only home: compile as without a cache
                from jaxvib.compile_cache import CacheWarning

                why = exc.strerror or type(exc).__name__
                text = f"compile cache {path} cannot be created ({why}); compiling without it"
                warnings.warn(text, CacheWarning, stacklevel=2)
                _APPLIED = applied
                return dict(applied)
            _checked_entries(jax, path)
            # jaxvib's functions compile in well under JAX's default 1 s threshold each, and
            # their sum is what a process start pays: cache every one, whatever its size
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
            jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
            applied["compile_cache"] = str(path)
        if jax.config.jax_compilation_cache_dir is not None:
            _one_entry_for_every_device()
        _APPLIED = applied
        return dict(applied)


def _checked_entries(jax, path: Path) -> None:
    """Use ``path`` as JAX's cache, its entries sealed and read safely
    (:mod:`jaxvib.compile_cache`), and keyed without the folder's own path.

    JAX's default ``jax_persistent_cache_enable_xla_caches`` names a GPU autotuning folder
    inside the cache folder in every compile's options, and the cache key hashes those
    options: a cache moved or copied elsewhere (``JAXVIB_CACHE_DIR`` pointed at a copy) had a
    new key for every entry and compiled everything again. jaxvib compiles for CPUs only, so
    that GPU cache is turned off and the key no longer depends on where the folder is."""
    from jaxvib.compile_cache import install

    install(str(path))
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_enable_xla_caches", "none")


def _cpp_log_level() -> int | None:
    """Hide the warnings of XLA's C++ log unless the user chose to see them.

    XLA logs a warning on every compile-cache load ("Assume version compatibility. PjRt-IFRT
    does not track XLA executable versions"), which would land in every script's stderr.
    ``TF_CPP_MIN_LOG_LEVEL`` is read once, when jaxlib loads, and ``import jax`` itself sets
    it to ``1`` (warnings shown) where it is unset: so a script that imported JAX before
    jaxvib configured it (``from jaxvib.evaluate import ...`` does) had the level fixed
    already, and setting the variable here was too late. Unset or ``1`` (JAX's own default)
    counts as not chosen: the level becomes 2 for this process and the worker processes it
    starts. The level to apply to the loaded log (2 or 3), or None where the user asked for
    warnings (``0``) or wrote no number."""
    value = os.environ.get("TF_CPP_MIN_LOG_LEVEL")
    if value in (None, "1"):
        os.environ["TF_CPP_MIN_LOG_LEVEL"] = value = "2"
    try:
        level = int(value)
    except ValueError:
        return None
    return min(level, 3) if level >= 2 else None


def _set_loaded_cpp_log_level(level: int) -> None:
    """Set the minimum level of the already loaded C++ log, as JAX's own
    ``jax_logging_level`` option does (without that option's Python-logger side effects);
    a jaxlib without the setter keeps its level."""
    try:
        from jax._src.lib import utils

        # TF_CPP_MIN_LOG_LEVEL 2 (no warnings) and 3 are absl's minimum severities 2 (error)
        # and 3 (fatal)
        utils.absl_set_min_log_level(level)
    except (ImportError, AttributeError):  # pragma: no cover - another jaxlib layout
        pass


def load_lapack_pointers() -> None:
    """Load scipy's two Cython modules of LAPACK and BLAS pointers without the scipy.linalg
    package around them; for a process jaxvib owns (the CLI calls it).

    jaxlib takes its LAPACK kernels from ``scipy.linalg.cython_lapack`` and ``cython_blas``
    when a program first calls one (every eigensolve), and importing those imports all of
    scipy.linalg first: a quarter of a second that a one-design command would pay on every
    start, for two extension modules. They are loaded from their files under their own
    names, so jaxlib's import finds them and the kernels are scipy's own; scipy.linalg loads
    as usual if anything imports it later (it then lacks the two as attributes until they are
    imported by name, which is why a library user's process is left alone). Nothing happens
    where scipy.linalg is loaded already or the files are not found (jaxlib imports it)."""
    if "scipy.linalg" in sys.modules or "scipy.linalg.cython_lapack" in sys.modules:
        return
    import importlib.machinery
    import importlib.util

    try:
        scipy = importlib.util.find_spec("scipy")
    except (ImportError, ValueError):
        return
    if scipy is None or not scipy.submodule_search_locations:
        return
    folder = Path(next(iter(scipy.submodule_search_locations))) / "linalg"
    loaded = []
    for name in ("cython_blas", "cython_lapack"):  # lapack's module imports blas's
        files = [folder / f"{name}{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES]
        path = next((f for f in files if f.is_file()), None)
        full = f"scipy.linalg.{name}"
        spec = None if path is None else importlib.util.spec_from_file_location(full, path)
        if spec is None or spec.loader is None:
            break
        module = importlib.util.module_from_spec(spec)
        sys.modules[full] = module
        try:
            spec.loader.exec_module(module)
        except Exception:  # noqa: BLE001 - any failure: leave the import to jaxlib
            break
        loaded.append(full)
    else:
        return
    for full in [*loaded, f"scipy.linalg.{name}"]:
        sys.modules.pop(full, None)


def _one_entry_for_every_device() -> None:
    """Key the compile cache's entries without the device a program was compiled for.

    jaxvib runs one single-device program on every CPU device (``evaluate.devices``), and
    JAX compiles a jitted function once per device it runs on. An XLA CPU executable does
    not depend on that device (JAX loads a cached one onto whichever devices the call names),
    but JAX's cache key keeps the device assignment on every platform except GPU
    (``jax/_src/cache_key.py``), so each device would compile the same program again. With
    the assignment left out of the key, the second device loads the first one's executable:
    one compile per machine. A JAX without that private helper keeps its own key (then each
    device compiles, as correct and slower)."""
    try:
        from jax._src import cache_key
    except ImportError:  # pragma: no cover - another JAX layout
        return
    hash_options = getattr(cache_key, "_hash_serialized_compile_options", None)
    if hash_options is None or getattr(hash_options, "_jaxvib", False):
        return

    def stripped(hash_obj, compile_options, strip_device_assignment=False):
        return hash_options(hash_obj, compile_options, strip_device_assignment=True)

    stripped._jaxvib = True
    cache_key._hash_serialized_compile_options = stripped


def _set_devices(jax, wanted: int) -> int | None:
    chosen = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    if wanted <= 1 or chosen or jax.config.jax_num_cpu_devices != -1:
        return None
    try:
        jax.config.update("jax_num_cpu_devices", wanted)
    except RuntimeError:  # JAX already started its backends: their devices stay as they are
        return None
    return wanted


def cache_listing() -> list[dict]:
    """Every compile cache under :func:`cache_root` (this one and those of other jax versions
    or CPUs): ``{"path", "current", "entries", "bytes"}``, the current one first."""
    root, current = cache_root(), cache_dir()
    found = [p for p in root.glob(f"{CACHE_PREFIX}*") if p.is_dir()] if root.is_dir() else []
    if current not in found:
        found.append(current)
    rows = []
    for path in sorted(found, key=lambda p: (p != current, p.name)):
        files = [f for f in path.rglob("*") if f.is_file()] if path.is_dir() else []
        rows.append(
            {
                "path": str(path),
                "current": path == current,
                "exists": path.is_dir(),
                "entries": sum(f.name.endswith("-cache") for f in files),  # JAX's entry suffix
                "programs": sum(f.name.endswith(".exported") for f in files),  # traced ones
                "bytes": sum(f.stat().st_size for f in files),
            }
        )
    return rows


def clear_caches() -> list[dict]:
    """Delete every compile cache under :func:`cache_root` (only jaxvib's ``xla-*``
    folders: the root may be a folder the user shares); what was deleted, as listed before."""
    removed = [row for row in cache_listing() if row["exists"]]
    for row in removed:
        shutil.rmtree(row["path"])
    return removed
