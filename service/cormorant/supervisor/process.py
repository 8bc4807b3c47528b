"""A small process supervisor: start each node as its own OS process, prefix its log lines with
its name, restart it with backoff when it dies, stop them all in order on request.

Why not a library: supervisord and circus are daemons with their own configuration files and
control sockets; honcho and its kin prefix and start but do not restart. What a station needs is
a hundred lines with these properties, tested (``tests/supervisor/test_supervisor.py``):

- **no orphans**: a child runs in a session of its own (so a terminal's Ctrl-C reaches only the
  supervisor, which then stops the nodes in order) and is told to die with the supervisor
  (``PR_SET_PDEATHSIG``, set by the child itself at start: :func:`die_with_parent`), so a
  supervisor killed with SIGKILL leaves nothing running;
- **restart with backoff**: ``backoff_s`` doubling to ``backoff_max_s``; a process that ran for
  ``stable_s`` starts again from ``backoff_s``;
- **priorities**: each process may run at a niceness (``nice`` wraps the command, so ``ps`` still
  shows the node's own command line after ``exec``). Where the kernel groups processes by session
  for scheduling (autogroups, ``/proc/sys/kernel/sched_autogroup_enabled``), it shares the CPU
  between sessions first and a niceness ranks a process only within its own session; since each
  node is a session of its own, the supervisor also gives the node's session that niceness
  (:func:`set_autogroup_nice`) once the node is ready, else a CPU-bound process of another login
  would get as much of the CPU as any node, whatever their nice levels;
- **order**: processes start in the order given, each once the processes it comes ``after`` (by
  default the previous one) printed that they are ready (``ready_line``), so that independent
  ones start together; they stop in reverse order, SIGTERM first and SIGKILL after
  ``stop_timeout_s``.

Every state change is reported to ``on_change(ProcessView)`` (the station publishes it on the bus
and in its event log); every output line to ``on_line(name, line)``.
"""

from __future__ import annotations

import ctypes
import logging
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

log = logging.getLogger("cormorant.supervisor")

#: set in a supervised child's environment: the pid it must die with
PARENT_ENV = "CORMORANT_SUPERVISOR_PID"
_PR_SET_PDEATHSIG = 1

State = Literal["starting", "running", "backoff", "stopping", "stopped", "failed"]


def die_with_parent() -> None:
    """In a supervised child: ask the kernel for SIGTERM when the supervisor dies.

    Called early by ``cormorant node``. If the supervisor is already gone (it died between the
    fork and this call) the child exits at once. Linux only; elsewhere it does nothing."""
    want = os.environ.get(PARENT_ENV)
    if not want:
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != int(want):
        os._exit(0)


def set_autogroup_nice(pid: int, nice: int) -> None:
    """Give the scheduling autogroup (the session) of process ``pid`` the niceness ``nice``.

    ``/proc/<pid>/autogroup`` takes a nice value for the whole group. Raises ``OSError`` where
    the file is absent (a kernel without autogroups) or may not be written (a lower niceness
    than the group has, without the privilege for it)."""
    with open(f"/proc/{pid}/autogroup", "w") as f:
        f.write(f"{nice}\n")


def autogroup_nice(pid: int) -> int | None:
    """The niceness of process ``pid``'s autogroup (``/autogroup-17 nice 5``), or None where
    the kernel has no autogroups."""
    try:
        with open(f"/proc/{pid}/autogroup") as f:
            return int(f.read().split()[-1])
    except (OSError, ValueError, IndexError):
        return None


@dataclass(frozen=True)
class ProcessSpec:
    """One supervised process: its name, its command line and how to treat it."""

    name: str
    argv: Sequence[str]
    nice: int = 0
    env: Mapping[str, str] = field(default_factory=dict)
    #: a line (substring) the process prints once ready; the next process waits for it
    ready_line: str | None = None
    ready_timeout_s: float = 60.0
    restart: bool = True
    #: the processes that must be ready before this one starts; ``None``: the one before it in
    #: the order. Processes that need nothing of each other start together, which saves a
    #: station's start most of the time of its slowest imports on a busy machine.
    after: tuple[str, ...] | None = None


