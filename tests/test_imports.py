"""The package's layers, read from its imports (ast, nothing imported): no import cycles between
modules, and no module reaching into a layer above its own or into a sibling it must not know.

Every import counts, at module level or inside a function (an import moved into a function to
dodge a cycle is still the cycle), except those under ``if TYPE_CHECKING:``. The imports that
break the rules today, and that a planned change removes, are listed below with the reason each;
any other breach fails, and so does a listed one that has gone (delete it from the list then).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from functools import cache
from pathlib import Path

SERVICE = Path(__file__).resolve().parents[1] / "service"

#: the layers, lowest first: a module imports its own package, lower layers, and within its own
#: layer only the packages of ALLOWED_PEERS. ``cormorant`` is the package's own __init__.
LAYERS: tuple[frozenset[str], ...] = (
    frozenset(
        {"cormorant", "clock", "frames", "config", "freshness", "config_reference", "msgs", "jit"}
    ),
    frozenset({"bus", "control"}),
    # the stereo camera as its driver describes it (calibration, the marker it looks for), and
    # how that description travels on the bus: below everything that films or looks
    frozenset({"camera"}),
    # the simulated world, the pipelines, the devices and the statecharts know only the bus
    # contract of each other; a driver module also holds the device's twin, which drives the world
    frozenset({"sim", "perception", "drivers", "charts"}),
    frozenset({"rig"}),  # the stereo camera as every view of it sees it
    # whole trials in one process: the world, the twins, perception and the chart together
    frozenset({"harness"}),
    frozenset({"record", "foxglove", "dashboard"}),
    frozenset({"supervisor", "cli"}),
)
ALLOWED_PEERS = {
    ("freshness", "config"),  # the deadlines come from the settings
    ("config_reference", "config"),  # the reference prints the settings
    ("config_reference", "freshness"),  # and the deadlines they give
    ("drivers", "sim"),  # the twins read and command the world (sim.interface.WorldPort)
    ("record", "foxglove"),  # a trial file carries the Foxglove channels (foxglove.view)
    ("foxglove", "record"),  # the live Foxglove server taps the bus as the recorder does
    ("dashboard", "record"),  # the trial list and the trial log
    ("cli", "supervisor"),
}
#: modules that hold hardware adapters only: they import neither the simulator nor perception
HARDWARE = {
    "cormorant.drivers.base",
    "cormorant.drivers.esp32",
    "cormorant.drivers.hardware",
    "cormorant.drivers.lineproto",
    "cormorant.drivers.serial_line",
}

#: perception's pipeline subpackages, each with its own node: perception's shared modules (stereo,
#: masks, DDMF, the newest-frame worker, the shared kernels) import none of them, and no pipeline
#: imports another
PIPELINES = (
    "cormorant.perception.gear",
    "cormorant.perception.marker",
    "cormorant.perception.tactile",
)

#: (importer, imported): why the import is still there (none is left; a new one needs its reason)
KNOWN_VIOLATIONS: dict[tuple[str, str], str] = {}
#: import cycles (as sorted module lists) still there, and why (none is left)
KNOWN_CYCLES: dict[tuple[str, ...], str] = {}


@cache
def modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's __init__)."""
    found = {}
    for p in sorted((SERVICE / "cormorant").rglob("*.py")):
        parts = list(p.relative_to(SERVICE).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        found[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return found


def _runtime_nodes(tree: ast.AST) -> Iterator[ast.AST]:
    """Every node, but not the bodies of ``if TYPE_CHECKING:`` (imports for the type checker)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for other in node.orelse:
                yield other
                yield from _runtime_nodes(other)
            continue
        yield node
        yield from _runtime_nodes(node)


def _known(name: str) -> str:
    """The module an imported name lives in (``a.b.C`` -> ``a.b`` when ``a.b`` is a module)."""
    mods = modules()
    while name not in mods and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


@cache
def imports_of(module: str) -> frozenset[str]:
    """The package's own modules that ``module`` imports."""
    path, is_pkg = modules()[module]
    here = module.split(".") if is_pkg else module.split(".")[:-1]
    out: set[str] = set()
    for node in _runtime_nodes(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            # `from a import b` imports the module a.b when there is one, else a name of a
            names = [
                f"{origin}.{a.name}" if f"{origin}.{a.name}" in modules() else origin
                for a in node.names
            ]
        for name in names:
            if name == "cormorant" or name.startswith("cormorant."):
                target = _known(name)
                if target != module:
                    out.add(target)
    return frozenset(out)


def package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "cormorant"


def layer_of(package: str) -> int:
    for i, layer in enumerate(LAYERS):
        if package in layer:
            return i
    raise AssertionError(f"package cormorant.{package} is in no layer of {__name__}.LAYERS")


def pipeline_of(module: str) -> str | None:
    """The perception pipeline subpackage ``module`` belongs to, or None (shared or elsewhere)."""
    for p in PIPELINES:
        if module == p or module.startswith(p + "."):
            return p
    return None


def perception_breach(module: str, target: str) -> str | None:
    """Why an import inside perception breaks its split into shared modules and pipelines."""
    if package_of(module) != "perception" or package_of(target) != "perception":
        return None
    src, dst = pipeline_of(module), pipeline_of(target)
    if dst is None or src == dst:
        return None
    if src is None:
        return f"perception's shared layer imports the pipeline {dst}"
    return f"the pipeline {src} imports its sibling pipeline {dst}"


def violations() -> dict[tuple[str, str], str]:
    """(importer, imported) -> the rule it breaks."""
    found = {}
    for module in modules():
        src = package_of(module)
        for target in imports_of(module):
            dst = package_of(target)
            if dst == src:
                if why := perception_breach(module, target):
                    found[(module, target)] = why
                continue
            if layer_of(dst) > layer_of(src):
                found[(module, target)] = f"{src} (layer {layer_of(src)}) imports {dst} (above)"
            elif layer_of(dst) == layer_of(src) and (src, dst) not in ALLOWED_PEERS:
                found[(module, target)] = f"{src} imports its sibling {dst}"
            elif module in HARDWARE and dst in ("sim", "perception"):
                found[(module, target)] = f"a hardware adapter imports {dst}"
    return found


def cycles() -> list[tuple[str, ...]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    graph = {m: sorted(imports_of(m)) for m in modules()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[tuple[str, ...]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = len(index)
                stack.append(v)
                on_stack.add(v)
            if i < len(graph[v]):
                work.append((v, i + 1))
                w = graph[v][i]
                if w not in index:
                    work.append((w, 0))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(tuple(sorted(comp)))
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return sorted(out)


def test_every_package_has_a_layer() -> None:
    packages = {package_of(m) for m in modules()}
    for p in packages:
        layer_of(p)
    assert {p for layer in LAYERS for p in layer} == packages, "a layer names a package gone"


def test_the_reader_sees_the_imports_it_should() -> None:
    """The reader itself: relative, aliased, function-level and from-a-package imports count."""
    assert "cormorant.bus.keys" in imports_of("cormorant.bus.session")  # in a function, too
    assert "cormorant.sim.geometry" in imports_of("cormorant.sim.render")  # from cormorant.sim
    assert "cormorant.bus.codec" in imports_of("cormorant.bus")  # the package's __init__
    assert "cormorant.sim" not in imports_of("cormorant.sim.render")  # a submodule, not the init
    checklist = "cormorant.dashboard.checklist"
    assert "cormorant.dashboard.context" not in imports_of(checklist)  # under TYPE_CHECKING


def test_the_perception_rule_tells_shared_modules_from_pipelines() -> None:
    """The rule itself, on imports that would break it and on ones that keep it."""
    assert perception_breach("cormorant.perception.stereo", "cormorant.perception.gear.kernels")
    assert perception_breach("cormorant.perception.masks.depth", "cormorant.perception.gear")
    assert perception_breach("cormorant.perception.gear.node", "cormorant.perception.marker.node")
    assert (
        perception_breach("cormorant.perception.gear.fit", "cormorant.perception.kernels") is None
    )
    assert (
        perception_breach("cormorant.perception.gear.node", "cormorant.perception.gear.fit") is None
    )
    assert perception_breach("cormorant.perception.stereo", "cormorant.perception.kernels") is None
    assert set(PIPELINES) <= set(modules()), "a pipeline named here is gone"


def test_no_import_cycles_between_modules() -> None:
    found = cycles()
    new = [c for c in found if c not in KNOWN_CYCLES]
    assert not new, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in new)
    gone = [c for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"cycles gone, delete them from KNOWN_CYCLES: {gone}"


def test_no_layer_reaches_up_or_into_a_sibling() -> None:
    found = violations()
    new = {k: v for k, v in found.items() if k not in KNOWN_VIOLATIONS}
    assert not new, "layer violations:\n" + "\n".join(
        f"{a} -> {b}: {why}" for (a, b), why in sorted(new.items())
    )
    gone = sorted(k for k in KNOWN_VIOLATIONS if k not in found)
    assert not gone, f"violations gone, delete them from KNOWN_VIOLATIONS: {gone}"
