"""Platform workarounds of the Monte Carlo studies, all in one place.

Each says why it is there; each has a test that fails when it stops working
(tests/test_montecarlo.py):

- :func:`keep_freed_memory`: glibc's ``mallopt`` through ctypes, so that a
  batch's large arrays come from the heap, not from fresh mappings.
- :data:`WORKER_ENVIRON`: the environment Dask's nanny gives its workers,
  without the trim threshold that fixes glibc's mmap threshold.
- :func:`start_worker_server`: the forkserver the embedded cluster's
  workers are forked from, with Dask and this package imported.
- :func:`skip_forkserver_preload`: a private flag of Dask's, so that it
  does not import its optional packages to preload a running forkserver.
- :func:`restore_environment`: Dask's nanny leaves its workers' variables
  in this process's environment; they are set back.
- :func:`sigint_ignored`: processes started inside ignore Ctrl-C, which
  only this process handles.
- :func:`quiet_interrupted_gathers`: asyncio's traceback of a Dask gather
  that a Ctrl-C left behind is not printed."""

import contextlib
import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading

# glibc's malloc maps every array above its mmap threshold (128 kB at
# first, adapting) anew and unmaps it when freed, and returns the top of its
# heap to the system past its trim threshold. A batch of 100 samples
# allocates and frees arrays of 0.1 to 200 MB at every step, noise block and
# measurement: hundreds of thousands of page faults per batch, a tenth of
# its time or more (benchmarks/RESULTS.md). Above these thresholds the
# freed memory stays in the process for the next array.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3


_KEEP_FREED = ((M_MMAP_THRESHOLD, 512 * 2**20), (M_TRIM_THRESHOLD, 1024 * 2**20))


# glibc before 2.35 takes an mmap threshold of at most 32 MiB.
_OLD_GLIBC_MMAP_THRESHOLD = 32 * 2**20


_freed_kept = None


def keep_freed_memory() -> bool:
    """Tells this process's C allocator (glibc's) to keep freed memory for
    reuse rather than return it to the system at once: arrays up to 512 MiB
    (32 MiB before glibc 2.35) come from its heap, and up to 1 GiB of freed
    heap stays in the process. In a thread other than the main one (a Dask
    worker's task) glibc's heaps grow 64 MiB at a time, and a larger array
    is still mapped anew: there a warm batch of 100 took 63,000 page faults
    (109,000 without; 400 in the main thread), unless the process has one
    heap for all threads (environment variable MALLOC_ARENA_MAX=1, which
    :func:`dask_client`'s local cluster sets: 250). :func:`run_batch` calls it;
    the process's resident memory then stays near its peak. Returns whether
    the allocator took both settings (False off glibc, where nothing
    changes)."""
    global _freed_kept
    if _freed_kept is None:
        try:
            mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
        except (OSError, AttributeError, TypeError):
            _freed_kept = False  # not glibc
        else:
            taken = [mallopt(option, value) == 1 for option, value in _KEEP_FREED]
            if not taken[0]:
                taken[0] = mallopt(M_MMAP_THRESHOLD, _OLD_GLIBC_MMAP_THRESHOLD) == 1
            _freed_kept = all(taken)
    return _freed_kept


# Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which also
# fixes glibc's mmap threshold, so every array over 128 kB is mapped and
# unmapped anew, and a batch ran much slower. A task runs in a thread, whose
# glibc heaps grow 64 MiB at a time; with one heap for every thread, as a
# plain process's main thread has, a warm batch takes a few hundred page
# faults instead of tens of thousands (benchmarks/RESULTS.md).
# The rest are Dask's own defaults (one OpenMP, MKL and OpenBLAS thread),
# named here so that the worker server gets them before Dask is imported.
WORKER_ENVIRON = {
    f"distributed.nanny.pre-spawn-environ.{name}": value
    for name, value in {
        "MALLOC_TRIM_THRESHOLD_": None,
        "MALLOC_ARENA_MAX": "1",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }.items()
}


# What the embedded cluster's worker server imports before it forks them.
_SERVER_MODULES = ["distributed", "drake_formation.montecarlo"]


