"""Reading ahead: a bag's frames read and decoded in a background thread while the caller works on
the previous ones.

Decoding (JPEG, 16-bit PNG depth, message deserialisation) is a few milliseconds a frame, and the
image codecs release the GIL, so on a 2-core machine most of it overlaps the localizer's work
instead of adding to it. ``Prefetch`` keeps the source's order and its errors: an exception the
source raises comes out of ``next`` after the items read before it, as it would without the
thread. At most ``depth`` items wait in memory, and ``limit`` stops the thread from reading more
than the caller will take (so a reader's counts are what they would be without it).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import Generic, TypeVar

__all__ = ["Prefetch"]

T = TypeVar("T")
_END = object()  # the source is exhausted (or raised: then the error travels with it)


class Prefetch(Generic[T]):
    """``Prefetch(source, depth=2, limit=None)``: iterate ``source`` in a daemon thread, at most
    ``depth`` items ahead and ``limit`` items in all (None: all of them). Use it as an iterator and
    ``close()`` it (or use it as a context manager) when stopping early: the thread stops, and the
    source's ``close()`` (a generator's, which releases its files) runs in that thread."""

    def __init__(self, source: Iterable[T], depth: int = 2, limit: int | None = None) -> None:
        if depth < 1:
            raise ValueError(f"Prefetch: depth must be >= 1, got {depth}")
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._finished = False
        self._thread = threading.Thread(target=self._produce, args=(iter(source), limit), name="bevloc-prefetch", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        """Queue ``item`` unless the consumer closed; False once it has."""
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _produce(self, it: Iterator[T], limit: int | None) -> None:
        error: BaseException | None = None
        try:
            n = 0
            while limit is None or n < limit:
                try:
                    item = next(it)
                except StopIteration:
                    break
                n += 1
                if not self._put((item, None)):
                    return
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
            error = e
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as e:  # noqa: BLE001
                    error = error or e
        self._put((_END, error))

    def __iter__(self) -> Prefetch[T]:
        return self

    def __next__(self) -> T:
        if self._finished:
            raise StopIteration
        item, error = self._queue.get()
        if item is _END:
            self._finished = True
            self._thread.join()
            if error is not None:
                raise error
            raise StopIteration
        return item

    def close(self) -> None:
        """Stop reading ahead and wait for the thread (the items still queued are dropped)."""
        self._finished = True
        self._stop.set()
        while True:  # unblock a producer waiting on a full queue
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        self._thread.join()

    def __enter__(self) -> Prefetch[T]:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
