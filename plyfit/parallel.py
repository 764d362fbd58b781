"""Run independent tasks serially or in worker processes, and never leave a process behind.

    from plyfit.parallel import open_pool

    with open_pool(workers, initializer=init, initargs=(card, recordings)) as pool:
        results = pool.map(task, [(a, b), (c, d)])      # results in the order of the tasks

One call for every command that spreads work (``plyfit diagnose``, ``plyfit campaign``):

* ``workers == 1``: :class:`SerialPool` runs the tasks in this process, in order; the
  initializer runs here once.
* ``workers > 1``: :class:`ProcessPool`, ``workers`` spawned processes (each with its share of the cores as
  BLAS threads unless the user set the thread variables, :class:`_worker_blas_threads`) that run ``initializer(*initargs)`` once at start -- while the parent
  goes on with its own work -- and then tasks, one at a time each, sent over a pipe of its
  own. Results come back in the order of the tasks whatever the order they finish in, so a
  result never depends on the number of workers.

Why not :class:`concurrent.futures.ProcessPoolExecutor`: under Ctrl-C every worker got the
SIGINT too, the executor's management thread and the queue feeder threads then waited on
each other in the interpreter's exit hooks (a `plyfit diagnose --workers 2` hung for more
than 12 minutes), and a SIGTERM killed the parent without a word to its 4 workers, which
lived on as orphans. Here:

* workers ignore SIGINT: Ctrl-C reaches the parent only, as KeyboardInterrupt; while
  workers start, SIGINT and SIGTERM are held back (:class:`_Deferred`) so that a
  half-started worker never prints a traceback (spawn rather than forkserver for the same
  reason: a fork server interrupted mid-request printed one);
* while a pool is open the parent turns SIGTERM into ``SystemExit(143)`` (128 + SIGTERM), so
  that cleanup code runs (``finally`` blocks, staged output folders removed), unless the
  application handles SIGTERM itself (``plyfit``'s ``main`` may raise its own exception and
  decide the exit code); the previous handler is restored when the pool closes;
* on *any* exception leaving the ``with`` block (KeyboardInterrupt, SystemExit, a failed
  task) the workers are terminated (SIGTERM, then SIGKILL after a grace period) and reaped
  before the exception goes on; a normal close asks them to stop and joins them;
* workers are daemonic and there are no queue feeder threads (one duplex pipe per worker,
  at most one task in flight per worker), so nothing is left for an exit hook to wait on;
* a worker that dies (killed, out of memory) fails the call with a
  :class:`~plyfit.errors.ComputationError` instead of waiting for ever.

A task that raises re-raises the same exception in the parent (with the worker's traceback
text appended to its message when it cannot be pickled).

* ``scheduler=ADDRESS``: :class:`DaskPool` sends the same tasks to an existing
  ``dask.distributed`` scheduler (optional extra ``pip install 'plyfit[dask]'``; its workers
  need plyfit installed; the initializer runs once on every worker, as a worker plugin).
  Without dask, or when the scheduler does not answer within :data:`CONNECT_TIMEOUT_S`, a
  :class:`~plyfit.errors.UsageError` says so in one line; :func:`check_scheduler` checks
  that before any work is done.

``map(fn, argsets, on_done=None)``: ``on_done(index, result)`` is called in this process as
each task finishes (progress), in every backend.

``run(tasks, then=None) -> {key: result}``: tasks that make further tasks. Each
:class:`Task` has a ``key`` of the caller's choosing; ``then(key, result)``, called in this
process as each task finishes, may return new tasks (they wait behind those already waiting,
first in first out), e.g. the jobs that need a finished result. The workers stay busy across
the dependency instead of waiting for a whole ``map`` to end; the results are found by key, so
nothing depends on the order in which tasks finish. A caller that wants the longest jobs first
gives them first.

Adding a backend: write a class with ``run(tasks, then=None) -> dict`` and
``map(fn, argsets, on_done=None) -> list`` (order preserved; :func:`_map_by_run` builds it on
``run``), ``close()`` and ``terminate()``, and a branch in :func:`open_pool`; callers do not
change.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import traceback
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait as _wait
from typing import Any, Callable, Hashable, Iterable, Sequence

from .errors import ComputationError, UsageError

BACKENDS = ("serial", "process", "dask")
CONNECT_TIMEOUT_S = 10.0   # a dask scheduler that does not answer within this is unreachable
GRACE_S = 2.0          # time a terminated worker gets before SIGKILL
POLL_S = 0.5           # how often a waiting parent checks that its workers are alive


@dataclass(frozen=True)
class Task:
    """One job of :meth:`run`: ``fn(*args)``, its result found under ``key``."""

    key: Hashable
    fn: Callable
    args: tuple = ()


Then = Callable[[Hashable, Any], Iterable[Task] | None]


class _Keys:
    """The keys of one :meth:`run` (a key given twice is a caller's bug)."""

    def __init__(self):
        self.seen: set = set()

    def add(self, tasks: Iterable[Task] | None) -> list[Task]:
        out = list(tasks or ())
        for t in out:
            if t.key in self.seen:
                raise ValueError(f"task key {t.key!r} given twice")
            self.seen.add(t.key)
        return out


def _map_by_run(pool, fn: Callable, argsets: Sequence[tuple], on_done: Callable | None) -> list:
    """``map`` on top of ``run``: keys are the task indices, ``on_done`` the ``then``."""
    argsets = list(argsets)

    def then(i, result):
        if on_done is not None:
            on_done(i, result)
        return None

    got = pool.run([Task(i, fn, tuple(a)) for i, a in enumerate(argsets)], then)
    return [got[i] for i in range(len(argsets))]


class SerialPool:
    """The pool interface, in this process (``workers == 1``)."""

    workers = 1

    def __init__(self, initializer: Callable | None = None, initargs: tuple = ()):
        if initializer is not None:
            initializer(*initargs)

    def map(self, fn: Callable, argsets: Sequence[tuple], on_done: Callable | None = None) -> list:
        """``[fn(*a) for a in argsets]``."""
        return _map_by_run(self, fn, argsets, on_done)

    def run(self, tasks: Sequence[Task], then: Then | None = None) -> dict:
        """The tasks and those that ``then`` makes, in order (module docstring)."""
        keys = _Keys()
        queue = deque(keys.add(tasks))
        out: dict = {}
        while queue:
            t = queue.popleft()
            out[t.key] = t.fn(*t.args)
            if then is not None:
                queue.extend(keys.add(then(t.key, out[t.key])))
        return out

    def close(self) -> None:
        pass

    def terminate(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _Deferred:
    """Hold SIGINT and SIGTERM back while workers start, then act on them.

    A signal arriving while a worker is handed its start-up data would cut the hand-over and
    make the half-started worker print an unpickling traceback. So, in the main thread:
    the signals are blocked (a worker started now inherits the mask and unblocks them once it
    ignores SIGINT) and their handlers only take note (a process-directed signal may be
    delivered to another thread, e.g. a BLAS thread, that does not block it). On leaving, the
    handlers and the mask are restored and a noted signal raises: KeyboardInterrupt for
    SIGINT, ``SystemExit(128 + SIGTERM)`` for SIGTERM.
    """

    def __init__(self):
        self.active = threading.current_thread() is threading.main_thread()
        self.noted: list[int] = []
        self.old = {}

    def __enter__(self):
        if not self.active:
            return self
        for s in _STOP_SIGNALS:
            self.old[s] = signal.signal(s, lambda signum, frame: self.noted.append(signum))
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, set(_STOP_SIGNALS))
        return self

    def __exit__(self, *exc):
        if not self.active:
            return False
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_UNBLOCK, set(_STOP_SIGNALS))   # pending ones are noted now
        for s, h in self.old.items():
            signal.signal(s, h)
        if exc[0] is None and self.noted:
            signum = signal.SIGTERM if signal.SIGTERM in self.noted else signal.SIGINT
            handler = self.old.get(signum)
            if callable(handler):            # the application's own handler (e.g. plyfit's main)
                handler(signum, None)
            if signum == signal.SIGTERM:
                raise SystemExit(128 + signal.SIGTERM)
            raise KeyboardInterrupt
        return False


