import numpy as np
import pytest

from rtvla.core.buffer import ActionBuffer, StaleTickError
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Contribution


def test_grid_maps_ticks_and_times():
    grid = TickGrid(t0=10.0, rate_hz=50.0)
    assert grid.due(0) == 10.0
    assert grid.due(5) == pytest.approx(10.1)
    # An observation stamped exactly at a tick belongs before it: its chunk starts next tick.
    assert grid.first_tick_after(grid.due(3)) == 4
    assert grid.first_tick_after(grid.due(3) + 1e-6) == 4
    assert grid.first_tick_after(grid.due(3) - 1e-6) == 3
    assert grid.first_tick_at_or_after(grid.due(3)) == 3
    assert grid.first_tick_at_or_after(grid.due(3) + 1e-6) == 4
    assert grid.latest_due(grid.due(7) + 0.001) == 7
    # Before t0 ticks are negative, the mapping stays consistent.
    assert grid.first_tick_after(9.99) == 0


def test_grid_rounding_at_many_ticks():
    grid = TickGrid(0.0, 30.0)
    for k in range(0, 100000, 997):
        assert grid.first_tick_at_or_after(grid.due(k)) == k
        assert grid.first_tick_after(grid.due(k)) == k + 1


def _prov(i):
    return (Contribution(0, i, 1.0),)


def test_buffer_take_drops_older_and_refuses_stale_ticks():
    buf = ActionBuffer(2)
    for k in range(5):
        buf.put(k, np.full(2, k), _prov(k))
    entry = buf.take(2)
    assert entry is not None and entry.tick == 2 and entry.value[0] == 2
    assert buf.ticks() == [3, 4]  # 0 and 1 passed unpublished: gone for good
    with pytest.raises(StaleTickError):
        buf.put(2, np.zeros(2), _prov(0))
    with pytest.raises(StaleTickError):
        buf.take(1)
    assert buf.take(3).value[0] == 3
    assert buf.take(10) is None  # nothing held: the publisher must hold
    assert len(buf) == 0


def test_buffer_checks_shape_and_first_writable_tick():
    buf = ActionBuffer(3)
    with pytest.raises(ValueError, match="shape"):
        buf.put(0, np.zeros(2), _prov(0))
    assert buf.first_writable_tick(7) == 7
    buf.take(9)
    assert buf.first_writable_tick(7) == 10
    buf.put(12, np.ones(3), _prov(0))
    buf.put(13, np.ones(3), _prov(1))
    buf.clear_from(13)
    assert buf.ticks() == [12]
