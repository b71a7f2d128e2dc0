"""The registration gate, the motion confirmation and the cross-check (``bevloc.fusion.gate``)."""

import math

import numpy as np

from bevloc.fusion.gate import HeldRegistration, InnovationScale, MahalanobisGate, MotionConfirmation, cross_check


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


def test_innovation_scale_is_the_windowed_mean_distance_over_its_expectation():
    s = InnovationScale(window=3, max_scale=10.0)
    assert s.scale() == 1.0  # nothing seen yet: as reported
    for d2 in (1.0, 0.5, 2.0):
        s.add(d2)
    assert s.scale() == 1.0  # calibrated (mean below 2): never shrunk
    for d2 in (12.0, 6.0, 18.0):
        s.add(d2)
    assert s.scale() == 6.0  # the last three only: mean 12 over 2
    s.add(1000.0)
    assert s.scale() == 10.0  # clipped
    off = InnovationScale(window=0, max_scale=10.0)
    off.add(1e6)
    assert off.scale() == 1.0


def test_the_graph_trusts_an_inconsistent_source_less():
    from bevloc.fusion import FusionConfig
    from bevloc.fusion.graph import FusionGraph
    from bevloc.fusion.initial import WorldFix as Fix
    from bevloc.types import Registration

    def run(window: int) -> tuple[FusionGraph, list]:
        g = FusionGraph(FusionConfig(gps_mode="first", innovation_window=window, robust_kernel=None, gate_probability=None))
        rng = np.random.default_rng(1)
        out = []
        for k in range(60):
            t = 0.1 * k
            g.add_frame(t, np.array([t, 0.0, 0.0]), gps=Fix(0.0, np.array([0.0, 0.0]), np.eye(2) * 0.01) if k == 0 else None)
            if k % 2:  # "good" tells the truth; "bad" claims 0.1 m but is 3 m off at random
                g.add_registration(Registration(t, t + rng.normal(0, 0.1), rng.normal(0, 0.1), 0.0, np.eye(2) * 0.01, None, 1.0, True), "good", 0.0)
                g.add_registration(Registration(t, t + rng.normal(0, 3), rng.normal(0, 3), 0.0, np.eye(2) * 0.01, None, 1.0, True), "bad", 0.0)
                out.append(g.estimate())
        return g, out

    g0, est0 = run(0)
    g1, est1 = run(10)
    def err(est) -> float:  # the truth is x = t, y = 0
        return float(np.sqrt(np.mean([(e.x - e.stamp) ** 2 + e.y**2 for e in est[10:]])))

    assert err(est1) < 0.5 * err(est0)
    scaled = [r.covariance[0] for r in g1.registrations if r.source == "bad"][10:]
    kept = [r.covariance[0] for r in g1.registrations if r.source == "good"][10:]
    assert min(scaled) > 10 * max(kept)  # the factor covariances record the scale (the 0.5 m floor included)


def test_cross_check_refuses_both_of_a_disagreeing_pair_and_nothing_else():
    eye = np.eye(2)
    # a and b 1 m apart under a summed variance of 2 m^2 (d2 0.5) agree; c is 10 m from both (d2 50)
    z = [np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 10.0])]
    out = cross_check(z[:2], [eye, eye], ["a", "b"], threshold=11.62)
    assert out == [None, None]
    out = cross_check(z, [eye, eye, eye], ["a", "b", "c"], threshold=11.62)
    assert out[0].startswith("disagrees with c by 10.0 m") and out[1].startswith("disagrees with c by 10.0 m")
    assert out[2].startswith("disagrees with a by 10.0 m")  # the first pair it fails names the other
    # one the matcher refused takes no part; no threshold: no check
    assert cross_check([z[0], None], [eye, None], ["a", "b"], 11.62) == [None, None]
    assert cross_check(z, [eye] * 3, ["a", "b", "c"], None) == [None, None, None]
    # the distance is under the summed covariances: the same 10 m agree at 100 m^2 each
    assert cross_check([z[0], z[2]], [eye * 100, eye * 100], ["a", "c"], 11.62) == [None, None]


def test_the_graph_keeps_disagreeing_registrations_of_one_frame_out():
    from bevloc.fusion import FusionConfig
    from bevloc.fusion.graph import FusionGraph
    from bevloc.fusion.initial import WorldFix as Fix
    from bevloc.types import Registration

    g = FusionGraph(FusionConfig(gps_mode="first", gate_probability=None))
    g.add_frame(0.0, np.zeros(3), gps=Fix(0.0, np.array([0.0, 0.0]), np.eye(2) * 0.01))
    g.add_frame(0.2, np.array([0.2, 0.0, 0.0]))
    good = Registration(0.2, 0.2, 0.0, 0.0, np.eye(2) * 0.01, None, 1.0, True)
    far = Registration(0.2, 0.2, 6.0, 0.0, np.eye(2) * 0.01, None, 1.0, True)  # 6 m off: d2 ~ 70 with the 0.5 m floors
    refused = Registration.rejected(0.2, np.array([0.2, 0.0]), 0.0, "coverage")
    assert g.cross_check([(good, "classical"), (refused, "dense")]) == [None, None]
    verdict = g.cross_check([(good, "classical"), (far, "dense")])
    assert all(v is not None for v in verdict)
    recs = [g.add_registration(r, s, 0.0, c) for (r, s), c in zip([(good, "classical"), (far, "dense")], verdict)]
    assert [r.accepted for r in recs] == [False, False]
    assert recs[0].reason.startswith("conflict: disagrees with dense by 6.0 m") and recs[0].mahalanobis2 is not None
    assert g.stats()["registration_outcomes"] == {"conflict": 2}
    assert g._gate.consecutive == 0  # not counted as gate refusals
    off = FusionGraph(FusionConfig(gps_mode="first", cross_check_probability=None))
    off.add_frame(0.0, np.zeros(3), gps=Fix(0.0, np.array([0.0, 0.0]), np.eye(2) * 0.01))
    assert off.cross_check([(good, "classical"), (far, "dense")]) == [None, None]