# The thread counts of the BLAS/OpenMP libraries numpy and scipy may be built with.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                         "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


class _worker_blas_threads:
    """Workers start with their share of the cores as BLAS threads, max(1, cores // workers)
    (the variables of :data:`BLAS_THREAD_VARIABLES` that the user has not set are set so in
    the environment they inherit; this process's own is restored at once). With OpenBLAS's
    default of a thread per core in every worker, two workers ran four threads on two cores.
    Measured on the sample campaign (``benchmarks/bench_campaign.py --speed``, 2 cores, the
    serial run with OpenBLAS's default): ``--workers 2`` gave 1.26-1.71x, median 1.61x over 8
    pairs with one thread per worker, against 1.32x, 1.34x, 1.60x with a thread per core
    (``OPENBLAS_NUM_THREADS=2``, three pairs interleaved with three of the eight).
    """

    def __init__(self, workers: int):
        self.threads = max(1, (os.cpu_count() or 1) // max(1, workers))

    def __enter__(self):
        self.set = [v for v in BLAS_THREAD_VARIABLES if v not in os.environ]
        for v in self.set:
            os.environ[v] = str(self.threads)
        return self

    def __exit__(self, *exc):
        for v in self.set:
            os.environ.pop(v, None)
        return False


def _worker_main(conn, initializer, initargs) -> None:
    """Body of a worker process: initialise, then run tasks from ``conn`` until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the parent's business
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):                # blocked by the parent during start
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(_STOP_SIGNALS))
    try:
        if initializer is not None:
            initializer(*initargs)
        ready = (None, True, os.getpid())
    except BaseException as exc:  # noqa: BLE001 - reported to the parent with the first task
        ready = (None, False, _portable(exc))
    conn.send(ready)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return                                    # the parent has gone: stop
        if msg is None:
            return
        index, fn, args = msg
        try:
            out = (index, True, fn(*args))
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the parent
            out = (index, False, _portable(exc))
        try:
            conn.send(out)
        except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
            conn.send((index, False, _portable(exc)))


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a RuntimeError carrying its traceback text."""
    import pickle
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001
        text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        return RuntimeError(f"{type(exc).__name__} in a worker process: {exc}\n{text}")


class ProcessPool:
    """``workers`` processes, one pipe each (module docstring)."""

    def __init__(self, workers: int, initializer: Callable | None = None, initargs: tuple = (),
                 start_method: str | None = None):
        if workers < 2:
            raise UsageError(f"a process pool needs >= 2 workers, got {workers}")
        ctx = mp.get_context(start_method or "spawn")
        self.workers = int(workers)
        self._closed = False
        self._old_term = None
        self._install_term_handler()
        self._procs, self._conns = [], []
        self._ready = [False] * self.workers
        try:
            with _Deferred(), _worker_blas_threads(self.workers):
                for _ in range(self.workers):
                    parent, child = ctx.Pipe(duplex=True)
                    p = ctx.Process(target=_worker_main, args=(child, initializer, initargs), daemon=True)
                    p.start()
                    child.close()
                    self._procs.append(p)
                    self._conns.append(parent)
        except BaseException:
            self.terminate()
            raise

    # --- signals -----------------------------------------------------------------------------
    def _install_term_handler(self) -> None:
        """SIGTERM -> SystemExit(143) while the pool lives, unless the application already
        handles SIGTERM itself (then its handler stays)."""
        if threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None):
            return

        def on_term(signum, frame):
            raise SystemExit(128 + signum)

        self._old_term = signal.signal(signal.SIGTERM, on_term)

    def _restore_term_handler(self) -> None:
        if self._old_term is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._old_term)
            self._old_term = None

    # --- running -----------------------------------------------------------------------------
    def map(self, fn: Callable, argsets: Sequence[tuple], on_done: Callable | None = None) -> list:
        """``[fn(*a) for a in argsets]`` computed by the workers; order preserved."""
        return _map_by_run(self, fn, argsets, on_done)

    def run(self, tasks: Sequence[Task], then: Then | None = None) -> dict:
        """The tasks and those that ``then`` makes, on the workers (module docstring)."""
        if self._closed:
            raise ComputationError("the process pool is closed")
        try:
            return self._run(list(tasks), then)
        except BaseException:
            # a failed task, Ctrl-C, SIGTERM: the workers still busy would answer a later
            # call with stale results, and must not outlive the parent -- stop them all now
            self.terminate()
            raise

    def _run(self, tasks: list[Task], then: Then | None) -> dict:
        keys = _Keys()
        queue: deque = deque(keys.add(tasks))
        results: dict = {}
        busy: dict[int, tuple[int, Task]] = {}          # worker -> (message id, task)
        sent = [0]
        for w in range(self.workers):
            self._dispatch(w, queue, busy, sent)
        while queue or busy:
            conns = [c for w, c in enumerate(self._conns) if w in busy or not self._ready[w]]
            if not conns:
                raise ComputationError("the process pool has no live workers")
            for c in _wait(conns, timeout=POLL_S):
                w = self._conns.index(c)
                try:
                    index, ok, value = c.recv()
                except (EOFError, OSError):
                    raise ComputationError(f"worker process {self._procs[w].pid} died "
                                           f"(exit code {self._procs[w].exitcode})") from None
                if index is None:                       # the worker's start-up report
                    if not ok:
                        raise value
                    self._ready[w] = True
                else:
                    _, task = busy.pop(w)
                    if not ok:
                        raise value
                    results[task.key] = value
                    if then is not None:
                        queue.extend(keys.add(then(task.key, value)))
                for v in [w] + list(range(self.workers)):   # new tasks may serve idle workers too
                    self._dispatch(v, queue, busy, sent)
            self._check_alive(busy)
        return results

    def _dispatch(self, w, queue: deque, busy: dict, sent: list) -> None:
        if queue and w not in busy and self._ready[w]:
            task = queue.popleft()
            busy[w] = (sent[0], task)
            self._conns[w].send((sent[0], task.fn, task.args))
            sent[0] += 1

    def _check_alive(self, busy) -> None:
        for w, p in enumerate(self._procs):
            if (w in busy or not self._ready[w]) and not p.is_alive() and not self._conns[w].poll():
                raise ComputationError(f"worker process {p.pid} died (exit code {p.exitcode})")

    # --- ending ------------------------------------------------------------------------------
    def close(self) -> None:
        """Ask the workers to stop and join them (terminating any that do not)."""
        if self._closed:
            return
        for c in self._conns:
            try:
                c.send(None)
            except (OSError, ValueError):
                pass
        for p in self._procs:
            p.join(GRACE_S)
        self.terminate()

    def terminate(self) -> None:
        """Stop every worker now: SIGTERM, then SIGKILL after :data:`GRACE_S`; reap them all."""
        for p in self._procs:
            if p.is_alive():
                p.terminate()
        for p in self._procs:
            p.join(GRACE_S)
            if p.is_alive():
                p.kill()
                p.join(GRACE_S)
        for c in self._conns:
            try:
                c.close()
            except OSError:
                pass
        for p in self._procs:
            try:
                p.close()
            except ValueError:
                pass
        self._procs, self._conns = [], []
        self._closed = True
        self._restore_term_handler()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.terminate()
        return False

    def __del__(self):  # a pool dropped without close() must not leave processes behind
        try:
            if not self._closed:
                self.terminate()
        except Exception:  # noqa: BLE001
            pass


