"""The ``subcal`` command line (docs/formats.md): the entry point and lazy dispatch. JSON in and out, mm and deg.

Exit codes: 0 success, 2 bad input (one line on stderr naming file, field and sample index; no traceback),
3 a calibration the quality gate finds not usable (result and report still written), 1 a failure that is
not the user's input. A command's module is imported only when it runs: ``subcal --help`` and the parser
import nothing of the estimator or the service (``tests/app/cli/test_start_up.py`` checks it).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

# subcommand -> (module, function): imported when that subcommand runs
COMMANDS: dict[str, tuple[str, str]] = {
    "presets": ("app.cli.commands", "cmd_presets"),
    "ik": ("app.cli.commands", "cmd_ik"),
    "fk": ("app.cli.commands", "cmd_fk"),
    "simulate": ("app.cli.simulate", "cmd_simulate"),
    "calibrate": ("app.cli.commands", "cmd_calibrate"),
    "validate": ("app.cli.commands", "cmd_validate"),
    "register": ("app.cli.commands", "cmd_register"),
    "report": ("app.cli.commands", "cmd_report"),
    "design": ("app.cli.design", "cmd_design"),
    "compare": ("app.cli.commands", "cmd_compare"),
    "export": ("app.cli.commands", "cmd_export"),
    "campaign": ("app.cli.campaign", "cmd_campaign"),
    "collimation": ("app.cli.collimation", "cmd_collimation"),
    "table": ("app.cli.collimation", "cmd_table"),
    "history": ("app.cli.history", "cmd_history"),
    "bench": ("app.cli.commands", "cmd_bench"),
    "serve": ("app.cli.commands", "cmd_serve"),
    "worker": ("app.cli.commands", "cmd_worker"),
}


def _lazy(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(module), name)(args)

    run.__name__ = name
    return run


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of all subcommands (declared in :mod:`app.cli.parser`)."""
    from app.cli.parser import parser

    return parser({name: _lazy(*target) for name, target in COMMANDS.items()})


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    from app.cli.errors import DocumentError
    from kinematics.errors import InputError

    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (DocumentError, InputError) as exc:
        print(f"subcal: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("subcal: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
