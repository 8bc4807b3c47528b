"""The supervisor: one OS process a node, log lines prefixed, restarts with backoff, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from cormorant.supervisor.process import (
    ProcessSpec,
    Supervisor,
    autogroup_nice,
    describe_exit,
)

from tests.conftest import wait_for

PY = sys.executable


def _script(tmp_path: Path, name: str, body: str) -> list[str]:
    p = tmp_path / f"{name}.py"
    p.write_text(textwrap.dedent(body))
    return [PY, str(p)]


# a child that prints, says it is ready, and lives until told to stop (dying with its parent)
LIVE = """
    import os, signal, sys, time
    from cormorant.supervisor.process import die_with_parent
    die_with_parent()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    print("hello from", os.getpid(), flush=True)
    print('{"ready": true}', flush=True)
    while True:
        time.sleep(0.1)
"""


class Lines:
    def __init__(self) -> None:
        self.got: list[tuple[str, str]] = []

    def __call__(self, name: str, line: str) -> None:
        self.got.append((name, line))

    def of(self, name: str) -> list[str]:
        return [line for n, line in self.got if n == name]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not reaped) is not alive
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_starts_in_order_prefixes_lines_and_stops_in_reverse(tmp_path: Path) -> None:
    lines = Lines()
    changes: list[tuple[str, str]] = []
    specs = [
        ProcessSpec("a", _script(tmp_path, "a", LIVE), ready_line='"ready"'),
        ProcessSpec("b", _script(tmp_path, "b", LIVE), ready_line='"ready"'),
    ]
    sup = Supervisor(specs, on_line=lines, on_change=lambda v: changes.append((v.name, v.state)))
    sup.start()
    try:
        assert [v.state for v in sup.views()] == ["running", "running"]
        # b was started only once a said it was ready
        assert changes.index(("a", "running")) < changes.index(("b", "starting"))
        assert wait_for(lambda: any("hello from" in line for line in lines.of("b")))
        pids = [sup.pid("a"), sup.pid("b")]
        assert all(p and _alive(p) for p in pids)
    finally:
        sup.stop()
    assert not any(_alive(p) for p in pids if p)
    stops = [n for n, s in changes if s == "stopping"]
    assert stops == ["b", "a"]
    assert [(v.state, v.last_exit) for v in sup.views()] == [("stopped", "exit 0")] * 2


SLOW_READY = """
import signal, sys, time
from cormorant.supervisor.process import die_with_parent
die_with_parent()
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
time.sleep(1.0)
print('{"ready": true}', flush=True)
while True:
    time.sleep(0.1)
