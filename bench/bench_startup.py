"""Start-up of the commands that print and exit: `hil --version`, `hil --help`, `hil run --help`,
beside an empty Python, as wall time of the real processes and as what `python -X importtime`
says they import. With --ref, the same side by side with another commit's tree (extracted with
`git archive`, run as `python -m hil` from its folder), the runs interleaved.

    .venv/bin/python -m bench.bench_startup [--repeats 15] [--ref COMMIT] [--md]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = (("empty Python (`python -c pass`)", ["-c", "pass"]),
         ("`python -m hil --version`", ["-m", "hil", "--version"]),
         ("`python -m hil --help`", ["-m", "hil", "--help"]),
         ("`python -m hil run --help`", ["-m", "hil", "run", "--help"]))


def _wall(argv: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def imports(cwd: Path, args: list[str]) -> dict:
    """What `python -X importtime -m hil ARGS` imports: the count, the cumulative µs of hil.cli
    (the CLI and all it pulls in), and the heaviest top-level imports."""
    r = subprocess.run([sys.executable, "-X", "importtime", *args], cwd=cwd, capture_output=True, text=True,
                       check=True)
    rows = []
    for line in r.stderr.splitlines():
        if line.startswith("import time:") and "|" in line and "cumulative" not in line:
            _, cumulative, name = line.split("|")
            rows.append((name.rstrip(), int(cumulative)))
    cli = next((c for n, c in rows if n.strip() == "hil.cli"), None)
    return {"modules": len(rows), "hil_cli_us": cli}


def _tree(ref: str, into: Path) -> Path:
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref], capture_output=True, check=True).stdout
    with tempfile.TemporaryFile() as tmp:
        tmp.write(archive)
        tmp.seek(0)
        with tarfile.open(fileobj=tmp) as tar:
            tar.extractall(into, filter="data")
    return into


def measure(repeats: int, ref: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this tree": ROOT}
        if ref:
            trees[ref] = _tree(ref, Path(tmp))
        walls: dict[str, dict[str, list[float]]] = {t: {c: [] for c, _ in CASES} for t in trees}
        for _ in range(repeats):   # interleaved: a load change hits every case alike
            for label, args in CASES:
                for name, cwd in trees.items():
                    walls[name][label].append(_wall([sys.executable, *args], cwd))
        importtime = {name: {label: imports(cwd, args) for label, args in CASES[1:]}
                      for name, cwd in trees.items()}
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), "unknown")
    return {"repeats": repeats, "cpu": cpu, "trees": list(trees),
            "median_s": {t: {c: statistics.median(v) for c, v in w.items()} for t, w in walls.items()},
            "min_s": {t: {c: min(v) for c, v in w.items()} for t, w in walls.items()},
            "importtime": importtime}


def table(res: dict) -> list[str]:
    trees = res["trees"]
    head = " | ".join(f"{t}: median s (min) | {t}: modules, hil.cli ms" for t in trees)
    lines = [f"| command | {head} |", "|---|" + "---:|---:|" * len(trees)]
    for label, _ in CASES:
        cells = []
        for t in trees:
            cells.append(f"{res['median_s'][t][label]:.3f} ({res['min_s'][t][label]:.3f})")
            it = res["importtime"][t].get(label)
            cells.append("–" if it is None else f"{it['modules']}, {it['hil_cli_us'] / 1000:.0f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--ref", help="also measure this commit's tree, side by side")
    ap.add_argument("--md", action="store_true", help="print the BENCHMARKS.md table instead of JSON")
    args = ap.parse_args(argv)
    res = measure(args.repeats, args.ref)
    print("\n".join(table(res)) if args.md else json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
