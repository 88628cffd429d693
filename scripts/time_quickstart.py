"""Time the README's quick start the way a newcomer meets it: a fresh clone, nothing installed.

For each of the two quick-start commands, ``make report`` and ``make test``, clones this
repository's committed HEAD into a new temporary folder (``git clone --no-local``: no shared
objects, no ``.venv``, no numba cache, no hypothesis data) and runs the command there, streaming
its output and timing it: each figure includes the whole install. Writes ``quickstart.md`` and
``quickstart.json`` to ``--out`` (a temporary folder unless ``--update``: the tracked
``benchmarks/``), with the machine and its load average before and after. Uncommitted changes
are not part of the clone: commit first.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from workbench.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = (("make report", ["make", "report"]), ("make test", ["make", "test"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--out", type=Path, default=None,
                    help="folder for quickstart.md / .json (default: a new temporary folder)")
    ap.add_argument("--update", action="store_true",
                    help="write the tracked benchmarks/quickstart.* instead")
    ap.add_argument("--keep", action="store_true", help="keep the clone (its path is printed)")
    ap.add_argument("--only", choices=[c[0] for c in COMMANDS], nargs="+",
                    help="run only these commands (default: both, in order)")
    args = ap.parse_args(argv)
    out = ROOT / "benchmarks" if args.update else (
        args.out or Path(tempfile.mkdtemp(prefix="quickstart-")))
    out.mkdir(parents=True, exist_ok=True)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "NUMBA_CACHE_DIR", "PYTHONPATH",
                        "VIRTUAL_ENV")}
    rows = []
    for name, cmd in COMMANDS:
        if args.only and name not in args.only:
            continue
        clone = Path(tempfile.mkdtemp(prefix="cannula_env-clone-")) / "cannula_env"
        print(f"== cloning {ROOT} at {head} into {clone}", flush=True)
        subprocess.run(["git", "clone", "-q", "--no-local", str(ROOT), str(clone)], check=True)
        load0 = os.getloadavg()[0]
        print(f"== {name} (in {clone})", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, cwd=clone, env=env).returncode
        wall = time.perf_counter() - t0
        rows.append({"command": name, "exit": rc, "wall_s": wall, "load_before": load0,
                     "load_after": os.getloadavg()[0]})
        print(f"== {name}: exit {rc}, {wall / 60:.1f} min", flush=True)
        if args.keep:
            print(f"clone kept at {clone}")
        else:
            shutil.rmtree(clone.parent, ignore_errors=True)
    meta = {"commit": head, "date": time.strftime("%Y-%m-%d %H:%M"), "cpu": cpu_name(),
            "nproc": os.cpu_count(), "python": platform.python_version()}
    lines = ["# Quick start from a fresh clone", "",
             f"`python scripts/time_quickstart.py` at commit {head}, {meta['date']}: "
             f"{meta['nproc']} x {meta['cpu']}, Python {meta['python']}. Each command ran in a "
             "new clone of its own with nothing installed: the figure includes both virtual "
             "environments and compiling the numba kernels.", "",
             "| command | exit | wall | load average before / after |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['command']}` | {r['exit']} | {r['wall_s'] / 60:.1f} min | "
                     f"{r['load_before']:.1f} / {r['load_after']:.1f} |")
    (out / "quickstart.md").write_text("\n".join(lines) + "\n")
    (out / "quickstart.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print("\n".join(lines))
    print(f"\nwritten to {out}")
    return 0 if all(r["exit"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
