"""Worker processes that stop with their parent: one pool helper for every parallel stage
(rendering a dataset, evaluating demos, the sway bench)."""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager


def _worker_init() -> None:
    # a forked worker inherits the CLI's SIGTERM handler (kinograph.cli.Terminated): a worker asked
    # to stop just stops. Ctrl-C reaches the whole process group: the parent alone handles it (it
    # stops the workers, then removes the outputs in progress), so a worker does not die halfway
    # through a write with a traceback of its own
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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
        # no public way to stop them: stopped and joined before shutdown(), which forgets them and
        # whose manager thread would race us to reap them
        workers_ = list((getattr(ex, "_processes", None) or {}).values())
        for p in workers_:
            p.terminate()
        # gone before the caller removes what they were writing (polled: a join on a worker the pool
        # is still starting can return at once)
        deadline = time.monotonic() + 10.0
        while any(p.is_alive() for p in workers_) and time.monotonic() < deadline:
            time.sleep(0.02)
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
