"""Benchmarks behind ``subcal bench kinematics|speed|paper`` (not the product path)."""

from __future__ import annotations

import argparse


def run_bench(args: argparse.Namespace) -> int:
    """Dispatch ``subcal bench WHICH``; returns the exit code."""
    from benchmarks.common import single_threaded_blas

    with single_threaded_blas():
        if args.which == "kinematics":
            from benchmarks.kinematics_bench import main
        elif args.which == "speed":
            from benchmarks.speed import main
        elif args.which == "service":
            from benchmarks.service import main
        elif args.which == "memory":
            from benchmarks.memory import main
        elif args.which == "design":
            from benchmarks.design_bench import main
        elif args.which == "realrig":
            from benchmarks.real_rig import main
        elif args.which == "conditions":
            from benchmarks.conditions_bench import main
        elif args.which == "verdicts":
            from benchmarks.verdicts import main
        elif args.which == "hardening":
            from benchmarks.hardening import main
        elif args.which == "production":
            from benchmarks.production import main
        elif args.which == "adequacy":
            from benchmarks.adequacy import main
        elif args.which == "campaign":
            from benchmarks.campaign_bench import main
        elif args.which == "heldout":
            from benchmarks.held_out_bench import main
        elif args.which == "actuators":
            from benchmarks.actuator_bench import main
        elif args.which == "collimation":
            from benchmarks.collimation_bench import main
        else:
            from benchmarks.paper import main
        return main(args)
