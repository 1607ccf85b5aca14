"""``subcal serve`` and ``subcal worker``: process entry points of the service."""

from __future__ import annotations

import sys


def serve(host: str, port: int) -> int:
    """Run the REST service with uvicorn (blocks). Returns the exit code."""
    print("subcal: the REST service is not implemented yet (see issue 4)", file=sys.stderr)
    return 1


def run_worker() -> int:
    """Run the job worker loop on the configured database (blocks)."""
    print("subcal: the job worker is not implemented yet (see issue 4)", file=sys.stderr)
    return 1
