"""``python -m bench [NAME ...] [--quick] [--json]``: run every benchmark module (or the named
ones) in turn.

Flags are handed to each benchmark as its ``sys.argv[1:]``; ``--quick`` asks for a short run.
On a terminal a progress bar counts the benchmarks (their figures print above it); ``--json``
draws none and ends with one JSON line: each benchmark's seconds and whether it ran through."""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
import time
import traceback
from pathlib import Path


def discover() -> list[str]:
    """Names of the modules of this package that define ``main()``, sorted."""
    here = Path(__file__).resolve().parent
    names = []
    for info in pkgutil.iter_modules([str(here)]):
        if info.name.startswith("_"):
            continue
        names.append(info.name)
    return sorted(names)


def run(names: list[str], flags: list[str] | None = None) -> int:
    """Run each benchmark's ``main()``; ``flags`` (e.g. ``--quick``) are its ``sys.argv[1:]``."""
    from cormorant.cli.progress import progress, wanted

    flags = flags or []
    as_json = "--json" in flags
    failed = 0
    ran: dict[str, dict[str, object]] = {}
    with progress("bench", len(names), enabled=wanted(as_json), unit="benchmarks") as bar:
        for i, name in enumerate(names):
            bar.update(i, description=f"bench {name}")
            try:
                mod = importlib.import_module(f"bench.{name}")
            except Exception:
                print(f"== bench {name}: cannot import", file=sys.stderr)
                traceback.print_exc()
                failed += 1
                ran[name] = {"ok": False, "seconds": 0.0}
                continue
            main = getattr(mod, "main", None)
            if not callable(main):
                continue
            print(f"== bench {name}", flush=True)
            t0 = time.perf_counter()
            sys.argv = [f"bench/{name}.py", *flags]
            ok = True
            try:
                main()
            except Exception:
                traceback.print_exc()
                failed += 1
                ok = False
            dt = time.perf_counter() - t0
            ran[name] = {"ok": ok, "seconds": round(dt, 1)}
            print(f"== bench {name}: {dt:.1f} s", flush=True)
        bar.update(len(names))
    if as_json:
        print(json.dumps({"benchmarks": ran, "failed": failed}), flush=True)
    return 1 if failed else 0


def cli(argv: list[str]) -> int:
    available = discover()
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__)
        print("available:", " ".join(available))
        return 0
    flags = [a for a in argv if a.startswith("-")]
    argv = [a for a in argv if not a.startswith("-")]
    unknown = [a for a in argv if a not in available]
    if unknown:
        print(
            f"bench: unknown benchmark(s) {', '.join(unknown)}; available: {' '.join(available)}",
            file=sys.stderr,
        )
        return 2
    return run(argv or available, flags)


if __name__ == "__main__":
    sys.exit(cli(sys.argv[1:]))