def start_worker_server() -> bool:
    """Starts, in the background, the process that the embedded cluster's
    workers are forked from (multiprocessing's forkserver), which imports
    Dask and this package first: a worker then starts in milliseconds, not
    in the second that a new interpreter's imports take (the study's
    figures with either: benchmarks/RESULTS.md).
    Called early, its imports run beside the caller's own work;
    :func:`dask_client` calls it otherwise. Returns whether workers will be
    forked: on Linux, if the server starts (elsewhere, or if it cannot,
    the cluster spawns them as Dask does). The server starts once per
    process, with the workers' environment (Dask's
    ``distributed.nanny.pre-spawn-environ`` as its nanny reads it, and its
    PYTHONHASHSEED: OMP_NUM_THREADS=1, MALLOC_ARENA_MAX=1, ...) and
    Ctrl-C ignored (only this process stops; it shuts the workers down); a
    forkserver that this process started before is reused as it is. It
    stays until this process exits (about 100 MiB resident), so that the
    next cluster starts as fast."""
    import multiprocessing
    from multiprocessing import forkserver

    # Elsewhere spawned: macOS's system libraries are not safe across a fork.
    linux = sys.platform.startswith("linux")
    if not linux or "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    import dask

    # Without importing Dask's distributed (0.35 s), which the server does.
    with dask.config.set(WORKER_ENVIRON):  # undone in place on exit: copied
        config = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
    # As Dask's nanny reads it: a variable set here wins, None sets nothing,
    # and the nanny's hash seed (one for every worker, restarted ones too).
    environ = {k: os.environ.get(k, str(v)) for k, v in config.items() if v is not None}
    if environ.get("PYTHONHASHSEED") in (None, "0"):
        environ["PYTHONHASHSEED"] = "6640"
    saved = dict(os.environ)
    try:
        with sigint_ignored():
            os.environ.update(environ)
            forkserver.set_forkserver_preload(_SERVER_MODULES)
            forkserver.ensure_running()
    except OSError:
        return False  # the cluster spawns its workers instead
    finally:
        restore_environment(saved, environ)
    return True


@contextlib.contextmanager
def sigint_ignored():
    """Ignores Ctrl-C inside (in the main thread, the only one that may set
    a handler): processes started there inherit the ignored SIGINT, so that
    a Ctrl-C, which reaches the whole process group, stops only this
    process, which shuts them down."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


def restore_environment(saved: dict, keys) -> None:
    """Sets ``keys`` of os.environ back to their values in ``saved``
    (removes those it did not hold)."""
    for key in keys:
        if key in saved:
            os.environ[key] = saved[key]
        else:
            os.environ.pop(key, None)


def skip_forkserver_preload() -> bool:
    """Tells Dask that the forkserver's preload is chosen already (its
    private flag ``distributed.utils._forkserver_preload_set``): Dask would
    otherwise import its optional packages (pandas among them, 0.4 s) to
    choose what a forkserver preloads, though :func:`start_worker_server`'s
    is running. Returns whether this Dask has the flag (if not, nothing
    changes but the time)."""
    import distributed.utils

    if not hasattr(distributed.utils, "_forkserver_preload_set"):
        return False
    distributed.utils._forkserver_preload_set = True
    return True


class _InterruptedGather(logging.Filter):
    """Drops asyncio's report of a Dask gather that a Ctrl-C left behind."""

    def filter(self, record) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        return not (
            type(error).__name__ == "AllExit"
            and type(error).__module__ == "distributed.client"
        )


_interrupted_gather = _InterruptedGather()


def quiet_interrupted_gathers() -> None:
    """Keeps asyncio from printing "Task exception was never retrieved"
    and a traceback of Dask's ``AllExit`` after a Ctrl-C: a
    ``future.result()`` interrupted in the main thread leaves Dask's gather
    task on its event loop, which ends in AllExit (the futures cancelled)
    with nobody to retrieve it, and asyncio logs that when the task is
    collected, maybe after the command said it was interrupted. The filter
    stays on the ``asyncio`` logger (once per process) and drops only
    those records."""
    logger = logging.getLogger("asyncio")
    if _interrupted_gather not in logger.filters:
        logger.addFilter(_interrupted_gather)
