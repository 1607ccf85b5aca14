"""Work that answers a request but must not run on the request threads: pose-set design, report rendering.

Both are CPU-bound (numpy; matplotlib, which is not thread-safe) and would hold
the GIL long enough to stall every other request of the API process. They run
in a small process pool of their own (spawned on first use, stopped with the
app), awaited without blocking the event loop. Rendered reports are cached by
the content of their inputs: a stored result only changes when a validation is
added, which changes its content.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import multiprocessing
import threading
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from app.jobs.runner import init_worker


class InteractiveTimeout(Exception):
    """The work did not finish within its time limit."""


def render_report_document(
    result: dict[str, Any], previous: dict[str, Any] | None, context: dict[str, Any] | None = None
) -> str:
    """HTML report of a stored Result document (and the previous one), in a pool process."""
    from app.services import report_html
    from factors.result import CalibrationResult

    return report_html(
        CalibrationResult.from_dict(result, "result"),
        None if previous is None else CalibrationResult.from_dict(previous, "previous"),
        context,
    )


def design_document(geometry: dict[str, Any], noise: dict[str, Any] | None, request: dict[str, Any]) -> dict:
    """A pose-set design for a stored geometry, in a pool process (see :func:`app.services.design`)."""
    from app.services import design
    from kinematics.geometry import Geometry, workspace_for
    from kinematics.session import Noise
    from kinematics.simulate import noise_for_level

    model = Geometry.from_dict(geometry, "geometry")
    sigma = Noise.from_dict(noise) if noise else noise_for_level("mid", 3)
    return design(model, workspace_for(model), sigma, **request)


class InteractivePool:
    """A lazily started process pool with a time limit per call and a small report cache."""

    def __init__(self, workers: int = 1, cache_size: int = 32):
        self.workers = workers
        self.cache_size = cache_size
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._cache: OrderedDict[str, str] = OrderedDict()

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
                )
            return self._pool

    async def run(self, fn, *args: Any, timeout_s: float = 120.0) -> Any:
        """``fn(*args)`` in the pool; raises InteractiveTimeout after ``timeout_s`` (the pool is then restarted)."""
        future = self._executor().submit(fn, *args)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), timeout_s)
        except TimeoutError:
            self.close()
            raise InteractiveTimeout(f"the work did not finish within {timeout_s:g} s") from None

    async def report(
        self,
        result: dict[str, Any],
        previous: dict[str, Any] | None,
        context: dict[str, Any] | None = None,
        timeout_s: float = 120.0,
    ) -> str:
        """The rendered report of a Result document, from the cache when its inputs are unchanged."""
        key = hashlib.sha256(json.dumps([result, previous, context], sort_keys=True, default=str).encode()).hexdigest()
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
