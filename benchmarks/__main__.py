"""``python -m benchmarks WHICH ...`` (also ``subcal bench WHICH ...``): the benchmark drivers."""

from __future__ import annotations

import argparse
import sys

from benchmarks import run_bench

WHICH = (
    "kinematics",
    "speed",
    "paper",
    "service",
    "memory",
    "design",
    "realrig",
    "conditions",
    "verdicts",
    "hardening",
    "production",
    "adequacy",
    "campaign",
    "heldout",
    "collimation",
    "actuators",
)


def build_parser() -> argparse.ArgumentParser:
    """The benchmark command line."""
    p = argparse.ArgumentParser(prog="subcal bench", description="subcal benchmarks (figures in BENCHMARKS.md)")
    p.add_argument("which", choices=WHICH)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--json", help="write every number here")
    p.add_argument("--markdown", help="write the figures as a Markdown section here")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--scheduler", help="Dask distributed scheduler address (bench paper)")
    p.add_argument("--quick", action="store_true", help="one cell, for tests")
    p.add_argument(
        "--server-tree", help="bench hardening, production: run the server from this checkout (before/after)"
    )
    return p


if __name__ == "__main__":
    sys.exit(run_bench(build_parser().parse_args()))
