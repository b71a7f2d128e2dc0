"""Reading ahead (``bevloc.io.prefetch``): the same items in the same order, the source's errors where
they happened, no more read than asked for, and the source closed when the caller stops early."""

from __future__ import annotations

import threading
import time

import pytest

from bevloc.errors import BagError
from bevloc.io.prefetch import Prefetch


def _source(n: int, log: dict, fail_at: int | None = None, delay: float = 0.0):
    try:
        for i in range(n):
            if i == fail_at:
                raise BagError(f"message {i} is truncated")
            log["read"] = log.get("read", 0) + 1
            log["thread"] = threading.current_thread().name
            if delay:
                time.sleep(delay)
            yield i
    finally:
        log["closed"] = True


@pytest.mark.parametrize("depth", [1, 3])
def test_the_items_come_in_order_from_another_thread(depth):
    log: dict = {}
    assert list(Prefetch(_source(50, log), depth=depth)) == list(range(50))
    assert log["closed"] and log["thread"] == "bevloc-prefetch"


def test_an_error_comes_after_the_items_read_before_it():
    log: dict = {}
    it = Prefetch(_source(10, log, fail_at=4))
    got = []
    with pytest.raises(BagError, match="message 4 is truncated"):
        for x in it:
            got.append(x)
    assert got == [0, 1, 2, 3] and log["closed"]
    assert list(it) == []  # finished: no second error, no hang


def test_the_limit_bounds_what_is_read_and_closing_early_stops_the_source():
    log: dict = {}
    assert list(Prefetch(_source(100, log), depth=4, limit=7)) == list(range(7))
    assert log["read"] == 7 and log["closed"]
    log = {}
    with Prefetch(_source(10_000, log, delay=0.001), depth=2) as it:
        assert next(it) == 0
    assert log["closed"] and log["read"] <= 4  # at most the item in hand, the queue and one in flight
    assert not any(t.name == "bevloc-prefetch" and t.is_alive() for t in threading.enumerate())


def test_depth_must_be_positive():
    with pytest.raises(ValueError, match="depth"):
        Prefetch(iter(()), depth=0)
