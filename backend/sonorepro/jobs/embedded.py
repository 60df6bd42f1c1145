"""The embedded worker: one thread in the server process that polls the jobs table (the default set-up)."""

from __future__ import annotations

import logging
import threading

from sonorepro.jobs.core import JobRuntime, claim, new_worker_id, reap_stale, run_claimed

log = logging.getLogger(__name__)


class EmbeddedWorker:
    """Runs queued jobs one at a time in a background thread; :meth:`wake` makes it look at once."""

    def __init__(self, runtime: JobRuntime, *, poll_s: float = 0.5) -> None:
        self.runtime = runtime
        self.poll_s = poll_s
        self.worker_id = new_worker_id("embedded")
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._loop, name="sonorepro-embedded-worker", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        self._wake.set()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop after the running job (if any) ends; a job still running past ``timeout_s`` is left to the reaper."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                reap_stale(self.runtime)
                job = claim(self.runtime.sessions, self.worker_id)
                if job is not None:
                    run_claimed(self.runtime, job, self.worker_id)
                    continue
            except Exception:  # the database went away for a moment: log, wait a poll, try again
                log.exception("embedded worker iteration failed")
            self._wake.wait(self.poll_s)
            self._wake.clear()
