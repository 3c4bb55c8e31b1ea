"""`nwps bench NAME [--json FILE]`: run one registered benchmark, or all of them.

Each benchmark is a module with ``main(argv) -> int`` accepting ``--json FILE``; modules are
imported only when run, so a missing one is reported and skipped, not a traceback.
`nwps bench all --json FILE` writes one JSON object with a key per benchmark, and keeps each
benchmark's own output beside it (FILE's stem + _NAME.json, plots next to those).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import tempfile
from pathlib import Path

BENCHMARKS: dict[str, str] = {
    "mpc": "bench.mpc",
    "estimator": "bench.estimator",
    "parsers": "bench.parsers",
}


def _run(name: str, argv: list[str]) -> int | None:
    """Exit code of the benchmark, or None if its module is not there."""
    try:
        module = importlib.import_module(BENCHMARKS[name])
    except ModuleNotFoundError as e:
        print(f"nwps bench {name}: not available ({e})", file=sys.stderr)
        return None
    return int(module.main(argv) or 0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="nwps bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=[*BENCHMARKS, "all"])
    parser.add_argument("--json", type=Path, help="write the results here")
    args, rest = parser.parse_known_args(argv)
    if args.name != "all":
        code = _run(args.name, rest + (["--json", str(args.json)] if args.json else []))
        return 1 if code is None else code

    results, failed = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        # Each benchmark's own JSON (and plots beside it) next to the merged file, if any.
        folder, stem = (args.json.parent, args.json.stem) if args.json else (Path(tmp), "bench")
        folder.mkdir(parents=True, exist_ok=True)
        for name in BENCHMARKS:
            out = folder / f"{stem}_{name}.json"
            print(f"== {name}")
            code = _run(name, rest + ["--json", str(out)])
            if code is None:
                results[name] = {"skipped": "module not available"}
            elif code != 0 or not out.exists():
                failed.append(name)
                results[name] = {"failed": f"exit code {code}"}
            else:
                results[name] = json.loads(out.read_text())
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.json}")
    if failed:
        print(f"nwps bench: failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0
