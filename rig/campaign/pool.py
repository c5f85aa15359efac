"""The local backend: worker processes on this machine, each running attempts of the streams it is handed.

:class:`LocalPool` shares the streams out (:func:`pick_stream`, :func:`active_streams`), one attempt at a time;
the worker processes (:func:`_local_worker`) write the episode files into their campaign directories and send
the records back, each over its own pipe (no lock shared between workers: one that is stopped or killed while it
sends cannot hold up the others). Stopping: a worker removes its temporary file as it stops, and dies with its
parent even after a kill -9; no worker outlives the pool.

- **Watchdog.** A worker that has run one attempt for longer than :func:`stall_limit_s` (max(60 s, 20 x the
  slowest attempt of the run so far, as the parent measures it: from handing the attempt out to its record),
  for instance a process stopped with SIGSTOP, is reported in one ``warning:`` line, killed, and replaced by a
  fresh worker; the attempt's temporary file is removed and the stream waits for a worker like any other. An
  attempt depends only on its stream's job, the attempt and the success ratio before it, so the records are
  those of an undisturbed run. ``RIG_WORKER_STALL_S`` (seconds) replaces the limit.
- **Failures.** An exception that escapes an attempt in a worker (a bug: the episode runner turns only an
  :class:`rig.errors.AttemptError` into an invalid episode) stops the run: its traceback goes to
  ``DIR/logs/error-<UTC time>.log`` in the stream's campaign directory, and the run fails with one line naming
  the object, the attempt and that file (:class:`WorkerFailed`). A worker that dies without a word (kill -9, the
  out-of-memory killer) is reported the same way, what is known of it in the log. The journal keeps every
  finished episode; ``--resume`` continues.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from rig.atomic import is_temporary
from rig.campaign import protocol
from rig.campaign.journal import mcap_path
from rig.campaign.stream import ObjectJob, StreamRunner, WorkerFailed, write_error_log
from rig.errors import InputError, Interrupted, say
from rig.io.live import LiveOptions
from rig.workers import WORKER_ENV, worker_start_method

__all__ = ["MAX_ACTIVE_STREAMS", "RUNNER_MB", "STALL_ENV", "LocalPool", "WorkerFailed", "active_streams",
           "pick_stream", "stall_limit_s"]

#: The most streams a local worker takes turns between; each keeps its runner in the worker (model, planning
#: model, camera and GL context: about 70 MB once it has run an episode), within half the memory available.
MAX_ACTIVE_STREAMS = 10
RUNNER_MB = 75
#: The watchdog's limit (module docstring): at least this long, s, and this many times the slowest attempt.
STALL_MIN_S = 60.0
STALL_FACTOR = 20.0
#: The environment variable that replaces the watchdog's limit (seconds > 0).
STALL_ENV = "RIG_WORKER_STALL_S"


def stall_limit_s(slowest_s: float, override: float | None = None) -> float:
    """How long a worker may run one attempt before the watchdog ends it, s: ``override`` if given, else
    max(:data:`STALL_MIN_S`, :data:`STALL_FACTOR` x ``slowest_s``, the slowest attempt of the run so far)."""
    if override is not None:
        return override
    return max(STALL_MIN_S, STALL_FACTOR * slowest_s)


def _stall_override() -> float | None:
    """``RIG_WORKER_STALL_S`` as seconds (None when unset); InputError when it is not a number > 0."""
    text = os.environ.get(STALL_ENV)
    if text is None or not text.strip():
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise InputError(f"{STALL_ENV}={text}: expected a number of seconds > 0")
    return value


def _available_mb() -> float | None:
    """The memory available to new processes (``MemAvailable``, Linux), MB; None where it cannot be read."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def active_streams(n_streams: int, workers: int, available_mb: float | None) -> int:
    """How many streams each local worker takes turns between: its even share, at most
    ``MAX_ACTIVE_STREAMS``, and no more runners (one spare) than half of ``available_mb`` holds."""
    share = min(MAX_ACTIVE_STREAMS, -(-n_streams // max(workers, 1)))
    if available_mb is not None:
        share = min(share, int(0.5 * available_mb / (workers * RUNNER_MB)) - 1)
    return max(1, share)


@dataclass
class _Stream:
    """The parent's state of one stream in a local pool."""

    sid: int
    key: int
    out: Path
    job: ObjectJob
    next_attempt: int
    history: list
    owner: int | None = None     # the worker that ran its last attempt
    busy: bool = False           # an attempt is running
    last_run: int = -1           # when its last attempt was handed out (a counter)

    @property
    def name(self) -> str:
        return f"{self.job.object_name} attempt {self.next_attempt}"

    @property
    def remaining(self) -> int:
        return self.job.attempts - self.next_attempt


def pick_stream(worker: int, streams: list, active: int, steal: bool):
    """The stream ``worker`` runs next in a local pool, of those waiting (not running, attempts left): a new
    one while it has fewer than ``active`` unfinished streams, else its own with the most attempts left (the
    longest waiting on a tie), else a new one; with ``steal`` (and ``active`` > 1), else another worker's with
    the most attempts left. None: nothing for it now. ``streams``: objects with ``owner`` (the worker that ran
    the last attempt, None before the first), ``busy``, ``remaining`` and ``last_run``."""
    ready = [s for s in streams if not s.busy and s.remaining > 0]
    new = [s for s in ready if s.owner is None]
    own = sum(1 for s in streams if s.owner == worker and s.remaining > 0)
    if new and own < active:
        return new[0]
    mine = [s for s in ready if s.owner == worker]
    if mine:
        return max(mine, key=lambda s: (s.remaining, -s.last_run))
    if new:
        return new[0]
    if steal and active > 1 and ready:
        return max(ready, key=lambda s: (s.remaining, -s.last_run))
    return None


@dataclass
class _Worker:
    """The parent's state of one local worker process."""

    index: int                   # its place in the pool (the live view's port + index)
    proc: mp.Process
    conn: Connection             # the parent's end of its pipe
    stream: int | None = None    # the stream whose attempt it runs (None: idle)
    since: float = 0.0           # when that attempt was handed out (time.monotonic, s)
    done: bool = False           # it said it is done


@contextlib.contextmanager
def _worker_env():
    """:data:`rig.workers.WORKER_ENV` in the environment while workers start (a user's own setting wins)."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)   # inherited by the workers (forked ones limit their inherited pools)
    try:
        yield
    finally:
        for k, before in saved.items():
            if before is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = before


class LocalPool:
    """Local worker processes, started before the campaign is checked so that their start-up overlaps it:
    forked from this process where that is safe, else spawned (:func:`rig.workers.worker_start_method`).

    :meth:`run` hands them the streams one attempt at a time. Each stream stays sequential (the 80% rule
    needs every earlier outcome); the streams are shared out evenly and a worker takes turns between its own
    (at most ``MAX_ACTIVE_STREAMS``, within the memory: :func:`active_streams`), so that they all advance
    together; a worker whose streams are done takes over a waiting one of a busy worker. So no worker idles
    while a stream is waiting, and the workers end together, however the objects' episode costs differ.
    Where a stream's attempt runs does not change it (:class:`StreamRunner`), so a stalled worker's stream can
    move (the watchdog, module docstring). With the live view each worker runs one stream at a time to its end
    (a viewer follows one object). A context manager: leaving it stops every worker still running (a refused
    campaign, Ctrl-C); none outlives it."""

    def __init__(self, workers: int, live: LiveOptions | None = None):
        # (the episode runner and its heavy imports came with rig.campaign.stream: a forked worker inherits them)
        self.stall_override = _stall_override()
        self.start_method = worker_start_method()
        # (typed Any: the stubs give get_context(str) the BaseContext, which lacks Process)
        self._ctx: Any = mp.get_context(self.start_method)
        self.live = live is not None
        self._live_options = live
        self.workers: list[_Worker] = []
        try:
            for k in range(workers):
                self.workers.append(self._start(k))
        except BaseException:
            _end_workers(self.procs)
            raise

    @property
    def procs(self) -> list:
        return [w.proc for w in self.workers]

    def _start(self, k: int) -> _Worker:
        """A new worker process in place ``k``."""
        parent_end, child_end = self._ctx.Pipe()
        live = None if self._live_options is None else self._live_options.for_worker(k)
        proc = self._ctx.Process(target=_local_worker, daemon=True, name=f"campaign-worker-{k}",
                                 args=(child_end, os.getpid(), live, MAX_ACTIVE_STREAMS + 1))
        with _worker_env():
            proc.start()
        child_end.close()
        return _Worker(index=k, proc=proc, conn=parent_end)

    def replace(self, w: _Worker) -> None:
        """Kill worker ``w`` (a stopped process too) and start a fresh one in its place."""
        with contextlib.suppress(OSError):
            w.proc.kill()
        w.proc.join(timeout=10)
        w.conn.close()
        self.workers[w.index] = self._start(w.index)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc) -> None:
        _end_workers(self.procs)
        for w in self.workers:
            w.conn.close()

    def run(self, streams: list[tuple[int, Path, ObjectJob]], journal_record) -> None:
        """Run ``streams`` ((campaign key, campaign directory, job), started in the order given);
        ``journal_record(key, record)`` for each finished episode. The first failure stops the pool."""
        run = _PoolRun(self, streams, journal_record)
        try:
            run.go()
        finally:
            _end_workers(self.procs)
        if run.error is not None:
            raise run.error


class _PoolRun:
    """One :meth:`LocalPool.run`: hand out attempts, take the workers' reports, watch for stalled and dead
    workers, then let the workers go."""

    def __init__(self, pool: LocalPool, streams, journal_record):
        self.pool = pool
        self.state = [_Stream(sid=i, key=key, out=Path(out), job=job, next_attempt=job.start_attempt,
                              history=job.earlier_outcomes())
                      for i, (key, out, job) in enumerate(streams)]
        self.journal_record = journal_record
        self.active = 1 if pool.live else active_streams(len(self.state), len(pool.workers), _available_mb())
        self.clock = 0
        self.slowest_s = 0.0
        self.error: BaseException | None = None

    def go(self) -> None:
        self.dispatch()
        while self.error is None and any(s.remaining > 0 for s in self.state):
            self.take_reports(timeout_s=1.0)
            if self.error is None:
                self.watch()
            self.dispatch()
        if self.error is None:
            self.release_workers()

    def dispatch(self) -> None:
        """Every idle worker first takes its own or a new stream; only then may one take over a stream another
        worker is busy beside (a stream whose own worker is idle stays with it)."""
        for steal in (False, True):
            for w in self.pool.workers:
                if w.stream is not None or w.done or self.error is not None:
                    continue
                s = pick_stream(w.index, self.state, self.active, steal)
                if s is None:
                    continue
                s.busy, s.owner, s.last_run = True, w.index, self.clock
                self.clock += 1
                w.stream, w.since = s.sid, time.monotonic()
                with contextlib.suppress(OSError):    # a worker just gone: its end is seen with the next reports
                    w.conn.send((s.sid, s.key, str(s.out), s.job, s.next_attempt,
                                 protocol.success_ratio(s.history)))

    def take_reports(self, timeout_s: float) -> None:
        """Handle what the workers sent, waiting up to ``timeout_s`` for the first report or a worker's end."""
        workers = list(self.pool.workers)
        ready = set(wait([h for w in workers for h in (w.conn, w.proc.sentinel)], timeout=timeout_s))
        for w in workers:
            if w.conn in ready:                                   # a report
                self._drain(w)
            if w.proc.sentinel in ready and not w.done:           # the process ended without saying it is done
                self._died(w)
            if self.error is not None:
                return

    def _drain(self, w: _Worker) -> None:
        with contextlib.suppress(EOFError, OSError):
            while w.conn.poll():
                self.handle(w, *w.conn.recv())

    def handle(self, w: _Worker, kind: str, payload) -> None:
        if kind == "record":
            sid, key, record = payload
            s = self.state[sid]
            s.busy = False
            s.next_attempt += 1
            s.history.append(record)
            self.slowest_s = max(self.slowest_s, time.monotonic() - w.since)
            w.stream = None
            self.journal_record(key, record)
        elif kind == "oserror":
            self.error = OSError(*payload)
        elif kind == "stopped":
            self.error = RuntimeError(f"a campaign worker was stopped ({payload})")
        elif kind == "error":
            self.error = self._failure(w, payload)
        elif kind == "done":
            w.done = True

    def _failure(self, w: _Worker, details: str) -> WorkerFailed:
        """An exception escaped an attempt in worker ``w``: its traceback (``details``) in the log."""
        s = self.state[w.stream] if w.stream is not None else None
        where = f" on {s.name}" if s is not None else ""
        what = details.strip().splitlines()[-1] if details.strip() else "an exception"
        out = s.out if s is not None else self.state[0].out
        log = write_error_log(out, f"campaign worker {w.index} (pid {w.proc.pid}) failed{where}\n\n{details}\n")
        return WorkerFailed(f"campaign worker {w.index} failed{where}: {what}; traceback in {log}", log)

    def _died(self, w: _Worker) -> None:
        """Worker ``w`` ended without saying so (killed): take what it sent, then fail the run."""
        self._drain(w)
        if self.error is not None or w.done:
            return
        w.proc.join(timeout=5)          # its sentinel is ready: the exit code comes with the join
        code = w.proc.exitcode
        how = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0
               else f"exit code {code}")
        s = self.state[w.stream] if w.stream is not None else None
        where = f" while running {s.name}" if s is not None else ""
        out = s.out if s is not None else self.state[0].out
        log = write_error_log(out, f"campaign worker {w.index} (pid {w.proc.pid}) died without a word "
                                   f"({how}){where}.\nThe journal keeps every finished episode; the attempt it "
                                   f"was running is run again on --resume.\n")
        self.error = WorkerFailed(f"campaign worker {w.index} (pid {w.proc.pid}) died ({how}){where}; "
                                  f"details in {log}", log)

    def watch(self) -> None:
        """The watchdog: a worker whose attempt has run past the limit is killed and replaced, and its stream
        waits for the next free worker."""
        limit = stall_limit_s(self.slowest_s, self.pool.stall_override)
        now = time.monotonic()
        for w in list(self.pool.workers):
            if w.stream is None or now - w.since <= limit:
                continue
            s = self.state[w.stream]
            say(f"warning: campaign worker {w.index} (pid {w.proc.pid}) made no progress on {s.name} for "
                f"{now - w.since:.0f} s (limit {limit:.0f} s): killed, its stream goes to a fresh worker")
            self.pool.replace(w)
            _remove_temporaries(s.out, s.job.object_name, s.next_attempt)
            s.busy, s.owner = False, None

    def release_workers(self, grace_s: float = 5.0) -> None:
        """Every stream is done: the workers exit on their own (within ``grace_s``; the rest are ended)."""
        for w in self.pool.workers:
            with contextlib.suppress(OSError):
                w.conn.send(None)
        deadline = time.monotonic() + grace_s
        while not all(w.done or not w.proc.is_alive() for w in self.pool.workers) and time.monotonic() < deadline:
            conns = [w.conn for w in self.pool.workers if not w.done and w.proc.is_alive()]
            for ready in wait(conns, timeout=max(0.01, deadline - time.monotonic())):
                w = next(w for w in self.pool.workers if w.conn is ready)
                with contextlib.suppress(EOFError, OSError):
                    while w.conn.poll():
                        if w.conn.recv()[0] == "done":
                            w.done = True


def _remove_temporaries(campaign_dir: Path, object_name: str, attempt: int) -> None:
    """The temporary files a killed worker left of its attempt's episode file."""
    final = mcap_path(campaign_dir, object_name, attempt)
    if final.parent.is_dir():
        for f in final.parent.iterdir():
            if is_temporary(f.name) and f.name.startswith(f".{final.name}."):
                with contextlib.suppress(OSError):
                    f.unlink()


def _end_workers(procs: list, grace_s: float = 3.0) -> None:
    """Stop the workers still running (SIGTERM: each removes its temporary file and exits), then kill what is
    left after ``grace_s``; no worker outlives the run."""
    for p in procs:
        if p.pid is not None and p.is_alive():
            with contextlib.suppress(OSError):
                p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        if p.pid is not None:
            p.join(timeout=max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.pid is not None and p.is_alive():
            with contextlib.suppress(OSError):
                p.kill()
            p.join(timeout=1.0)


PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int) -> None:
    """In a worker: receive SIGTERM when the parent dies (Linux), and stop at once if it already has."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        raise Interrupted(signal.SIGTERM)


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def _report(conn: Connection, item) -> None:
    """Send ``item`` to the parent with the stop signals held back until it is sent: a Ctrl-C handled inside
    ``send`` would cut the message in two. A parent already gone is no error (it is the parent's SIGTERM that
    stops this worker then)."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        conn.send(item)
    except OSError:
        pass
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _local_worker(conn: Connection, parent_pid: int, live: LiveOptions | None = None, cached: int = 1) -> None:
    """A local worker process: runs attempts ((stream id, campaign key, campaign directory, job, attempt,
    success ratio)) until it takes None, and writes their episode files into their campaign directories;
    records go back to the parent over ``conn``, as does an exception that escapes an attempt (its traceback).
    It keeps the runners of the ``cached`` streams it ran last."""
    def stop(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Interrupted(signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGHUP, stop)
    signal.signal(signal.SIGINT, signal.default_int_handler)   # Ctrl-C raises here even if the parent ignored it
    runners: dict[int, StreamRunner] = {}     # by stream id, least recently used first
    try:
        _die_with_parent(parent_pid)
        threadpool_limits(limits=1)   # forked: the parent's BLAS and OpenMP pools came with it (see WORKER_ENV)
        _serve(conn, runners, live, cached)
    except KeyboardInterrupt as e:   # stopped by the parent (or Ctrl-C): the episode's temporary file is gone
        _report(conn, ("stopped", getattr(e, "signal_name", "SIGINT")))
        os._exit(1)                  # at once: nothing of this process is left to save
    except OSError as e:             # a full disk, a permission: the parent reports it as an OSError
        _report(conn, ("oserror", (e.errno, e.strerror, e.filename)))
    except BaseException as e:       # a bug: the parent stops the run, the traceback goes to its log
        _report(conn, ("error", f"{''.join(traceback.format_exception(e))}"))
    finally:
        _report(conn, ("done", os.getpid()))
        # nothing left to clean up: the parent's SIGTERM may end this process at once, even in its atexit
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for stream in runners.values():
            with contextlib.suppress(Exception):
                stream.close()


def _serve(conn: Connection, runners: dict[int, StreamRunner], live: LiveOptions | None, cached: int) -> None:
    """The worker's loop: each task from the parent run, its record sent back, until None (or the pipe's end)."""
    while True:
        try:
            task = conn.recv()
        except EOFError:             # the parent is gone
            return
        if task is None:             # nothing left
            return
        sid, key, out_dir, job, attempt, ratio = task
        stream = runners.pop(sid, None) or StreamRunner(job, live)
        runners[sid] = stream
        while len(runners) > cached:
            runners.pop(next(iter(runners))).close()
        record, _ = stream.attempt(attempt, ratio, Path(out_dir))
        _report(conn, ("record", (sid, key, record)))
