"""The recorder's drain policy (adbsmc_ros/nodes/recorder_drain.py) on constructed inputs, with a fake clock.

Every expected value follows from the rules as docs/nodes.md writes them (the drain section):

- a topic with a publisher left is done once nothing came for ``drain_quiet`` (counted from the drain's start
  when its last message is older, or none came);
- a topic whose publishers are gone is done once a take ``GONE_GRACE`` (50 ms) after the later of its last
  message and its going found nothing;
- once the steps' topic is gone and settled, its last stamp is the run's last step; a topic still published
  ends as soon as it holds that step without a sequence gap: stamped by its stamp, tagged by its step tag
  (``round(stamp / control_dt)``), an announced topic once its announcer holds it and it holds as many
  messages as were announced; any other topic waits ``drain_quiet``;
- while the steps' topic, its publishers gone, has not settled, no topic ends by ``drain_quiet``;
- topics in ``drain_ignore`` are never waited for; the drain ends "quiet" when nothing is pending, or
  "timeout" at ``drain_timeout`` naming what was pending.

The clock is the ``now`` handed to ``judge``: times are chosen on either side of each threshold by a margin
``EPS`` far above float rounding of the sums involved (1e-9 s against values of order 1e3 s).
"""
from __future__ import annotations

import pytest

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.nodes.recorder_drain import (DONE_GONE, DONE_LAST_STEP, DONE_QUIET, DRAIN_PARAMS, GONE_GRACE,
                                             WAIT_GONE_GRACE, WAIT_QUIET, WAIT_STEPS_SETTLING, DrainPolicy,
                                             DrainRules, TopicView, carries_label, drain_report, label_marks,
                                             parse_announced, report_line)

T0 = 1000.0  # s: the drain's start on the fake monotonic clock
QUIET = 3.5  # s: drain_quiet
TIMEOUT = 30.0  # s: drain_timeout
DT_NS = 1_000_000  # control_dt 1 ms
EPS = 1e-6  # s: margin on either side of a threshold (float sums here are exact to ~1e-13 s)
STEPS = "/joint_states"
LAST_NS = 2_500_000_000  # the steps' last stamp: step 2500
WRENCH, TORQUE = "/mujoco_bridge/disturbance_wrench", "/mujoco_bridge/disturbance_torque"


def policy(**kw) -> DrainPolicy:
    rules = dict(quiet=QUIET, timeout=TIMEOUT, steps_topic=STEPS, dt_ns=DT_NS, ignore=frozenset(), announced={})
    rules.update(kw)
    return DrainPolicy(DrainRules(**rules), T0)


def steps_gone(gone: float, last_rx: float | None = None) -> TopicView:
    return TopicView(last_rx=last_rx, gone_since=gone, kind="stamped", stamp_ns=LAST_NS)


def settled_steps() -> TopicView:
    """The steps' topic gone at T0 + 1 and settled from T0 + 1 + GONE_GRACE on."""
    return steps_gone(T0 + 1.0, last_rx=T0 + 0.5)


# --- drain_quiet: a topic with a publisher left ------------------------------------------------------------

def test_a_topic_with_a_publisher_is_done_after_drain_quiet_without_a_message():
    pol = policy(steps_topic="")
    views = {"/a": TopicView(last_rx=T0 + 2.0)}
    v = pol.judge(T0 + 2.0 + QUIET - EPS, views)
    assert (v.reason, v.pending, v.why) == (None, ["/a"], {"/a": WAIT_QUIET})
    v = pol.judge(T0 + 2.0 + QUIET + EPS, views)
    assert (v.reason, v.pending, v.why) == ("quiet", [], {"/a": DONE_QUIET})


def test_the_quiet_window_counts_from_the_start_when_the_last_message_is_older_or_none_came():
    pol = policy(steps_topic="")
    views = {"/old": TopicView(last_rx=T0 - 100.0), "/none": TopicView()}
    assert pol.judge(T0 + QUIET - EPS, views).pending == ["/old", "/none"]
    v = pol.judge(T0 + QUIET + EPS, views)
    assert v.reason == "quiet" and v.why == {"/old": DONE_QUIET, "/none": DONE_QUIET}


