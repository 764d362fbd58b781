"""plyfit.parallel: results in task order whatever the worker count, failures re-raised, and no
process left behind -- after an error, a dead worker, Ctrl-C or SIGTERM (issue 13 item 7)."""
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from plyfit.errors import ComputationError, UsageError
from plyfit.parallel import ProcessPool, SerialPool, open_pool

ROOT = Path(__file__).resolve().parent.parent

_STATE = {}


def _init(tag):
    _STATE["tag"] = tag


def _task(i, delay):
    time.sleep(delay)
    return (i, _STATE.get("tag"), os.getpid())


def _fail(i):
    if i == 2:
        raise ValueError(f"task {i} is bad")
    return i


def _die(i):
    if i == 1:
        os._exit(3)
    time.sleep(0.2)
    return i


def _processes_with(marker: str) -> list[int]:
    """PIDs of live processes whose environment carries ``marker`` (children inherit it)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / "environ").read_bytes()
            stat = (d / "stat").read_text()
        except OSError:
            continue
        if marker.encode() in env and ") Z " not in stat:
            out.append(int(d.name))
    return out


def _wait_gone(marker: str, timeout: float = 15.0) -> list[int]:
    t_end = time.monotonic() + timeout
    left = _processes_with(marker)
    while left and time.monotonic() < t_end:
        time.sleep(0.2)
        left = _processes_with(marker)
    return left


def test_results_come_in_task_order_with_any_worker_count():
    # later tasks finish first: the order must still be the tasks'
    args = [(i, 0.02 * (6 - i)) for i in range(6)]
    serial = open_pool(1, initializer=_init, initargs=("x",))
    assert isinstance(serial, SerialPool)
    want = [(i, "x") for i in range(6)]
    assert [r[:2] for r in serial.map(_task, args)] == want
    with open_pool(2, initializer=_init, initargs=("x",)) as pool:
        got = pool.map(_task, args)
        again = pool.map(_task, args[:3])
    assert [r[:2] for r in got] == want           # the initializer ran in every worker
    assert len({r[2] for r in got}) == 2 and os.getpid() not in {r[2] for r in got}
    assert [r[0] for r in again] == [0, 1, 2]


def _square(x):
    return x * x


def _follow_ups(pool):
    """Three tasks, each making two follow-ups from its result (as a campaign's condition fit
    makes its bootstrap jobs); returns the results and the order ``then`` saw the keys in."""
    from plyfit.parallel import Task
    seen = []

    def then(key, result):
        seen.append(key)
        if key[0] == "fit":
            return [Task(("boot", key[1], j), _square, (result + j,)) for j in range(2)]
        return None

    return pool.run([Task(("fit", i), _square, (i,)) for i in range(3)], then), seen


def test_run_queues_the_tasks_that_finished_tasks_make_and_finds_results_by_key():
    from plyfit.parallel import Task
    want = {("fit", i): i * i for i in range(3)}
    want.update({("boot", i, j): (i * i + j) ** 2 for i in range(3) for j in range(2)})
    with open_pool(1) as serial:
        got1, seen1 = _follow_ups(serial)
    with open_pool(2) as pool:
        got2, seen2 = _follow_ups(pool)
        with pytest.raises(ValueError, match="given twice"):
            pool.run([Task("k", _square, (1,)), Task("k", _square, (2,))])
    assert got1 == want and got2 == want
    # serially: first in, first out -- the follow-ups wait behind the tasks given first
    assert seen1 == [("fit", 0), ("fit", 1), ("fit", 2)] + [("boot", i, j) for i in range(3) for j in range(2)]
    assert sorted(seen2) == sorted(want)
    assert all(seen2.index(("fit", i)) < seen2.index(("boot", i, j)) for i in range(3) for j in range(2))


def test_a_failing_task_raises_its_own_error_and_stops_the_workers():
    pool = ProcessPool(2)
    pids = [p.pid for p in pool._procs]
    with pytest.raises(ValueError, match="task 2 is bad"):
        pool.map(_fail, [(i,) for i in range(5)])
    assert not [pid for pid in pids if Path(f"/proc/{pid}").exists()]   # terminated and reaped
    with pytest.raises(ComputationError):
        pool.map(_fail, [(0,)])                  # a terminated pool refuses work


def test_a_dead_worker_fails_the_call_instead_of_hanging():
    t0 = time.monotonic()
    with pytest.raises(ComputationError, match="died"):
        with open_pool(2) as pool:
            pool.map(_die, [(i,) for i in range(4)])
    assert time.monotonic() - t0 < 30


def _blas_env(_):
    return {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}


def test_workers_get_their_share_of_the_cores_as_blas_threads_unless_the_user_chose(monkeypatch):
    """Each worker of a pool gets max(1, cores // workers) BLAS threads (two workers with a
    thread per core each oversubscribe the cores); a count the user set is kept, and the
    parent's own environment is left as it was."""
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with ProcessPool(2) as pool:
        seen = pool.map(_blas_env, [(0,), (1,)])
    share = str(max(1, (os.cpu_count() or 1) // 2))
    assert seen == [{"OPENBLAS_NUM_THREADS": share, "OMP_NUM_THREADS": "3"}] * 2
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"


def test_bad_worker_counts_are_usage_errors():
    with pytest.raises(UsageError):
        open_pool(0)
    with pytest.raises(UsageError):
        open_pool(2, backend="carrier-pigeon")


@pytest.mark.parametrize("signum, codes", [(signal.SIGINT, (130,)), (signal.SIGTERM, (143,))])
def test_diagnose_with_two_workers_stops_cleanly_on_a_signal(tmp_path, signum, codes):
    """`plyfit diagnose --workers 2` sent SIGINT/SIGTERM while its pool runs: it exits with
    130 (SIGINT, `plyfit: interrupted`) or 143 (SIGTERM) within seconds, leaves no process
    behind and no output or staging folder."""
    marker = f"PLYFIT_TEST_{uuid.uuid4().hex}"
    env = dict(os.environ, PLYFIT_TEST_MARKER=marker)
    files = sorted(str(p) for p in (ROOT / "sample_data" / "c_peek").glob("*.csv"))
    out = tmp_path / "diag"
    proc = subprocess.Popen([sys.executable, "-m", "plyfit", "diagnose", str(ROOT / "configs" / "c_peek.yaml"),
                             *files, "--out", str(out), "--workers", "2", "--quiet"],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and len(_processes_with(marker)) < 4 and proc.poll() is None:
            time.sleep(0.1)                      # the parent, 2 workers, multiprocessing's resource tracker
        assert proc.poll() is None, proc.communicate()
        assert len(_processes_with(marker)) == 4
        time.sleep(1.0)                          # let the workers get going
        t0 = time.monotonic()
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
        stopped_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    left = _wait_gone(marker)
    for pid in left:                             # do not leave them to the next test either
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes left behind: {left}"
    assert stopped_s < 30
    assert b"Traceback" not in err, err.decode()
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())
    assert proc.returncode in codes, (proc.returncode, err.decode())
    if signum == signal.SIGINT:
        assert b"plyfit: interrupted" in err
