"""The command line: every command of the issue has --help, and the bench runner finds bench/."""

from __future__ import annotations

import pytest
from cormorant.cli import app
from typer.testing import CliRunner

COMMANDS = [
    ["demo"],
    ["sim"],
    ["driver"],
    ["record"],
    ["replay"],
    ["echo"],
    ["pub"],
    ["bench"],
    ["serve"],
    ["dashboard"],
    ["router"],
    ["trials"],
    ["config"],
    ["perceive", "gear"],
    ["perceive", "marker"],
    ["perceive", "tactile"],
    ["marker", "hue"],
    ["clamp-map"],
]


@pytest.mark.parametrize("cmd", COMMANDS, ids=" ".join)
def test_every_command_has_help(cmd: list[str]) -> None:
    res = CliRunner().invoke(app, [*cmd, "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage" in res.output


def test_bench_lists_the_benchmarks_and_refuses_unknown_names() -> None:
    res = CliRunner().invoke(app, ["bench", "--list"])
    assert res.exit_code == 0, res.output
    names = res.output.split()
    assert {"bus", "perception", "marker", "tactile", "service", "dashboard"} <= set(names)
    res = CliRunner().invoke(app, ["bench", "no-such-bench"])
    assert res.exit_code == 2
    assert "no benchmark named no-such-bench" in res.stderr


def test_pub_refuses_a_payload_of_the_wrong_schema() -> None:
    res = CliRunner().invoke(app, ["pub", "actuator/clamp/cmd", '{"action": "crush"}'])
    assert res.exit_code == 2
    assert "ClampCmd" in res.stderr and "action" in res.stderr