# --- gone: no publisher left ------------------------------------------------------------------------------

def test_a_gone_topic_is_done_once_a_take_gone_grace_after_its_going_found_nothing():
    pol = policy(steps_topic="")
    views = {"/a": TopicView(last_rx=T0 + 0.2, gone_since=T0 + 1.0)}
    v = pol.judge(T0 + 1.0 + GONE_GRACE - EPS, views)
    assert (v.reason, v.why) == (None, {"/a": WAIT_GONE_GRACE})
    v = pol.judge(T0 + 1.0 + GONE_GRACE + EPS, views)
    assert (v.reason, v.why) == ("quiet", {"/a": DONE_GONE})
    assert GONE_GRACE == pytest.approx(0.05)  # the 50 ms of docs/nodes.md


def test_a_gone_topic_that_still_got_a_message_waits_gone_grace_after_that_message():
    pol = policy(steps_topic="")
    views = {"/a": TopicView(last_rx=T0 + 2.0, gone_since=T0 + 1.0)}  # queued before its writer left
    assert pol.judge(T0 + 2.0 + GONE_GRACE - EPS, views).why == {"/a": WAIT_GONE_GRACE}
    assert pol.judge(T0 + 2.0 + GONE_GRACE + EPS, views).why == {"/a": DONE_GONE}


def test_a_gone_topic_does_not_wait_drain_quiet():
    pol = policy(steps_topic="")
    v = pol.judge(T0 + 1.0 + GONE_GRACE + EPS, {"/a": TopicView(last_rx=T0 + 1.0, gone_since=T0 + 0.5)})
    assert v.reason == "quiet"  # 1.05 s after the start, far below drain_quiet


# --- the run's last step ----------------------------------------------------------------------------------

