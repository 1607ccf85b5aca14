"""What a worker process runs for one calibration job (top-level, picklable)."""

from __future__ import annotations

import os
import time
from typing import Any


def init_worker() -> None:
    """Process-pool initializer: one BLAS thread per process, exit with the parent, imports warmed."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    _exit_with_parent()
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    import factors.solve.pipeline  # noqa: F401  (import cost paid before the first job)


def _exit_with_parent() -> None:
    """A solver process must not outlive the server (kill -9 of the server included).

    A watcher thread notices the re-parenting within a second and exits. (Not PR_SET_PDEATHSIG:
    it fires when the *thread* that started the process ends, which would kill healthy workers.)
    """
    import threading

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def warm_up() -> bool:
    """A no-op task that makes the pool start its processes."""
    return True


def solve(session_doc: str | dict | list[str | dict], options: dict[str, Any]) -> dict[str, Any]:
    """Calibrate a stored Session document (or several, together), each as its JSON text (parsed here, never in
    the API process: one long JSON call there holds its GIL) or parsed.

    Returns:
        ``{"ok": True, "result": <Result document as JSONText>, "summary": <its app.services.summary>, "seconds":
        float}`` (plus ``not_usable``, the quality gate's reasons, when the result is not usable) or
        ``{"ok": False, "error": {"title", "detail", "field"}}`` for bad input.
    """
    import json

    from app.core.formats import JSONText, sanitize
    from app.services.use_cases import calibrate
    from factors.options import CalibrationOptions
    from kinematics.errors import InputError
    from kinematics.session import Session

    t0 = time.perf_counter()
    try:

        def parsed(doc: str | dict) -> Session:
            return Session.from_dict(json.loads(doc) if isinstance(doc, str) else doc)

        session = [parsed(d) for d in session_doc] if isinstance(session_doc, list) else parsed(session_doc)
        result = calibrate(session, CalibrationOptions.from_dict(options))
    except InputError as exc:
        return {"ok": False, "error": {"title": "Calibration input rejected", "detail": str(exc), "field": exc.field}}
    from app.services.summary import result_summary

    text = JSONText(json.dumps(sanitize(result.to_dict())))  # stored as it is (~600 bytes a sample)
    out = {"ok": True, "result": text, "seconds": time.perf_counter() - t0}
    out["summary"] = sanitize(result_summary(result))  # here, where the typed result is at hand
    if not result.usable:  # kept with the job, which fails with the gate's reasons
        out["not_usable"] = {
            "title": "Calibration not usable",
            "detail": "; ".join(result.quality.reasons),
            "field": "quality",
        }
    return out
