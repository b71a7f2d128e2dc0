"""The registration gate and the motion confirmation (``bevloc.fusion.gate``) on their own."""

import math

import numpy as np

from bevloc.fusion.gate import HeldRegistration, MahalanobisGate, MotionConfirmation


def test_distance_is_the_mahalanobis_square():
    s = np.array([[4.0, 0.0], [0.0, 1.0]])
    assert MahalanobisGate.distance2(np.array([2.0, 1.0]), s) == 2.0


def test_gate_refuses_far_registrations_until_the_reset():
    gate = MahalanobisGate(threshold=9.0, reset_after=3)
    assert gate.admit(8.9) and gate.consecutive == 0
    assert [gate.admit(20.0) for _ in range(3)] == [False, False, False]
    assert gate.consecutive == 3
    assert gate.admit(20.0) and gate.consecutive == 0  # the 4th in a row is admitted
    assert not gate.admit(20.0)
    assert gate.admit(1.0) and gate.consecutive == 0  # a close one resets the count


def test_gate_without_reset_or_threshold():
    never = MahalanobisGate(threshold=9.0, reset_after=0)
    assert not any(never.admit(10.0) for _ in range(100))
    assert all(MahalanobisGate(threshold=None, reset_after=3).admit(d2) for d2 in (0.0, 1e9, math.inf))


def _held(key, z, record, cov=0.25):
    return HeldRegistration(key, np.asarray(z, float), np.eye(2) * cov, 0.0, None, record)


def test_confirmation_needs_travel_and_agreement_on_the_displacement():
    """Keyframe k at odometry (k, 0), travel k m; the world is the odometry rotated by 90 deg."""
    travel = [float(k) for k in range(40)]
    odom = [np.array([float(k), 0.0, 0.0]) for k in range(40)]
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    c = MotionConfirmation(travel_m=5.0, max_travel_m=20.0, threshold=5.99, odom_drift=0.1)
    first = _held(0, [100.0, 100.0], 0)
    assert c.agreeing(first, travel, odom, rot) == []
    c.hold(first)
    assert c.agreeing(_held(3, [100.0, 103.0], 1), travel, odom, rot) == []  # too little travel
    assert c.agreeing(_held(8, [108.0, 100.0], 2), travel, odom, rot) == []  # moved the wrong way
    assert c.agreeing(_held(8, [100.0, 108.0], 3), travel, odom, rot) == [first]  # as odometry says, rotated
    stuck = _held(10, [100.0, 100.0], 4)  # stayed on one place while the robot drove 10 m
    assert c.agreeing(stuck, travel, odom, rot) == []
    assert c.pending() == 1 and c.n_unconfirmed == 0


def test_confirmation_drops_and_counts_registrations_too_far_back():
    travel = [float(k) for k in range(40)]
    odom = [np.array([float(k), 0.0, 0.0]) for k in range(40)]
    c = MotionConfirmation(travel_m=5.0, max_travel_m=20.0, threshold=5.99, odom_drift=0.1)
    old, done = _held(0, [0.0, 0.0], 0), _held(1, [1.0, 0.0], 1)
    done.confirmed = True
    c.hold(old)
    c.hold(done)
    assert c.agreeing(_held(30, [30.0, 0.0], 2), travel, odom, np.eye(2)) == []
    assert c.held == [] and c.n_unconfirmed == 1  # only the unconfirmed one counts
