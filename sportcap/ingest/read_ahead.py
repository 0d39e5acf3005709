"""Read frames ahead in a thread, so decoding the next ones overlaps the work on this one.

Decompressing and decoding a sweep (zstd, numpy) releases the GIL, and the pipeline's other stages
leave a core idle part of the time (numpy's single-threaded stages, torch's serial sections), so
the reader's work mostly comes for free. The queue is bounded: memory holds `depth` frames ahead
however long the log. Items come out in the order the iterable yields them, so the results are
those of reading in the main thread; an exception raised while reading is raised in the consumer,
at the point in the stream where it happened.

A hand-written thread and queue: the standard library has no bounded, ordered, closable prefetch
for a generator (concurrent.futures maps over known inputs, not a stream).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")
_END = object()


class ReadAhead(Generic[T]):
    """Iterate `source` in a daemon thread, up to `depth` items ahead. busy_s: the seconds the
    thread spent producing items (the reading's own cost, which the consumer no longer waits for).
    Use as a context manager, or call close(), so that a consumer that stops early stops the
    thread and the source's generator is closed (its files with it)."""

    def __init__(self, source: Iterable[T], depth: int = 4):
        if depth < 1:
            raise ValueError("read-ahead depth must be >= 1")
        self.busy_s = 0.0
        self._queue: queue.Queue = queue.Queue(depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(iter(source),), name="sportcap-read-ahead", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self, it: Iterator[T]) -> None:
        try:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                try:
                    item = next(it)
                except StopIteration:
                    break
                finally:
                    self.busy_s += time.perf_counter() - t0
                if not self._put((item, None)):
                    break
        except BaseException as e:  # handed to the consumer, raised where the stream broke
            self._put((_END, e))
            return
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()
        self._put((_END, None))

    def __iter__(self) -> Iterator[T]:
        while True:
            item, error = self._queue.get()
            if item is _END:
                self._thread.join()
                if error is not None:
                    raise error
                return
            yield item

    def close(self) -> None:
        self._stop.set()
        self._thread.join()

    def __enter__(self) -> ReadAhead[T]:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
