"""Work that answers a request but must not run on the request threads: design, reports, validation, ...

Pose-set design, report rendering, validation and re-registration on stored
sessions, and large forward kinematics are CPU-bound (numpy; matplotlib, which
is not thread-safe) and would hold the GIL long enough to stall every other
request of the API process. They run in a small process pool of their own
(spawned on first use, stopped with the app), awaited without blocking the
event loop.

At most one piece of work per pool process is admitted at a time; when all are
busy the request is answered 503 with ``Retry-After`` at once, so a time limit
counts from the start of the work, never from a wait in line. Two lanes share
the pool: ``heavy`` work (designs, reports, validations: seconds) may occupy all
processes but ``QUICK_RESERVE``, which only ``quick`` work (a campaign's update:
milliseconds) may use, so two designs never make a measurement wait. A pool whose
process died (the OOM killer, a SIGKILL) is rebuilt and the work tried once
more; a time-out stops the pool's processes (the work is abandoned) and the
next call starts a fresh pool. Rendered reports are cached by the content of
their inputs: a stored result only changes when a validation is added, which
changes its content.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import multiprocessing
import threading
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from app.jobs.runner import init_worker


class InteractiveTimeout(Exception):
    """The work did not finish within its time limit."""


class InteractiveBusy(Exception):
    """Every pool process is busy, or the pool broke twice: retry after ``retry_after_s``."""

    def __init__(self, message: str, retry_after_s: int = 10):
        super().__init__(message)
        self.retry_after_s = retry_after_s


def render_report_document(result: str, previous: str | None, context: dict[str, Any] | None = None) -> str:
    """HTML report of a stored Result document (and the previous one), each its JSON text, in a pool process."""
    from app.services.use_cases import report_html
    from factors.result.document import CalibrationResult

    return report_html(
        CalibrationResult.from_dict(json.loads(result), "result"),
        None if previous is None else CalibrationResult.from_dict(json.loads(previous), "previous"),
        context,
    )


def design_document(geometry: dict[str, Any], noise: dict[str, Any] | None, request: dict[str, Any]) -> dict:
    """A pose-set design for a stored geometry, in a pool process (see :func:`app.services.use_cases.design`)."""
    from app.services.use_cases import design
    from kinematics.geometry import Geometry, workspace_for
    from kinematics.session import Noise
    from kinematics.simulate import noise_for_level

    model = Geometry.from_dict(geometry, "geometry")
    sigma = Noise.from_dict(noise) if noise else noise_for_level("mid", 3)
    return design(model, workspace_for(model), sigma, **request)


def validation_document(
    result: dict[str, Any], session: str, reregister: bool, allow_in_sample: bool
) -> tuple[dict, dict, dict]:
    """(the validation block, the stored result with it, its summary) of a Result on a stored session (its
    document's JSON text), in a pool process."""
    from app.core.formats import sanitize
    from app.services.summary import result_summary
    from app.services.use_cases import reregistered, validate
    from factors.result.document import CalibrationResult
    from kinematics.session import Session

    typed = CalibrationResult.from_dict(result, "result")
    held_out = Session.from_dict(json.loads(session))
    used = reregistered(typed, held_out) if reregister else typed
    v = validate(used, held_out, allow_in_sample=allow_in_sample, field="session_id")
    validated = typed.with_validation(v)
    return sanitize(v.to_dict()), sanitize(validated.to_dict()), sanitize(result_summary(validated))


def registration_document(result: dict[str, Any], session: str, estimate_target: bool) -> dict:
    """The re-registration of a stored tracker-frame session (its document's JSON text; solved once) and its
    validation, in a pool process."""
    from app.core.formats import sanitize
    from app.services.use_cases import reregister, reregistered, validate
    from factors.result.document import CalibrationResult
    from kinematics.session import Session

    typed = CalibrationResult.from_dict(result, "result")
    held_out = Session.from_dict(json.loads(session))
    fit = reregister(typed, held_out, estimate_target)
    validation = validate(reregistered(typed, held_out, fit), held_out, allow_in_sample=True)
    return sanitize({**fit.to_dict(), "validation": validation.to_dict()})


def kinematics_document(kind: str, model: dict[str, Any], rows: list, options: dict[str, Any]) -> dict:
    """Inverse (``kind = "ik"``) or forward kinematics of many rows with a stored model, in a pool process."""
    import numpy as np

    from app.services import use_cases
    from kinematics.conditions import ConditionTerms
    from kinematics.geometry import Geometry
    from kinematics.leg_terms import LegCorrection

    terms = options.get("terms")
    conditions = options.get("conditions")
    kwargs = {
        "allow_outside_limits": options["allow_outside_limits"],
        "terms": None if terms is None else ConditionTerms.from_dict(terms, "result.conditions.estimates"),
        "conditions": None if conditions is None else np.array(conditions, dtype=float),
        "leg_terms": LegCorrection.from_result_block(
            options.get("leg_terms"), options.get("approach", "sequence"), options.get("previous_leg_lengths")
        ),
    }
    fn = use_cases.inverse_kinematics if kind == "ik" else use_cases.forward_kinematics
    return fn(Geometry.from_dict(model, "result.model"), np.array(rows, dtype=float), **kwargs)


IN_PROCESS_BYTES = 1 << 20  # documents up to 1 MiB (~3,500 samples) are parsed and serialised on a request thread


async def by_size(pool: Any, size_bytes: int, fn, *args: Any, timeout_s: float = 120.0) -> Any:
    """``fn(*args)`` in ``pool`` when its documents are larger than :data:`IN_PROCESS_BYTES`, else on a request
    thread (where the pool's round trip would cost more than the work). One C ``json.loads`` or ``json.dumps`` of
    a 100,000-sample document (26 MB) holds the GIL for 0.7-0.9 s, and with it every request of the process."""
    if size_bytes > IN_PROCESS_BYTES:
        return await pool.run(fn, *args, timeout_s=timeout_s)
    from starlette.concurrency import run_in_threadpool

    return await run_in_threadpool(fn, *args)


QUICK_RESERVE = 1  # pool processes heavy work leaves to quick work
LANES = ("heavy", "quick")


class InteractivePool:
    """A lazily started process pool with admission by lane, a time limit per call, self-healing and a report
    cache. ``workers`` processes at most: heavy work gets ``workers - QUICK_RESERVE`` of them."""

    def __init__(self, workers: int = 3, cache_size: int = 32):
        self.workers = max(workers, QUICK_RESERVE + 1)
        self.cache_size = cache_size
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._busy = {lane: 0 for lane in LANES}
        self._cache: OrderedDict[str, str] = OrderedDict()

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
                )
            return self._pool

    def _admit(self, lane: str) -> None:
        with self._lock:
            heavy_cap = self.workers - QUICK_RESERVE
            if lane == "heavy" and self._busy["heavy"] >= heavy_cap:
                raise InteractiveBusy(f"all {heavy_cap} worker processes for designs, reports and validations are busy")
            if sum(self._busy.values()) >= self.workers:
                raise InteractiveBusy(f"all {self.workers} interactive worker processes are busy; retry shortly")
            self._busy[lane] += 1

    def _release(self, lane: str) -> None:
        with self._lock:
            self._busy[lane] -= 1

    async def run(self, fn, *args: Any, timeout_s: float = 120.0, lane: str = "heavy") -> Any:
        """``fn(*args)`` in the pool (module docstring); ``lane`` "quick" for work of milliseconds.

        Raises:
            InteractiveBusy: every process busy, or the pool broke again after a rebuild (503).
            InteractiveTimeout: the work ran longer than ``timeout_s`` (503; the pool is restarted).
        """
        self._admit(lane)
        try:
            for attempt in range(2):
                try:
                    future = self._executor().submit(fn, *args)
                    return await asyncio.wait_for(asyncio.wrap_future(future), timeout_s)
                except BrokenProcessPool:
                    self.close()  # a worker died (OOM killer, SIGKILL): the next attempt starts a fresh pool
                    if attempt:
                        raise InteractiveBusy("the interactive worker process died twice; retry", 30) from None
                except TimeoutError:
                    self.close()
                    raise InteractiveTimeout(f"the work did not finish within {timeout_s:g} s") from None
        finally:
            self._release(lane)

    async def report(
        self, result: str, previous: str | None, context: dict[str, Any] | None = None, timeout_s: float = 120.0
    ) -> str:
        """The rendered report of a stored Result (its JSON text; the previous one's too), from the cache when its
        inputs are unchanged. The key hashes the texts as stored (hashlib works without the GIL): no JSON call
        on a Result of ~600 bytes a sample here."""
        digest = hashlib.sha256()
        for part in (result, previous or "", json.dumps(context, sort_keys=True, default=str)):
            digest.update(part.encode())
            digest.update(b"\0")
        key = digest.hexdigest()
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        html = await self.run(render_report_document, result, previous, context, timeout_s=timeout_s)
        self._cache[key] = html
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return html

    def close(self) -> None:
        """Stop the pool's processes (a new pool starts on the next call)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            for process in list(getattr(pool, "_processes", {}).values()):
                process.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