"""


def test_processes_start_once_what_they_come_after_is_ready(tmp_path: Path) -> None:
    """``b`` and ``c`` need only ``a``: they start together, without waiting for each other;
    ``d`` comes after both, and start() returns when every process is ready."""
    changes: list[tuple[str, str]] = []
    spec = {n: _script(tmp_path, n, SLOW_READY) for n in "abcd"}
    specs = [
        ProcessSpec("a", spec["a"], ready_line='"ready"'),
        ProcessSpec("b", spec["b"], ready_line='"ready"', after=("a",)),
        ProcessSpec("c", spec["c"], ready_line='"ready"', after=("a",)),
        ProcessSpec("d", spec["d"], ready_line='"ready"', after=("b", "c")),
    ]
    sup = Supervisor(specs, on_line=Lines(), on_change=lambda v: changes.append((v.name, v.state)))
    sup.start()
    try:
        assert [v.state for v in sup.views()] == ["running"] * 4
        at = changes.index
        assert at(("a", "running")) < at(("b", "starting"))
        assert at(("c", "starting")) < at(("b", "running"))  # c did not wait for b
        assert max(at(("b", "running")), at(("c", "running"))) < at(("d", "starting"))
    finally:
        sup.stop()
    with pytest.raises(ValueError, match="do not start before it"):
        Supervisor([ProcessSpec("x", spec["a"], after=("y",)), ProcessSpec("y", spec["b"])])


def test_a_killed_process_is_restarted_with_growing_backoff(tmp_path: Path) -> None:
    lines = Lines()
    sup = Supervisor(
        [ProcessSpec("n", _script(tmp_path, "n", LIVE), ready_line='"ready"')],
        on_line=lines,
        backoff_s=0.2,
        backoff_max_s=0.8,
        stable_s=60.0,
    )
    sup.start()
    try:
        waits = []
        for k in range(1, 4):
            pid = sup.pid("n")
            assert pid is not None
            sup.signal("n", signal.SIGKILL)
            assert wait_for(lambda: sup.view("n").state == "backoff", 5)
            assert sup.view("n").last_exit == "signal 9 (SIGKILL)"
            t0 = time.monotonic()
            assert wait_for(
                lambda p=pid: sup.view("n").state == "running" and sup.pid("n") != p, 10
            )
            waits.append(time.monotonic() - t0)
            assert sup.view("n").restarts == k
        # 0.2, 0.4, 0.8 s: each wait at least its backoff
        assert waits[0] >= 0.15 and waits[1] >= 0.35 and waits[2] >= 0.75
        assert any("ended: signal 9" in line for line in lines.of("n"))
        assert any("restarting n (restart 3" in line for line in lines.of("n"))
    finally:
        sup.stop()


def test_a_process_that_ran_long_enough_restarts_from_the_first_backoff(tmp_path: Path) -> None:
    sup = Supervisor(
        [ProcessSpec("n", _script(tmp_path, "n", LIVE), ready_line='"ready"')],
        on_line=Lines(),
        backoff_s=0.2,
        backoff_max_s=5.0,
        stable_s=0.5,
    )
    sup.start()
    try:
        for _ in range(3):
            time.sleep(0.7)  # longer than stable_s
            pid = sup.pid("n")
            sup.signal("n", signal.SIGKILL)
            assert wait_for(lambda: sup.view("n").state == "backoff", 5)
            assert sup.view("n").next_start_in_s is not None
            assert sup.view("n").next_start_in_s <= 0.2 + 1e-6
            assert wait_for(lambda p=pid: sup.pid("n") not in (None, p), 5)
    finally:
        sup.stop()


def test_a_process_that_ignores_sigterm_is_killed(tmp_path: Path) -> None:
    stubborn = _script(
        tmp_path,
        "stubborn",
        """
        import signal, time
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print("up", flush=True)
        while True:
            time.sleep(0.1)
        """,
    )
    sup = Supervisor(
        [ProcessSpec("s", stubborn, ready_line="up")], on_line=Lines(), stop_timeout_s=0.5
    )
    sup.start()
    pid = sup.pid("s")
    sup.stop()
    assert pid is not None and not _alive(pid)
    assert sup.view("s").last_exit == "signal 9 (SIGKILL)"


def test_nice_levels_apply_and_ps_shows_the_command(tmp_path: Path) -> None:
    argv = _script(tmp_path, "nicer", LIVE)
    sup = Supervisor([ProcessSpec("n", argv, nice=7, ready_line='"ready"')], on_line=Lines())
    sup.start()
    try:
        pid = sup.pid("n")
        assert pid is not None
        assert os.getpriority(os.PRIO_PROCESS, pid) - os.getpriority(os.PRIO_PROCESS, 0) == 7
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        assert cmdline[1].decode() == argv[1]  # `nice` exec'd the node itself
    finally:
        sup.stop()


@pytest.mark.skipif(
    not os.path.exists("/proc/self/autogroup"), reason="this kernel has no scheduling autogroups"
)
def test_each_node_session_gets_the_node_nice_level(tmp_path: Path) -> None:
    """With autogroups the kernel shares the CPU between sessions first, and each node is a
    session of its own: the supervisor gives the node's session (its autogroup) the node's nice
    level, read back from the kernel, so a CPU-bound process of another session does not get as
    much of the CPU as any node whatever their nice levels; it does so once the node is ready,
    so that a (re)start is not slowed. A node at the default level keeps its group at the
    supervisor's own level."""
    own = os.getpriority(os.PRIO_PROCESS, 0)
    lines = Lines()
    says_group = LIVE.replace(
        "print('{\"ready\": true}', flush=True)",
        "print('group', open('/proc/self/autogroup').read().split()[-1], flush=True)\n"
        "    print('{\"ready\": true}', flush=True)",
    )
    assert "group" in says_group
    sup = Supervisor(
        [
            ProcessSpec(
                "nicer", _script(tmp_path, "nicer", says_group), nice=7, ready_line='"ready"'
            ),
            ProcessSpec("plain", _script(tmp_path, "plain", LIVE), ready_line='"ready"'),
        ],
        on_line=lines,
    )
    sup.start()
    try:
        nicer, plain = sup.pid("nicer"), sup.pid("plain")
        assert nicer is not None and plain is not None
        assert os.getsid(nicer) == nicer and os.getsid(plain) == plain  # sessions of their own
        assert autogroup_nice(nicer) == min(19, own + 7)
        assert autogroup_nice(plain) == own
        # while it started (imports: a burst, and a restart must be quick) its session was at
        # the default level; it got the node's level once the node said it was ready
        assert [ln for ln in lines.of("nicer") if ln.startswith("group")] == [f"group {own}"]
        # the supervisor's own session was left as it was
        assert (
            Path("/proc/self/autogroup").read_text() != Path(f"/proc/{nicer}/autogroup").read_text()
        )
    finally:
        sup.stop()


def test_no_orphans_when_the_supervisor_is_killed(tmp_path: Path) -> None:
    """SIGKILL of the supervisor: its children get SIGTERM from the kernel and end."""
    child = tmp_path / "live.py"
    child.write_text(textwrap.dedent(LIVE))
    runner = tmp_path / "runner.py"
    runner.write_text(
        textwrap.dedent(
            f"""
            import sys, time
            from cormorant.supervisor.process import ProcessSpec, Supervisor
            specs = [ProcessSpec(n, [{PY!r}, {str(child)!r}], ready_line='"ready"') for n in "xyz"]
            sup = Supervisor(specs, on_line=lambda n, l: None)
            sup.start()
            print(" ".join(str(sup.pid(n)) for n in "xyz"), flush=True)
            time.sleep(60)
            """
        )
    )
    proc = subprocess.Popen([PY, str(runner)], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]  # type: ignore[union-attr]
        assert len(pids) == 3 and all(_alive(p) for p in pids)
        proc.kill()
        proc.wait(10)
        assert wait_for(lambda: not any(_alive(p) for p in pids), 10), [
            p for p in pids if _alive(p)
        ]
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_command_that_cannot_start_is_reported_and_retried(tmp_path: Path) -> None:
    lines = Lines()
    sup = Supervisor([ProcessSpec("ghost", [str(tmp_path / "nope")])], on_line=lines, backoff_s=0.1)
    sup.start()
    try:
        assert wait_for(lambda: sup.view("ghost").restarts >= 2, 5)
        assert any("cannot start" in line for line in lines.of("ghost"))
    finally:
        sup.stop()


@pytest.mark.parametrize(
    ("code", "text"), [(0, "exit 0"), (3, "exit 3"), (-15, "signal 15 (SIGTERM)")]
)
def test_describe_exit(code: int, text: str) -> None:
    assert describe_exit(code) == text
