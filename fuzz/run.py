"""Run every fuzz harness for a bounded time and report what held.

    python fuzz/run.py                       # about a minute in all (the CI run)
    python fuzz/run.py --seconds 600 --targets bag1,mcap --corpus fuzz-corpus

Each target runs in its own process (``fuzz_<target>.py``) on a corpus seeded with valid
inputs (``seeds.py``), under libFuzzer's limits: ``-max_total_time`` (its share of
``--seconds``), ``-timeout`` (a single input taking longer is a hang), ``-rss_limit_mb`` and
``-malloc_limit_mb`` (a memory blow-up). A finding (an undocumented exception, a file
written, a hang, a blow-up) stops that target, leaves its input under ``--artifacts`` and
makes the exit status 1. Without atheris (it has wheels for Linux only) the run says so and
exits 2; the hypothesis tests in ``tests/test_hostile.py`` cover the same targets.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from seeds import seeds  # noqa: E402 - after the path set-up, as the harnesses import it
from targets import TARGETS  # noqa: E402

_RUNS = re.compile(r"Done (\d+) runs in (\d+) second")
_COV = re.compile(r"cov: (\d+)")


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="total budget (default 60)")
    parser.add_argument("--targets", default=",".join(TARGETS), help="comma-separated targets")
    parser.add_argument("--corpus", type=Path, help="corpus root (default: a temporary folder)")
    parser.add_argument(
        "--artifacts",
        type=Path,
        default=Path("fuzz-artifacts"),
        help="where findings are written (default ./fuzz-artifacts)",
    )
    parser.add_argument("--timeout", type=int, default=10, help="seconds per input (default 10)")
    parser.add_argument("--rss-limit-mb", type=int, default=2048, help="memory limit (2048)")
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="libFuzzer's random seed; 0 (default) picks one, a fixed seed "
        "makes a run repeatable (the CI run uses 1)",
    )
    return parser.parse_args(argv)


def _run_one(name: str, seconds: int, corpus: Path, args: argparse.Namespace) -> dict[str, object]:
    folder = corpus / name
    folder.mkdir(parents=True, exist_ok=True)
    for k, data in enumerate(seeds(name)):
        (folder / f"seed-{k}").write_bytes(data)
    args.artifacts.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable,
        str(HERE / f"fuzz_{name}.py"),
        f"-max_total_time={seconds}",
        f"-timeout={args.timeout}",
        f"-rss_limit_mb={args.rss_limit_mb}",
        f"-malloc_limit_mb={args.rss_limit_mb}",
        f"-artifact_prefix={args.artifacts}/{name}-",
        "-print_final_stats=1",
        f"-seed={args.seed}",
        str(folder),
    ]
    start = time.monotonic()
    proc = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        cwd=HERE,
        check=False,
        timeout=seconds + 5 * args.timeout + 120,
    )
    runs = _RUNS.findall(proc.stderr)
    found = proc.stderr.find("Uncaught Python exception")
    log = proc.stderr[found - 200 : found + 4000] if found >= 0 else proc.stderr[-3000:]
    cov = _COV.findall(proc.stderr)
    return {
        "target": name,
        "ok": proc.returncode == 0,
        "seconds": time.monotonic() - start,
        "runs": int(runs[-1][0]) if runs else 0,
        "coverage": int(cov[-1]) if cov else 0,
        "corpus": len(list(folder.iterdir())),
        "log": log,
    }


def main(argv: list[str] | None = None) -> int:
    """Fuzz the chosen targets within the budget; 0 when nothing was found."""
    args = _parse(sys.argv[1:] if argv is None else argv)
    if importlib.util.find_spec("atheris") is None:
        print("atheris is not installed (pip install atheris; Linux wheels only): not fuzzing")
        return 2
    names = [n for n in args.targets.split(",") if n]
    unknown = sorted(set(names) - set(TARGETS))
    if unknown:
        print(f"unknown targets {unknown}; valid: {', '.join(TARGETS)}")
        return 2
    share = max(1, int(args.seconds / len(names)))
    with tempfile.TemporaryDirectory(prefix="respgrid-corpus-") as tmp:
        corpus = args.corpus or Path(tmp)
        results = [_run_one(name, share, corpus, args) for name in names]
    print(f"{'target':<10} {'result':<8} {'runs':>8} {'cov':>6} {'corpus':>7} {'seconds':>8}")
    for r in results:
        verdict = "ok" if r["ok"] else "FINDING"
        print(
            f"{r['target']!s:<10} {verdict:<8} {r['runs']:>8} {r['coverage']:>6} "
            f"{r['corpus']:>7} {r['seconds']:>8.1f}"
        )
    failed = [r for r in results if not r["ok"]]
    for r in failed:
        print(f"\n--- {r['target']} ---\n{r['log']}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
