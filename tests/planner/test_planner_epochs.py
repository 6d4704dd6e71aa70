"""Epoch gate of the lockstep: boundaries, all UAVs, once per epoch, restarts."""
from __future__ import annotations

import pytest

from hedac_planner.epochs import EpochGate


def test_boundaries_within_tolerance():
    gate = EpochGate(["a"], 0.5)
    assert gate.epoch_of(1.5) == 3
    assert gate.epoch_of(1.5 + 5e-7) == 3
    assert gate.epoch_of(1.5 - 5e-7) == 3
    assert gate.epoch_of(1.5 + 2e-6) is None
    assert gate.epoch_of(1.3) is None
    assert gate.epoch_of(0.1 + 0.2 + 0.2) == 1  # float sums of sim steps still land on it


def test_complete_only_with_all_uavs_and_once():
    gate = EpochGate(["uav0", "uav1"], 1.0)
    assert gate.offer("uav0", 2.0, "p0") is None
    assert gate.offer("uav0", 2.1, "x") is None          # not a boundary
    assert gate.offer("other", 2.0, "x") is None         # not one of ours
    assert gate.unplanned() is None
    assert gate.offer("uav1", 2.0, "p1") == 2
    assert gate.states == {"uav0": "p0", "uav1": "p1"}
    assert gate.unplanned() == 2
    assert gate.offer("uav1", 2.0, "p1b") is None        # a repeat does not complete it again
    gate.mark_planned(2)
    assert gate.unplanned() is None
    assert gate.offer("uav0", 3.0, "q0") is None
    assert gate.offer("uav1", 3.0, "q1") == 3


def test_incomplete_epoch_is_dropped_and_old_stamp_means_restart():
    gate = EpochGate(["uav0", "uav1"], 1.0)
    gate.offer("uav0", 1.0, "a")        # uav1's odometry of epoch 1 never came
    gate.offer("uav0", 2.0, "b")
    assert gate.offer("uav1", 2.0, "c") == 2
    assert gate.states == {"uav0": "b", "uav1": "c"}
    gate.mark_planned(2)
    # Per-topic delivery is in order, so an older stamp means the simulation restarted.
    assert gate.offer("uav1", 1.0, "d") is None
    assert gate.last_complete is None and gate.unplanned() is None
    assert gate.offer("uav0", 1.0, "e") == 1
    assert gate.states == {"uav0": "e", "uav1": "d"}


def test_time_going_back_resets():
    gate = EpochGate(["uav0"], 1.0)
    assert gate.offer("uav0", 5.0, "a") == 5
    gate.mark_planned(5)
    assert gate.offer("uav0", 0.0, "b") == 0
    assert gate.unplanned() == 0


@pytest.mark.parametrize("ids, period", [([], 1.0), (["a", "a"], 1.0), (["a"], 0.0), (["a"], float("nan"))])
def test_bad_setup_raises(ids, period):
    with pytest.raises(ValueError):
        EpochGate(ids, period)


def test_a_state_past_a_boundary_it_is_missing_from_names_that_boundary():
    gate = EpochGate(["uav0", "uav1"], 1.0)
    assert gate.missed_boundary("uav0", 0.0) is None       # the boundary itself
    gate.offer("uav0", 0.0, "a")
    assert gate.missed_boundary("uav0", 0.5) is None       # it has given epoch 0 its state
    assert gate.missed_boundary("uav1", 0.5) == 0.0        # its state of t = 0 can no longer come
    assert gate.offer("uav1", 0.0, "b") == 0
    assert gate.missed_boundary("uav1", 0.7) is None       # epoch 1 is not due yet
    assert gate.missed_boundary("uav1", 1.3) == 1.0        # e.g. poses every 0.3 s: none at 1.0
    assert gate.missed_boundary("other", 1.3) is None      # not one of ours
