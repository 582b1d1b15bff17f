"""Guide signs (docs/model.md §7): display rule, counts, once-only decisions, records;
policies and count rules as registered strategies (docs/model.md §11)."""
import math

import numpy as np
import pytest

from evac import columns as C
from evac.model.geometry import Rect, Route, Sign
from evac.model.params import ParameterError
from evac.model.registry import Registry
from evac.model.signs import BOTH, SignSystem, display_rule, route_counts
from evac.model.strategies import COUNT_RULES, POLICIES, AdaptiveSign, SignPolicy, StaticSign

# Crossroad of the paper's §3.3: main passage 13 m x 3 m (y in [0, 3]), sub-passage
# 2.5 m wide centred at x = 6.5, arms 3.5 m above (exit "1") and below (exit "2").
AREA = Rect(5.25, 7.75, 0.0, 3.0)
UP = Rect(5.25, 7.75, 3.0, 6.5)
LOW = Rect(5.25, 7.75, -3.5, 0.0)
SIGN = Sign("S", AREA, (Route("1", UP), Route("2", LOW)))
EXITS = ["1", "2"]
EXIT_XY = np.array([[6.5, 6.5], [6.5, -3.5]])

IN_UP = (6.5, 5.0)
IN_LOW = (6.5, -2.0)
AREA_NEAR_UP = (6.5, 2.0)     # nearer exit "1"
AREA_NEAR_LOW = (6.5, 1.0)    # nearer exit "2"
OUTSIDE = (1.0, 1.5)          # main passage, left of the crossroad