@dataclass
class ProcessView:
    """What the supervisor knows of one process (a copy, safe to keep)."""

    name: str
    state: State
    pid: int | None
    restarts: int
    since: float  # wall time of the last state change
    last_exit: str | None
    nice: int
    command: str
    next_start_in_s: float | None = None


def describe_exit(code: int) -> str:
    """``exit 3`` or ``signal 9 (SIGKILL)`` from a Popen return code."""
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "?"
        return f"signal {-code} ({name})"
    return f"exit {code}"


class _Child:
    def __init__(self, spec: ProcessSpec) -> None:
        self.spec = spec
        self.proc: subprocess.Popen[bytes] | None = None
        self.state: State = "stopped"
        self.since = time.time()
        self.started_mono = 0.0
        self.restarts = 0
        self.last_exit: str | None = None
        self.backoff: float | None = None
        self.restart_at: float | None = None
        self.ready = threading.Event()
        self.reader: threading.Thread | None = None


class Supervisor:
    """Runs :class:`ProcessSpec` s (see the module docstring). Not reusable once stopped."""

    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        on_line: Callable[[str, str], None] | None = None,
        on_change: Callable[[ProcessView], None] | None = None,
        backoff_s: float = 0.5,
        backoff_max_s: float = 10.0,
        stable_s: float = 30.0,
        stop_timeout_s: float = 10.0,
        env: Mapping[str, str] | None = None,
    ) -> None:
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"process names must be unique: {names}")
        for i, spec in enumerate(specs):
            late = [d for d in spec.after or () if d not in names[:i]]
            if late:
                raise ValueError(f"{spec.name} comes after {late}, which do not start before it")
        self._children = {s.name: _Child(s) for s in specs}
        self._order = names
        self.on_line = on_line or (lambda name, line: print(f"{name} | {line}", flush=True))
        self.on_change = on_change
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.stable_s = stable_s
        self.stop_timeout_s = stop_timeout_s
        self._env = dict(os.environ if env is None else env)
        self._lock = threading.RLock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._nice = shutil.which("nice")
        self._autogroup_failed = False  # logged once

    # -- views ------------------------------------------------------------------------------------
    def view(self, name: str) -> ProcessView:
        with self._lock:
            c = self._children[name]
            now = time.monotonic()
            return ProcessView(
                name=name,
                state=c.state,
                pid=c.proc.pid if c.proc is not None and c.state != "backoff" else None,
                restarts=c.restarts,
                since=c.since,
                last_exit=c.last_exit,
                nice=c.spec.nice,
                command=" ".join(c.spec.argv),
                next_start_in_s=None if c.restart_at is None else max(0.0, c.restart_at - now),
            )

    def views(self) -> list[ProcessView]:
        return [self.view(n) for n in self._order]

    def pid(self, name: str) -> int | None:
        return self.view(name).pid

    # -- lifetime ---------------------------------------------------------------------------------
    def start(self, wait_ready: bool = True) -> None:
        """Start every process in order (waiting for each ``ready_line`` when ``wait_ready``),
        then watch them from a thread of the supervisor's own.

        The processes are spawned by that one long-lived thread: the kernel's parent-death
        signal follows the thread that forked, not the process."""
        if self._thread is not None:
            raise RuntimeError("a supervisor starts once")
        started = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            try:
                previous: tuple[str, ...] = ()
                for name in self._order:
                    c = self._children[name]
                    deps = c.spec.after if c.spec.after is not None else previous
                    if wait_ready:
                        for d in deps:
                            if self._children[d].spec.ready_line is not None:
                                self._await_ready(self._children[d])
                    if self._stopping.is_set():
                        break
                    self._spawn(c)
                    previous = (name,)
                if wait_ready:  # start() returns once every process is ready
                    for name in self._order:
                        c = self._children[name]
                        if c.spec.ready_line is not None and c.proc is not None:
                            self._await_ready(c)
            except BaseException as exc:  # pragma: no cover - reported to start()'s caller
                failure.append(exc)
            finally:
                started.set()
            self._watch()
            self._stop_all()  # here, not in stop()'s thread: see below

        self._thread = threading.Thread(target=run, name="supervisor", daemon=True)
        self._thread.start()
        started.wait()
        if failure:
            self.stop()
            raise failure[0]

    def _await_ready(self, c: _Child) -> None:
        end = time.monotonic() + c.spec.ready_timeout_s
        while not c.ready.wait(0.1):
            if self._stopping.is_set():
                return
            self._reap(c)  # it may have died before it was ready: restart it meanwhile
            if c.restart_at is not None and time.monotonic() >= c.restart_at:
                self._spawn(c)
            if time.monotonic() > end:
                log.warning(
                    "%s not ready after %.0f s: going on", c.spec.name, c.spec.ready_timeout_s
                )
                return

    def _spawn(self, c: _Child) -> None:
        spec = c.spec
        argv = list(spec.argv)
        if spec.nice and self._nice:
            argv = [self._nice, "-n", str(spec.nice), *argv]
        env = {**self._env, **spec.env, PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"}
        c.ready.clear()
        try:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        except OSError as exc:
            with self._lock:
                c.last_exit = f"cannot start: {exc.strerror or exc}"
                self._set(c, "failed")
            self.on_line(spec.name, c.last_exit)
            self._schedule_restart(c)
            return
        if spec.ready_line is None:  # else once it is ready (see _set_autogroup)
            self._set_autogroup(spec, proc.pid)
        with self._lock:
            c.proc = proc
            c.started_mono = time.monotonic()
            c.restart_at = None
            self._set(c, "starting" if spec.ready_line else "running")
        c.reader = threading.Thread(
            target=self._read, args=(c, proc), name=f"log-{spec.name}", daemon=True
        )
        c.reader.start()

    def _set_autogroup(self, spec: ProcessSpec, pid: int) -> None:
        """The node's session gets the node's niceness (see the module docstring): the
        supervisor's own plus the spec's, as ``nice -n`` gives the process. Only where the
        kernel has autogroups; a failure is logged once and the node runs on regardless.

        A process with a ``ready_line`` gets it once ready: its start (imports, compiled
        kernels loaded from the cache) is a burst, not the steady load the level ranks, and a
        restarted node must be back within seconds. With its session at nice 5 from the fork, a
        killed gear node on a machine at load average 45 was not running again after 30 s,
        where it was with its session at the default level."""
        if not os.path.exists(f"/proc/{pid}/autogroup"):
            return
        level = max(-20, min(19, os.getpriority(os.PRIO_PROCESS, 0) + spec.nice))
        try:
            set_autogroup_nice(pid, level)
        except (ProcessLookupError, FileNotFoundError):
            pass  # it has ended already: the watcher reports it
        except OSError as exc:
            if not self._autogroup_failed:
                self._autogroup_failed = True
                log.warning(
                    "cannot set the scheduling autogroup's niceness of %s to %d (%s): on a busy "
                    "computer the nodes' nice levels may not hold",
                    spec.name,
                    level,
                    exc.strerror or exc,
                )

    def _read(self, c: _Child, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        for raw in iter(proc.stdout.readline, b""):
            line = raw.decode(errors="replace").rstrip("\n")
            if c.spec.ready_line is not None and not c.ready.is_set() and c.spec.ready_line in line:
                self._set_autogroup(c.spec, proc.pid)
                with self._lock:
                    if c.proc is proc and c.state == "starting":
                        self._set(c, "running")
                c.ready.set()
            self.on_line(c.spec.name, line)
        proc.stdout.close()

    def _set(self, c: _Child, state: State) -> None:
        c.state = state
        c.since = time.time()
        if self.on_change is not None:
            try:
                self.on_change(self.view(c.spec.name))
            except Exception:
                log.exception("supervisor on_change failed")

    def _reap(self, c: _Child) -> None:
        """A child that has exited: note how, and plan its restart (unless stopping)."""
        with self._lock:
            proc = c.proc
            if proc is None or c.state in ("backoff", "stopped", "failed"):
                return
            code = proc.poll()
            if code is None:
                return
            c.last_exit = describe_exit(code)
            ran = time.monotonic() - c.started_mono
            if self._stopping.is_set():
                self._set(c, "stopped")
                return
        if c.reader is not None:
            c.reader.join(timeout=1.0)  # its last lines first, then the news of its end
        self.on_line(
            c.spec.name, f"[supervisor] {c.spec.name} ended: {c.last_exit} after {ran:.1f} s"
        )
        with self._lock:
            if ran >= self.stable_s:
                c.backoff = None
            self._schedule_restart(c)

    def _schedule_restart(self, c: _Child) -> None:
        with self._lock:
            if not c.spec.restart or self._stopping.is_set():
                self._set(c, "failed")
                return
            c.backoff = (
                self.backoff_s if c.backoff is None else min(2 * c.backoff, self.backoff_max_s)
            )
            c.restart_at = time.monotonic() + c.backoff
            self._set(c, "backoff")

    def _watch(self) -> None:
        while not self._stopping.wait(0.05):
            for c in self._children.values():
                self._reap(c)
                with self._lock:
                    due = (
                        c.state == "backoff"
                        and c.restart_at is not None
                        and time.monotonic() >= c.restart_at
                    )
                    if due:
                        c.restarts += 1
                if due:
                    self.on_line(
                        c.spec.name,
                        f"[supervisor] restarting {c.spec.name} (restart {c.restarts}, "
                        f"after {c.backoff:.1f} s)",
                    )
                    self._spawn(c)

    def stop(self) -> None:
        """Stop every process, in reverse order: SIGTERM, then SIGKILL after the timeout.

        The supervisor's own thread does the stopping: the children's parent-death signal
        fires when the thread that forked them ends, so that thread must outlive them all."""
        self._stopping.set()
        thread = self._thread
        if thread is None:
            self._stop_all()
        elif thread is not threading.current_thread():
            thread.join(timeout=self.stop_timeout_s * (len(self._order) + 1) + 5.0)

    def _stop_all(self) -> None:
        for name in reversed(self._order):
            self._stop_one(self._children[name])

    def _stop_one(self, c: _Child) -> None:
        with self._lock:
            proc = c.proc
            c.restart_at = None
            if proc is None or proc.poll() is not None:
                if c.state != "stopped":
                    if proc is not None:
                        c.last_exit = describe_exit(proc.returncode)
                    self._set(c, "stopped")
                return
            self._set(c, "stopping")
        try:
            proc.terminate()
            code = proc.wait(timeout=self.stop_timeout_s)
        except subprocess.TimeoutExpired:
            self.on_line(c.spec.name, f"[supervisor] {c.spec.name} did not stop: SIGKILL")
            proc.kill()
            code = proc.wait()
        if c.reader is not None:
            c.reader.join(timeout=2.0)
        with self._lock:
            c.last_exit = describe_exit(code)
            self._set(c, "stopped")

    def signal(self, name: str, sig: int) -> None:
        """Send ``sig`` to one running process (tests and fault drills)."""
        with self._lock:
            proc = self._children[name].proc
        if proc is not None and proc.poll() is None:
            os.kill(proc.pid, sig)

    def wait_running(self, name: str, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.view(name).state == "running":
                return True
            time.sleep(0.05)
        return False
