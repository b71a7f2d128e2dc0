"""The package's public surface: the native module loads, errors map, threads are settable."""

import pytest

import bevloc
from bevloc import errors


def test_native_module_loads():
    assert bevloc.__version__ == bevloc._core.__version__


def test_thread_count_roundtrip():
    before = bevloc.get_num_threads()
    try:
        bevloc.set_num_threads(1)
        assert bevloc.get_num_threads() == 1
    finally:
        bevloc.set_num_threads(max(1, before))


def test_bad_thread_count_is_a_typed_error():
    with pytest.raises(errors.InvalidValueError, match="n: thread count must be >= 1"):
        bevloc.set_num_threads(0)
    with pytest.raises(ValueError):  # also a ValueError for generic handlers
        bevloc.set_num_threads(-3)


def test_error_hierarchy():
    assert issubclass(errors.ShapeError, ValueError)
    assert issubclass(errors.DtypeError, TypeError)
    assert issubclass(errors.TopicNotFoundError, errors.BagError)
    assert str(errors.TopicNotFoundError("no /x; topics: /a")) == "no /x; topics: /a"