def open_pool(workers: int = 1, *, initializer: Callable | None = None, initargs: tuple = (),
              backend: str | None = None, scheduler: str | None = None):
    """A pool of ``workers`` (module docstring): serial for 1, processes otherwise, the dask
    cluster at ``scheduler`` when given.

    ``initializer(*initargs)`` runs once in every worker (for the serial pool: here) before
    any task, e.g. to build a model context that the tasks then use.
    """
    check_execution(workers, scheduler)
    if scheduler is not None:
        return DaskPool(scheduler, initializer, initargs)
    backend = backend or ("serial" if workers == 1 else "process")
    if backend == "dask":
        raise UsageError("the dask backend needs a scheduler address (--scheduler ADDRESS)")
    if backend not in BACKENDS:
        raise UsageError(f"unknown parallel backend {backend!r}; known: {', '.join(BACKENDS)}")
    if backend == "serial":
        return SerialPool(initializer, initargs)
    return ProcessPool(workers, initializer, initargs)


# --- dask.distributed ------------------------------------------------------------------------

def _dask_client(address: str):
    """A ``distributed.Client`` connected to ``address`` (one-line UsageError otherwise)."""
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask.distributed, which is not installed; "
                         "install it with: pip install 'plyfit[dask]'") from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UsageError(f"cannot reach the dask scheduler at {address!r} within "
                         f"{CONNECT_TIMEOUT_S:g} s ({reason})") from None


