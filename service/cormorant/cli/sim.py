"""``cormorant sim --until-done``: one whole trial of a scenario in this process, as fast as it
computes, on a virtual clock (the world, the twins, the perception and the charts): its summary,
or JSON. On a terminal a progress bar follows the scenario's time (not with ``--json``). A live
simulated station on the bus is ``cormorant demo``, one process per node."""

from __future__ import annotations

import json
from typing import Any

import typer


def _print_summary(d: dict[str, Any]) -> None:
    typer.echo(
        f"{d['profile']} {d['scenario']} (seed {d['seed']}, vision {d['vision']}): {d['outcome']}"
    )
    for t in d["transitions"]:
        typer.echo(
            f"  {t['t']:8.3f} s  {t['source']} -> {t['target']}  on {t['event']}: {t['reason']}"
        )
    for r in d["refusals"][:10]:
        typer.echo(f"  {r['t']:8.3f} s  refused: {r['reason']}")
    for e in d["emergencies"]:
        typer.echo(f"  {e['t']:8.3f} s  EMERGENCY: {e['reason']}")
    for k in (
        "clamp_time_s",
        "release_time_s",
        "docking_time_s",
        "dockings",
        "ins_error_before_m",
        "ins_error_after_m",
        "sim_time_s",
        "wall_time_s",
    ):
        if d.get(k) not in (None, 0, []):
            typer.echo(f"  {k}: {d[k]}")
    for e in d["errors"]:
        typer.echo(f"  error: {e}")


def register(app: typer.Typer) -> None:
    @app.command()
    def sim(
        profile: str = typer.Option(None, "--profile", help="uaav or auv"),
        scenario: str = typer.Option(None, "--scenario", help="scenario name or YAML file"),
        seed: int = typer.Option(1, "--seed", help="random seed of the world"),
        until_done: bool = typer.Option(
            False, "--until-done", help="run one whole trial in-process on a virtual clock"
        ),
        as_json: bool = typer.Option(False, "--json", help="print the summary as JSON"),
        vision: str = typer.Option(
            "pipeline", "--vision", help="pipeline (real perception) or truth (chart only)"
        ),
        vision_rate: float = typer.Option(None, "--vision-rate", help="vision results per s"),
        dockings: int = typer.Option(None, "--dockings", help="auv: dockings to run"),
    ) -> None:
        """Run one whole trial of a scenario in-process (--until-done) and print its summary."""
        from cormorant.cli import fail
        from cormorant.config import ConfigError, load_settings

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        from cormorant.charts.profiles import PROFILES

        if not scenario:
            known = PROFILES.get(profile) if profile else None
            scenario = known.scenario if known is not None else settings.sim.scenario
        try:
            from cormorant.sim.scenarios import ScenarioError, load_scenario

            spec = load_scenario(scenario, [settings.sim.scenarios_dir])
        except ScenarioError as exc:
            fail(str(exc))
        profile = profile or spec.profile
        if profile != spec.profile:
            fail(f"scenario {scenario} is a {spec.profile} scenario, not {profile}")
        if vision not in ("pipeline", "truth"):
            fail("--vision must be pipeline or truth")
        if vision_rate is not None and vision_rate <= 0:
            fail("--vision-rate must be > 0")
        if until_done:
            from cormorant.harness.trial import TrialRunner

            try:
                runner = TrialRunner(
                    profile,
                    scenario,
                    seed,
                    settings,
                    vision=vision,
                    vision_rate_hz=vision_rate,
                    dockings=dockings,
                )
            except (ValueError, OSError) as exc:
                fail(str(exc).splitlines()[0])
            from cormorant.cli.progress import progress, wanted

            label = f"{profile} {spec.name}"
            with progress(label, runner.duration_s, enabled=wanted(as_json), unit="s") as bar:
                d = runner.run(on_time=bar.update).as_dict()
            if as_json:
                typer.echo(json.dumps(d, indent=2, default=str))
            else:
                _print_summary(d)
            raise typer.Exit(1 if d["errors"] else 0)
        fail(
            "a live simulated station is `cormorant demo` (one process per node); "
            "`cormorant sim --until-done` runs one whole trial in this process"
        )