def dist_of(xy):
    """Straight-line distances (N, 2) to the exits (the geodesic in these tests)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.linalg.norm(xy[:, None, :] - EXIT_XY[None], axis=2)


def system(n, policy="B", threshold=1.0, count="in_arm", compliance=1.0, seed=0,
           signs=(SIGN,), exits=EXITS):
    return SignSystem(signs, exits, policy, threshold, count, compliance,
                      np.random.default_rng(seed), n)


def step(ss, t, xy, alive=None):
    xy = np.asarray(xy, dtype=float)
    alive = np.ones(len(xy), bool) if alive is None else np.asarray(alive)
    return ss.update(t, xy, alive, dist_of(xy))


# ---------------------------------------------------------------- display rule
@pytest.mark.parametrize("counts, T, expected", [
    ((0, 0), 1, BOTH),        # both below
    ((1, 1), 1, BOTH),        # equal to T is not exceeding
    ((1, 0), 1, BOTH),
    ((2, 1), 1, 1),           # route 0 exceeds -> show route 1
    ((0, 5), 1, 0),           # route 1 exceeds -> show route 0
    ((17, 16), 16, 1),
    ((16, 17), 16, 0),
    ((3, 2), 1, 1),           # both exceed -> the emptier
    ((2, 7), 1, 0),
    ((4, 4), 1, BOTH),        # both exceed, tie -> both
    ((1, 0), 0, 1),           # T = 0: any evacuee exceeds
    ((10**9, 0), math.inf, BOTH),   # static sign never switches
    ((10**9, 10**9 + 1), math.inf, BOTH),
])
def test_display_rule_table(counts, T, expected):
    d = display_rule(np.array(counts), T)
    assert d.shape == ()
    assert int(d) == expected


def test_display_rule_many_signs():
    counts = np.array([[0, 0], [2, 1], [1, 2], [3, 2], [2, 2]])
    np.testing.assert_array_equal(display_rule(counts, 1), [BOTH, 1, 0, 1, BOTH])
    np.testing.assert_array_equal(display_rule(counts, math.inf), [BOTH] * 5)
    with pytest.raises(ValueError):
        display_rule(np.array([1, 2, 3]), 1)


# ---------------------------------------------------------------- counts
def test_route_counts_by_hand():
    # agent: position, target exit index, decided at sign (-1 none), alive
    agents = [
        ("a", IN_UP, 0, 0, True),
        ("b", (6.0, 4.0), 0, -1, True),       # in upper arm, undecided
        ("c", AREA_NEAR_UP, 0, 0, True),      # area, committed to "1" here
        ("d", AREA_NEAR_LOW, 1, 0, True),     # area, committed to "2"
        ("e", (6.0, 1.5), 0, -1, True),       # area, undecided (heads for 0)
        ("f", IN_LOW, 1, 0, True),            # lower arm
        ("g", (7.0, 5.5), 0, 0, False),       # upper arm but out (dead)
        ("h", OUTSIDE, 0, 0, True),           # decided here, now outside
        ("i", (6.5, 3.0), 0, 0, True),        # on the area/arm boundary: once
        ("j", (7.0, 2.5), 0, 1, True),        # area, committed to "1" at sign 1
    ]
    xy = np.array([a[1] for a in agents], float)
    target = np.array([a[2] for a in agents])
    by = np.array([a[3] for a in agents])
    alive = np.array([a[4] for a in agents])
    ex = np.array([0, 1])
    # in_arm: upper a, b, i; lower f
    np.testing.assert_array_equal(
        route_counts("in_arm", xy, alive, SIGN, target, by, 0, ex), [3, 1])
    # route: in_arm + committed in area: upper + c, j; lower + d
    np.testing.assert_array_equal(
        route_counts("route", xy, alive, SIGN, target, by, 0, ex), [5, 2])
    # assigned: alive and decided at sign 0: to "1" a, c, h, i; to "2" d, f
    np.testing.assert_array_equal(
        route_counts("assigned", xy, alive, SIGN, target, by, 0, ex), [4, 2])
    # the same agents seen as decided at sign 1: only j
    np.testing.assert_array_equal(
        route_counts("assigned", xy, alive, SIGN, target, by, 1, ex), [1, 0])
    with pytest.raises(ParameterError, match="'count' must be one of in_arm, route, assigned; got 'nope'"):
        route_counts("nope", xy, alive, SIGN, target, by, 0, ex)


# ---------------------------------------------------------------- decisions
def test_threshold_one_redirects_third_evacuee():
    """Two in the upper arm (> T = 1): an entrant nearer to exit 1 is sent to 2."""
    ss = system(3, threshold=1.0)
    xy = np.array([IN_UP, (6.0, 4.5), OUTSIDE])
    tgt = step(ss, 0.0, xy)
    np.testing.assert_array_equal(tgt, [0, 0, 0])   # undecided -> nearest ("1")
    assert int(ss.display[0]) == 1                   # only the lower direction
    xy[2] = AREA_NEAR_UP
    assert dist_of(xy)[2, 0] < dist_of(xy)[2, 1]
    tgt = step(ss, 0.1, xy)
    assert tgt[2] == 1
    cols = ss.agent_columns()
    assert list(cols[C.FIRST_SIGN]) == ["", "", "S"]
    np.testing.assert_array_equal(cols[C.REDIRECTED], [0, 0, 1])
    ev = ss.events_frame()
    assert list(ev.columns) == [C.T, C.SIGN, C.DISPLAY, "count_1", "count_2"]
    assert len(ev) == 1                                # initial display only
    assert ev.iloc[0][C.DISPLAY] == "2"
    assert ev.iloc[0]["count_1"] == 2 and ev.iloc[0]["count_2"] == 0
    s = ss.summary()["signs"]["S"]
    assert s["redirected"] == 1 and s["decided"] == 1 and s["switches"] == 0
    assert s["routes"]["1"]["max"] == 2
    assert s["routes"]["1"]["share_above_threshold"] == 1.0
    assert s["routes"]["2"]["histogram"] == [2]


def test_same_entrant_goes_to_nearer_when_below_threshold():
    ss = system(2, threshold=1.0)
    tgt = step(ss, 0.0, [IN_UP, AREA_NEAR_UP])       # upper count 1 = T: not exceeding
    np.testing.assert_array_equal(tgt, [0, 0])
    assert int(ss.display[0]) == BOTH
    assert ss.agent_columns()[C.REDIRECTED][1] == 0


def test_decision_once_and_kept_after_leaving_and_reentering():
    ss = system(4, threshold=1.0)
    # two in the lower arm -> sign shows only "1"; evacuee 2 enters, nearer to "2"
    xy = np.array([IN_LOW, (6.0, -1.0), AREA_NEAR_LOW, OUTSIDE])
    tgt = step(ss, 0.0, xy)
    assert int(ss.display[0]) == 0
    assert tgt[2] == 0                                 # sent up, against its nearer exit
    # the lower arm empties (evacuated): display back to both
    alive = np.array([False, False, True, True])
    xy[2] = OUTSIDE                                    # pushed out of the area ...
    tgt = step(ss, 1.0, xy, alive)
    assert int(ss.display[0]) == BOTH and tgt[2] == 0
    xy[2] = AREA_NEAR_LOW                              # ... and back in
    tgt = step(ss, 2.0, xy, alive)
    assert tgt[2] == 0 and ss.decided_at[2] == 0
    # evacuee 3 enters now (display both): it takes its nearer exit "2"
    xy[3] = AREA_NEAR_LOW
    tgt = step(ss, 3.0, xy, alive)
    assert tgt[3] == 1
    np.testing.assert_array_equal(ss.agent_columns()[C.REDIRECTED], [0, 0, 1, 0])
    ev = ss.events_frame()
    assert list(ev[C.DISPLAY]) == ["1", "both"]
    assert list(ev[C.T]) == [0.0, 1.0]
    s = ss.summary()["signs"]["S"]
    assert s["switches"] == 1
    assert s["steps_showing"] == {"1": 1, "2": 0, "both": 3}
    assert s["routes"]["2"]["histogram"] == [3, 0, 1]
    assert s["routes"]["2"]["mean"] == pytest.approx(0.5)


def test_undecided_follow_nearest_and_second_sign_does_not_redecide():
    area2 = Rect(15.25, 17.75, 0.0, 3.0)
    sign2 = Sign("S2", area2, (Route("3", Rect(15.25, 17.75, 3, 6.5)),
                               Route("4", Rect(15.25, 17.75, -3.5, 0))))
    ss = SignSystem((SIGN, sign2), ["1", "2", "3", "4"], "B", 1.0, "in_arm", 1.0,
                    np.random.default_rng(0), 1)
    alive = np.ones(1, bool)
    xy = np.array([OUTSIDE])
    assert ss.update(0.0, xy, alive, np.array([[5.0, 6.0, 3.0, 4.0]]))[0] == 2
    assert ss.update(0.1, xy, alive, np.array([[5.0, 6.0, 7.0, 4.0]]))[0] == 3
    xy = np.array([AREA_NEAR_LOW])
    assert ss.update(0.2, xy, alive, np.array([[2.0, 1.0, 9.0, 9.0]]))[0] == 1
    xy = np.array([(16.5, 1.0)])                       # now in sign 2's area
    assert ss.update(0.3, xy, alive, np.array([[9.0, 9.0, 1.0, 0.5]]))[0] == 1
    assert list(ss.agent_columns()[C.FIRST_SIGN]) == ["S"]
    ev = ss.events_frame()
    assert list(ev[C.SIGN]) == ["S", "S2"]
    assert list(ev.columns) == [C.T, C.SIGN, C.DISPLAY] + [f"count_{e}" for e in "1234"]
    assert ev["count_3"].isna().tolist() == [True, False]


def _crowd_entering(n):
    """n evacuees entering the area all nearer to "1", and 2 in the upper arm."""
    xy = np.column_stack([np.linspace(5.5, 7.5, n), np.full(n, 2.2)])
    return np.vstack([[IN_UP, (6.0, 4.5)], xy])


@pytest.mark.parametrize("compliance, sent_down", [(0.0, 0), (1.0, 40)])
def test_compliance_extremes(compliance, sent_down):
    xy = _crowd_entering(40)
    ss = system(len(xy), threshold=1.0, compliance=compliance)
    tgt = step(ss, 0.0, xy)
    assert int(ss.display[0]) == 1
    assert np.count_nonzero(tgt[2:] == 1) == sent_down
    assert ss.agent_columns()[C.REDIRECTED].sum() == sent_down
    assert ss.summary()["compliers"] == (0 if compliance == 0 else len(xy))


def test_compliance_draws_are_documented_stream():
    n = 42
    xy = _crowd_entering(n - 2)
    rng = np.random.default_rng(7)
    ss = SignSystem((SIGN,), EXITS, "B", 1.0, "in_arm", 0.5, rng, n)
    ref = np.random.default_rng(7)
    u = ref.random(n)
    np.testing.assert_array_equal(ss.complier, u < 0.5)
    assert rng.random() == ref.random()                # exactly n draws consumed
    tgt = step(ss, 0.0, xy)
    np.testing.assert_array_equal(tgt[2:] == 1, (u < 0.5)[2:])
    # compliance 1 consumes the same n draws
    rng1 = np.random.default_rng(7)
    SignSystem((SIGN,), EXITS, "B", 1.0, "in_arm", 1.0, rng1, n)
    assert rng1.random() == np.random.default_rng(7).random(n + 1)[n]


def test_policy_a_is_infinite_threshold():
    xy = _crowd_entering(10)
    ss = system(len(xy), policy="A", threshold=1.0)
    tgt = step(ss, 0.0, xy)
    assert ss.threshold == math.inf and int(ss.display[0]) == BOTH
    np.testing.assert_array_equal(tgt, 0)
    assert ss.summary()["threshold"] is None
    assert ss.summary()["signs"]["S"]["routes"]["1"]["share_above_threshold"] == 0.0


def test_route_rule_in_system_counts_committed_in_area():
    # one in the upper arm plus one committed to "1" standing in the area: 2 > 1
    ss = system(3, threshold=1.0, count="route")
    xy = np.array([IN_UP, AREA_NEAR_UP, OUTSIDE])
    step(ss, 0.0, xy)                                  # evacuee 1 decides for "1"
    assert list(ss.counts[0]) == [1, 0]                # counted before its decision
    step(ss, 0.1, xy)
    assert list(ss.counts[0]) == [2, 0] and int(ss.display[0]) == 1
    xy[2] = AREA_NEAR_UP
    assert step(ss, 0.2, xy)[2] == 1


def test_bad_inputs():
    with pytest.raises(ParameterError, match=f"'policy' must be one of {', '.join(POLICIES.names())}; got 'Z'"):
        system(1, policy="Z")
    with pytest.raises(ParameterError, match="'count' must be one of in_arm, route, assigned; got 'nope'"):
        system(1, count="nope")
    with pytest.raises(ValueError):
        system(1, exits=["1", "3"])
    with pytest.raises(ValueError):
        step(system(2), 0.0, [IN_UP])                  # wrong N


def test_large_crowd_is_consistent():
    n = 25_000
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(0, 13, n), rng.uniform(-3.5, 6.5, n)])
    ss = system(n, threshold=16.0, count="route", compliance=0.8)
    alive = np.ones(n, bool)
    dist = dist_of(xy)
    for k in range(5):
        tgt = ss.update(0.01 * k, xy, alive, dist)
    in_area = AREA.contains(xy)
    assert np.all(ss.decided_at[in_area] == 0) and np.all(ss.decided_at[~in_area] == -1)
    np.testing.assert_array_equal(tgt[~in_area], np.argmin(dist[~in_area], axis=1))


# ---------------------------------------------------------------- strategies (docs/model.md §11)
def test_registries_name_the_strategies():
    assert POLICIES.names()[:5] == ("A", "B", "C", "O", "J")      # the paper's two, then C, O, J (§7)
    assert POLICIES.get("A") is StaticSign and POLICIES.get("B") is AdaptiveSign
    assert COUNT_RULES.names() == ("in_arm", "route", "assigned")
    assert "B" in POLICIES and "Z" not in POLICIES and None not in POLICIES
    with pytest.raises(ParameterError) as e:
        POLICIES.get("Z", "run options")
    assert str(e.value) == (f"run options: 'policy' must be one of {', '.join(POLICIES.names())}; got 'Z' "
                            f"(unknown sign policy)")


def test_policy_classes_display_as_the_rule():
    """Policy B's display is display_rule's; policy A shows both at any count and ignores T."""
    counts = np.array([[0, 0], [2, 1], [1, 2], [3, 2], [2, 2], [10**6, 0]])
    np.testing.assert_array_equal(AdaptiveSign(1.0).display(counts), display_rule(counts, 1.0))
    np.testing.assert_array_equal(AdaptiveSign(1.0).display(counts), [BOTH, 1, 0, 1, BOTH, 1])
    a = StaticSign(1.0)
    assert a.threshold == math.inf
    np.testing.assert_array_equal(a.display(counts), [BOTH] * 6)


def test_registry_refuses_a_second_class_by_the_same_name_and_a_nameless_one():
    reg = Registry("thing", "test thing")

    @reg.register
    class One:
        name = "one"
    with pytest.raises(ValueError, match="already registered"):
        @reg.register
        class Other:
            name = "one"
    with pytest.raises(TypeError, match="'name'"):
        reg.register(type("Nameless", (), {}))
    assert reg.register(One) is One and reg.names() == ("one",)
    reg.unregister("one")
    assert reg.names() == ()


class HigherRoute(SignPolicy):
    """Toy policy: always shows the route with the higher index (route 1), whatever the counts."""

    name = "toy_higher"
    uses_threshold = False

    def display(self, counts):
        return np.ones(len(counts), dtype=int)


@pytest.fixture
def toy_policy():
    POLICIES.register(HigherRoute)
    yield HigherRoute
    POLICIES.unregister(HigherRoute.name)


def test_a_new_policy_is_one_registered_class(toy_policy):
    """Registered, the toy policy runs through the SignSystem by its name: the display shows
    route 1 from the first step, every complier entering the area follows it, even those
    nearer exit "1" and with no one on either route."""
    xy = np.array([AREA_NEAR_UP, AREA_NEAR_LOW, OUTSIDE])
    ss = system(len(xy), policy="toy_higher", threshold=5.0)
    assert ss.policy == "toy_higher" and ss.threshold == math.inf
    tgt = step(ss, 0.0, xy)
    assert list(ss.counts[0]) == [0, 0] and int(ss.display[0]) == 1
    np.testing.assert_array_equal(tgt, [1, 1, 0])                # the outsider: nearest exit
    np.testing.assert_array_equal(ss.agent_columns()[C.REDIRECTED], [1, 0, 0])
    assert list(ss.events_frame()[C.DISPLAY]) == ["2"]
    s = ss.summary()
    assert s["policy"] == "toy_higher" and s["threshold"] is None
    assert s["signs"]["S"]["steps_showing"] == {"1": 0, "2": 1, "both": 0}


def test_unregistered_toy_policy_is_unknown_again(toy_policy):
    POLICIES.unregister(toy_policy.name)
    with pytest.raises(ParameterError, match=f"must be one of {', '.join(POLICIES.names())}; got 'toy_higher'"):
        system(1, policy="toy_higher")
    POLICIES.register(toy_policy)                                # for the fixture's teardown
