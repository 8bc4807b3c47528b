"""The loaded charts as data (for the dashboard) and as mermaid ``stateDiagram-v2`` (for docs).

Both are generated from the chart files through sismic's model, so they cannot drift from what
runs; ``docs/statecharts/{profile}.mmd`` are committed outputs of :func:`to_mermaid` and a test
fails when they are stale.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from sismic.model import CompoundState, FinalState, OrthogonalState, Statechart

from cormorant.charts.loader import chart_path, load_chart


def file_order(profile: str, charts_dir: Path | None = None) -> dict[str, int]:
    """State name -> position in the chart file (sismic does not keep the order)."""
    data = yaml.safe_load(chart_path(profile, charts_dir).read_text())
    order: dict[str, int] = {}

    def walk(node: dict[str, Any]) -> None:
        order.setdefault(node["name"], len(order))
        for key in ("states", "parallel states"):
            for child in node.get(key) or []:
                walk(child)

    walk(data["statechart"]["root state"])
    return order


def _kind(state: object) -> str:
    if isinstance(state, OrthogonalState):
        return "parallel"
    if isinstance(state, CompoundState):
        return "compound"
    if isinstance(state, FinalState):
        return "final"
    return "basic"


def describe_chart(sc: Statechart, order: dict[str, int] | None = None) -> dict[str, Any]:
    order = order or {}
    states = []
    for name in _walk(sc, sc.root, order):
        st = sc.state_for(name)
        states.append(
            {
                "name": name,
                "parent": sc.parent_for(name),
                "children": _children(sc, name, order),
                "initial": getattr(st, "initial", None),
                "kind": _kind(st),
                "on_entry": getattr(st, "on_entry", None),
                "on_exit": getattr(st, "on_exit", None),
            }
        )
    transitions = [
        {
            "source": t.source,
            "target": t.target,
            "event": t.event,
            "guard": t.guard,
            "action": t.action,
            "internal": t.target is None,
        }
        for t in _transitions(sc, order)
    ]
    return {"name": sc.name, "root": sc.root, "states": states, "transitions": transitions}


def describe(profile: str, charts_dir: Path | None = None) -> dict[str, Any]:
    """States (parent, children, initial) and transitions (event, guard, target) of a profile."""
    d = describe_chart(load_chart(profile, charts_dir), file_order(profile, charts_dir))
    d["profile"] = profile
    return d


def _children(sc: Statechart, name: str, order: dict[str, int]) -> list[str]:
    return sorted(sc.children_for(name), key=lambda c: (order.get(c, 1 << 30), c))


def _transitions(sc: Statechart, order: dict[str, int]) -> list[Any]:
    """Transitions in file order: by source state, then as sismic lists them."""
    ts = list(sc.transitions)
    idx = {id(t): i for i, t in enumerate(ts)}
    return sorted(ts, key=lambda t: (order.get(t.source, 1 << 30), idx[id(t)]))


def _walk(sc: Statechart, name: str | None, order: dict[str, int]) -> list[str]:
    if name is None:
        return []
    out = [name]
    for child in _children(sc, name, order):
        out.extend(_walk(sc, child, order))
    return out


def _label(t: Any) -> str:
    parts = [t.event or ""]
    if t.guard:
        parts.append(f"[{t.guard}]")
    return " ".join(p for p in parts if p).replace(":", "#58;")


def to_mermaid(profile: str, charts_dir: Path | None = None) -> str:
    """A mermaid ``stateDiagram-v2`` of the chart (external transitions; internal ones listed as
    notes would clutter the drawing, the dashboard's JSON has them all)."""
    sc = load_chart(profile, charts_dir)
    order = file_order(profile, charts_dir)
    lines = ["stateDiagram-v2", f"    %% generated from statecharts/{profile}.yaml"]

    def emit(name: str, indent: int) -> None:
        pad = "    " * indent
        children = _children(sc, name, order)
        st = sc.state_for(name)
        if children:
            lines.append(f"{pad}state {name} {{")
            init = getattr(st, "initial", None)
            if init:
                lines.append(f"{pad}    [*] --> {init}")
            for c in children:
                emit(c, indent + 1)
            lines.append(f"{pad}}}")
        else:
            lines.append(f"{pad}{name}")

    root = sc.root
    assert root is not None
    init = getattr(sc.state_for(root), "initial", None)
    if init:
        lines.append(f"    [*] --> {init}")
    for c in _children(sc, root, order):
        emit(c, 1)
    for t in _transitions(sc, order):
        if t.target is None:
            continue
        lines.append(f"    {t.source} --> {t.target} : {_label(t)}")
    return "\n".join(lines) + "\n"
