"""Populated result arrays (sim/memory.py)."""

import mmap

import numpy as np
import pytest

from viscobeam_ros.sim import memory


def test_small_arrays_are_plain_numpy():
    a = memory.populated_empty((3, 4))
    assert a.shape == (3, 4) and a.dtype == np.float64 and a.flags.c_contiguous
    assert not isinstance(a.base, mmap.mmap)


@pytest.mark.skipif(not hasattr(mmap, "MAP_POPULATE"), reason="Linux only (MAP_POPULATE)")
def test_large_arrays_are_populated_writable_maps_of_zeros(monkeypatch):
    monkeypatch.setattr(memory, "POPULATE_MIN_BYTES", 1024)
    a = memory.populated_empty((5, 7, 11), np.int64)
    assert a.shape == (5, 7, 11) and a.dtype == np.int64 and a.flags.c_contiguous
    assert a.flags.writeable and not a.any()      # an anonymous map starts as zeros
    a[4, 6, 10] = 7
    assert a.sum() == 7
    view = a[2]
    del a                                         # a view keeps the map alive
    view[:] = 1
    assert view.sum() == 77


def test_a_failed_map_falls_back_to_numpy(monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError("no memory")
    monkeypatch.setattr(memory, "POPULATE_MIN_BYTES", 1024)
    monkeypatch.setattr(memory.mmap, "mmap", refuse)
    a = memory.populated_empty((64, 64))
    assert a.shape == (64, 64) and a.flags.writeable
