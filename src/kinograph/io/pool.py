"""Worker processes that stop with their parent: one pool helper for every parallel stage
(rendering a dataset, evaluating demos, the sway bench)."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager


def _worker_init() -> None:
    # a forked worker inherits the CLI's SIGTERM handler (kinograph.cli.Terminated); a worker
    # asked to stop just stops
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def process_pool(workers: int, start: str | None = "spawn") -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``workers`` processes (``start``: multiprocessing start method,
    None = the platform's default). Leaving the block normally waits for the jobs; leaving it by an
    exception (an error, Ctrl-C, SIGTERM) cancels the queued jobs and terminates the running
    workers instead of finishing the whole queue first."""
    import multiprocessing as mp

    ctx = mp.get_context(start) if start else None
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    try:
        yield ex
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        for p in list((getattr(ex, "_processes", None) or {}).values()):  # no public way to stop them
            p.terminate()
        raise
    ex.shutdown(wait=True)