def test_topics_holding_the_last_step_without_a_gap_end_at_once():
    pol = policy()
    now = T0 + 1.0 + GONE_GRACE + EPS  # the steps' topic just settled
    views = {STEPS: settled_steps(),
             "/ref": TopicView(last_rx=now - 0.01, kind="stamped", stamp_ns=LAST_NS),
             "/cmd": TopicView(last_rx=now - 0.01, kind="tagged", tag=LAST_NS // DT_NS)}
    v = pol.judge(now, views)
    assert v.last_step_ns == LAST_NS
    assert v.why == {STEPS: DONE_GONE, "/ref": DONE_LAST_STEP, "/cmd": DONE_LAST_STEP}
    assert (v.reason, v.complete) == ("quiet", {"/ref", "/cmd"})


@pytest.mark.parametrize("view", [
    TopicView(kind="stamped", stamp_ns=LAST_NS - 1),  # one nanosecond short of the last stamp
    TopicView(kind="tagged", tag=LAST_NS // DT_NS - 1),  # one step short
    TopicView(kind="stamped", stamp_ns=LAST_NS, gap_free=False),  # holds it, but lost one on the way
    TopicView(kind="tagged", tag=LAST_NS // DT_NS, gap_free=False),
    TopicView(kind="stamped"),  # no stamp yet
    TopicView(kind=None),  # cannot tell its step
    TopicView(kind="clock", stamp_ns=LAST_NS),  # /clock: not judged by the last step
], ids=["stamp-short", "tag-short", "stamp-gap", "tag-gap", "no-stamp", "untimed", "clock"])
def test_a_topic_that_cannot_show_the_last_step_waits_drain_quiet(view):
    pol = policy()
    last_rx = T0 + 1.2
    views = {STEPS: settled_steps(), "/x": TopicView(**{**view.__dict__, "last_rx": last_rx})}
    v = pol.judge(T0 + 2.0, views)
    assert (v.reason, v.why["/x"], v.complete) == (None, WAIT_QUIET, set())
    v = pol.judge(last_rx + QUIET + EPS, views)
    assert (v.reason, v.why["/x"], v.complete) == ("quiet", DONE_QUIET, set())


def test_a_tag_is_read_with_control_dt():
    """control_dt 2 ms: the last stamp 2.5 s is step 1250, and tag 1250 holds it (1249 does not)."""
    pol = policy(dt_ns=2_000_000)
    now = T0 + 2.0
    ok = pol.judge(now, {STEPS: settled_steps(), "/cmd": TopicView(last_rx=now, kind="tagged", tag=1250)})
    assert ok.why["/cmd"] == DONE_LAST_STEP
    short = policy(dt_ns=2_000_000).judge(now, {STEPS: settled_steps(),
                                                "/cmd": TopicView(last_rx=now, kind="tagged", tag=1249)})
    assert short.why["/cmd"] == WAIT_QUIET


def test_no_last_step_before_the_steps_topic_is_gone():
    pol = policy()
    now = T0 + 1.0
    views = {STEPS: TopicView(last_rx=now, kind="stamped", stamp_ns=LAST_NS),  # still published
             "/ref": TopicView(last_rx=now, kind="stamped", stamp_ns=LAST_NS)}
    v = pol.judge(now, views)
    assert (v.last_step_ns, v.why["/ref"], v.reason) == (None, WAIT_QUIET, None)


def test_the_steps_topic_off_or_ignored_gives_no_last_step():
    now = T0 + 2.0
    for kw in ({"steps_topic": ""}, {"ignore": frozenset({STEPS})}):
        views = {STEPS: settled_steps(), "/ref": TopicView(last_rx=now, kind="stamped", stamp_ns=LAST_NS)}
        v = policy(**kw).judge(now, views)
        assert (v.last_step_ns, v.why["/ref"]) == (None, WAIT_QUIET), kw


def test_complete_at_last_step_is_withdrawn_when_a_gap_shows_up_and_kept_once_it_ends():
    pol = policy()
    views = {STEPS: settled_steps(), "/ref": TopicView(last_rx=T0 + 2.0, kind="stamped", stamp_ns=LAST_NS),
             "/other": TopicView(last_rx=T0 + 2.0)}  # keeps the drain going
    assert pol.judge(T0 + 2.0, views).complete == {"/ref"}
    views["/ref"] = TopicView(last_rx=T0 + 2.1, kind="stamped", stamp_ns=LAST_NS, gap_free=False)
    v = pol.judge(T0 + 2.1, views)
    assert (v.why["/ref"], v.complete) == (WAIT_QUIET, set())
    views["/ref"] = TopicView(last_rx=T0 + 2.2, kind="stamped", stamp_ns=LAST_NS)
    assert pol.judge(T0 + 2.2, views).complete == {"/ref"}
    views["/ref"] = TopicView(last_rx=T0 + 2.2, gone_since=T0 + 2.3, kind="stamped", stamp_ns=LAST_NS)
    v = pol.judge(T0 + 2.3 + GONE_GRACE + EPS, views)  # its writer left: done as gone, still listed
    assert (v.why["/ref"], v.complete) == (DONE_GONE, {"/ref"})


# --- announced topics (the rule is data: any topic pair) --------------------------------------------------

@pytest.mark.parametrize("count, announced, announcer_tag, done", [
    (3, 3, 2500, True),  # as many as announced, the announcer at the last step
    (4, 3, 2500, True),  # more than announced: it holds every announced one
    (2, 3, 2500, False),  # one announced wrench not taken yet
    (3, 3, 2499, False),  # the announcer one step short: more may be announced
])
def test_an_announced_topic_holds_the_last_step_by_its_count(count, announced, announcer_tag, done):
    pol = policy(announced={"/events": "/ticks"})
    now = T0 + 2.0
    views = {STEPS: settled_steps(), "/ticks": TopicView(last_rx=now, kind="tagged", tag=announcer_tag),
             "/events": TopicView(last_rx=now, kind="stamped", stamp_ns=0, count=count, announced=announced)}
    v = pol.judge(now, views)
    assert v.why["/events"] == (DONE_LAST_STEP if done else WAIT_QUIET)


def test_an_announced_topic_waits_when_its_announcer_is_absent_or_has_a_gap():
    now = T0 + 2.0
    events = TopicView(last_rx=now, kind="stamped", stamp_ns=LAST_NS, count=3, announced=3)
    v = policy(announced={"/events": "/ticks"}).judge(now, {STEPS: settled_steps(), "/events": events})
    assert v.why["/events"] == WAIT_QUIET  # no announcer recorded: its own stamp does not decide
    views = {STEPS: settled_steps(), "/events": events,
             "/ticks": TopicView(last_rx=now, kind="tagged", tag=2500, gap_free=False)}
    assert policy(announced={"/events": "/ticks"}).judge(now, views).why["/events"] == WAIT_QUIET
    views["/events"] = TopicView(last_rx=now, kind="stamped", stamp_ns=LAST_NS, count=3, announced=3, gap_free=False)
    views["/ticks"] = TopicView(last_rx=now, kind="tagged", tag=2500)
    assert policy(announced={"/events": "/ticks"}).judge(now, views).why["/events"] == WAIT_QUIET


def test_without_a_rule_the_wrench_is_judged_by_its_stamp_and_with_the_default_rule_by_its_count():
    now = T0 + 2.0
    views = {STEPS: settled_steps(), TORQUE: TopicView(last_rx=now, kind="tagged", tag=2500),
             WRENCH: TopicView(last_rx=now, kind="stamped", stamp_ns=1_000_000_000, count=1, announced=1)}
    assert policy().judge(now, views).why[WRENCH] == WAIT_QUIET  # its stamp (1 s) is not the last step
    default = {p.name: p.default for p in DRAIN_PARAMS}["drain_announced"]
    rules = parse_announced(default)
    assert rules == {WRENCH: (TORQUE, "wrench")}  # today's behaviour: the injector's wrench
    v = policy(announced={t: a for t, (a, _) in rules.items()}).judge(now, views)
    assert v.why[WRENCH] == DONE_LAST_STEP


def test_the_announcing_label_is_found_in_a_multi_array_layout_and_no_wrench_is_not_wrench():
    """The independent path: rosbags' CDR serialiser builds the messages (both byte orders)."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    Arr, Dim, Layout = (ts.types[t] for t in ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/MultiArrayDimension",
                                             "std_msgs/msg/MultiArrayLayout"))
    import numpy as np

    def raw(label, little=True):
        msg = Arr(layout=Layout(dim=[Dim(label="step_1234", size=0, stride=0), Dim(label=label, size=0, stride=0)],
                                data_offset=0), data=np.zeros(7))
        data = bytes(ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray", little_endian=little))
        return data

    marks = label_marks("wrench")
    for little in (True, False):
        assert carries_label(raw("wrench", little), marks)
        assert not carries_label(raw("no_wrench", little), marks)
        assert not carries_label(raw("wrenches", little), marks)


@pytest.mark.parametrize("text", ["/a", "/a=/b", "/a=/b:", "a=/b:l", "/a=b:l", "/a=/a:l"])
def test_a_bad_announced_rule_is_a_clear_parameter_error(text):
    with pytest.raises(ParameterError, match="drain_announced"):
        parse_announced(text)


def test_announced_rules_parse():
    assert parse_announced("") == {}
    assert parse_announced(" /a=/b:x , /c=/b:y ") == {"/a": ("/b", "x"), "/c": ("/b", "y")}


# --- the race: no drain_quiet while the steps' topic is gone but not settled ------------------------------

def test_no_topic_ends_on_drain_quiet_while_the_steps_topic_is_gone_but_not_settled():
    pol = policy()
    gone = T0 + 10.0
    # the controller's commands: last taken at T0 + 1, quiet far longer than drain_quiet by `gone`; one step short
    views = {STEPS: steps_gone(gone, last_rx=T0 + 1.0),
             "/cmd": TopicView(last_rx=T0 + 1.0, kind="tagged", tag=LAST_NS // DT_NS - 1)}
    v = pol.judge(gone + GONE_GRACE - EPS, views)
    assert (v.reason, v.last_step_ns, v.why) == (None, None, {STEPS: WAIT_GONE_GRACE, "/cmd": WAIT_STEPS_SETTLING})
    # the steps' last sample arrives late (taken after their writer was seen gone): still settling
    views[STEPS] = steps_gone(gone, last_rx=gone + 0.04)
    v = pol.judge(gone + 0.04 + GONE_GRACE - EPS, views)
    assert (v.reason, v.why["/cmd"]) == (None, WAIT_STEPS_SETTLING)
    # the command of the last step came meanwhile: complete as soon as the steps' topic settles
    views["/cmd"] = TopicView(last_rx=gone + 0.06, kind="tagged", tag=LAST_NS // DT_NS)
    v = pol.judge(gone + 0.04 + GONE_GRACE + EPS, views)
    assert (v.reason, v.why, v.complete) == ("quiet", {STEPS: DONE_GONE, "/cmd": DONE_LAST_STEP}, {"/cmd"})


def test_once_the_steps_topic_settled_a_quiet_topic_short_of_the_last_step_ends_on_drain_quiet():
    pol = policy()
    views = {STEPS: settled_steps(), "/cmd": TopicView(last_rx=T0 + 0.5, kind="tagged", tag=0)}
    v = pol.judge(T0 + 0.5 + QUIET + EPS, views)
    assert (v.reason, v.why["/cmd"], v.complete) == ("quiet", DONE_QUIET, set())


# --- drain_ignore and drain_timeout -----------------------------------------------------------------------

def test_ignored_topics_are_never_waited_for():
    pol = policy(steps_topic="", ignore=frozenset({"/diagnostics"}))
    now = T0 + QUIET + EPS
    v = pol.judge(now, {"/diagnostics": TopicView(last_rx=now), "/a": TopicView()})
    assert (v.reason, v.pending, v.why) == ("quiet", [], {"/a": DONE_QUIET})


def test_drain_timeout_ends_it_naming_what_was_pending():
    pol = policy(steps_topic="")
    views = {"/a": TopicView(last_rx=T0 + TIMEOUT - 1.0), "/b": TopicView(last_rx=T0 - 5.0),
             "/c": TopicView(last_rx=T0 + TIMEOUT - 0.01, gone_since=T0 + TIMEOUT - 0.02)}
    v = pol.judge(T0 + TIMEOUT - EPS, views)
    assert (v.reason, v.pending) == (None, ["/a", "/c"])
    v = pol.judge(T0 + TIMEOUT + EPS, views)
    assert (v.reason, v.pending) == ("timeout", ["/a", "/c"])
    assert v.why == {"/a": WAIT_QUIET, "/b": DONE_QUIET, "/c": WAIT_GONE_GRACE}
    r = drain_report(v, T0, T0 + TIMEOUT + EPS, {"/a": 1}, {"/a": 4, "/b": 0, "/c": 0},
                     {"/a": T0 + TIMEOUT - 1.0, "/b": T0 - 5.0, "/c": T0 + TIMEOUT - 0.01}, ["/a", "/b", "/c"],
                     ["/c"], QUIET)
    assert (r["reason"], r["pending_at_timeout"], r["taken"], r["taken_total"]) == \
        ("timeout", ["/a", "/c"], {"/a": 3, "/b": 0, "/c": 0}, 3)
    assert r["still_arriving"] == ["/a", "/c"] and r["publishers_gone"] == ["/c"]
    assert "drain_timeout 30 s with /a, /c still arriving" in report_line(r, TIMEOUT, 0)


def test_a_zero_drain_timeout_ends_at_the_first_turn_if_anything_is_pending():
    pol = policy(steps_topic="", timeout=0.0)
    v = pol.judge(T0, {"/a": TopicView(last_rx=T0)})
    assert (v.reason, v.pending) == ("timeout", ["/a"])


def test_all_settled_is_quiet_even_at_the_timeout_and_reports_no_pending():
    pol = policy()
    now = T0 + TIMEOUT + 1.0
    views = {STEPS: settled_steps(), "/ref": TopicView(last_rx=now, kind="stamped", stamp_ns=LAST_NS)}
    v = pol.judge(now, views)
    assert (v.reason, v.pending, v.complete) == ("quiet", [], {"/ref"})
    r = drain_report(v, T0, now, {}, {}, {}, list(views), [STEPS], QUIET)
    assert r["pending_at_timeout"] == [] and r["complete_at_last_step"] == ["/ref"]
    assert "or holding the last step (/ref)" in report_line(r, TIMEOUT, 0)