def check_scheduler(address: str) -> None:
    """Fail fast, before any work: dask missing or the scheduler not answering (UsageError)."""
    _dask_client(address).close()


def check_execution(workers: int, scheduler: str | None = None, *, reach: bool = False) -> None:
    """``--workers N`` (>= 1) or ``--scheduler ADDRESS``, not both (UsageError); with ``reach``
    also that the scheduler answers (:func:`check_scheduler`), so a command fails before any work."""
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    if scheduler is not None:
        if workers != 1:
            raise UsageError("give either --workers N (a local process pool) or --scheduler ADDRESS "
                             "(a dask cluster), not both")
        if reach:
            check_scheduler(scheduler)


def _dask_call(fn, args):
    """One task on a dask worker: the result, or the exception itself as a value (so that a
    :class:`~plyfit.errors.PlyfitError` comes back as the same error, not as dask's wrapper)."""
    try:
        return True, fn(*args)
    except Exception as exc:  # noqa: BLE001 - re-raised in the parent
        return False, _portable(exc)


class DaskPool:
    """The pool interface on an existing dask.distributed scheduler (module docstring).

    The tasks of one :meth:`map` are submitted at once; the scheduler spreads them over its
    workers. ``pure=False``: every task runs (no result cache across calls).
    """

    def __init__(self, address: str, initializer: Callable | None = None, initargs: tuple = ()):
        self.address = address
        self.client = _dask_client(address)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        if initializer is not None:
            self._register(initializer, initargs)

    def _register(self, initializer, initargs) -> None:
        from distributed.diagnostics.plugin import WorkerPlugin

        class _Init(WorkerPlugin):
            name = "plyfit-initializer"

            def setup(self, worker):
                initializer(*initargs)

        register = getattr(self.client, "register_plugin", None) or self.client.register_worker_plugin
        register(_Init())

    def map(self, fn: Callable, argsets: Sequence[tuple], on_done: Callable | None = None) -> list:
        return _map_by_run(self, fn, argsets, on_done)

    def run(self, tasks: Sequence[Task], then: Then | None = None) -> dict:
        """The tasks, submitted at once, and those that ``then`` makes, submitted as they
        arise (module docstring); earlier tasks get a higher dask priority."""
        from distributed import as_completed

        keys = _Keys()
        futs: dict = {}                                  # future key -> task
        order = [0]

        def submit(task: Task):
            order[0] += 1
            f = self.client.submit(_dask_call, task.fn, task.args, pure=False, priority=-order[0])
            futs[f.key] = (f, task)
            return f

        results: dict = {}
        try:
            with self.client.as_current():
                pending = as_completed([submit(t) for t in keys.add(tasks)])
                for f in pending:
                    task = futs[f.key][1]
                    ok, value = f.result()
                    if not ok:
                        raise value
                    results[task.key] = value
                    if then is not None:
                        for t in keys.add(then(task.key, value)):
                            pending.add(submit(t))
            return results
        except BaseException:
            for f, _ in futs.values():
                f.cancel()
            raise

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    terminate = close

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
