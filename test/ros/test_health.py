"""The statistics behind /diagnostics (gomp_ros.ros.health), with made-up times."""

from __future__ import annotations

import math
import os
import subprocess
import sys

from gomp_ros.ros.health import (
    WINDOW,
    Level,
    Offer,
    Requested,
    RequestStats,
    TopicStats,
    WorkerStats,
    incompatible,
    match_offers,
    percentile,
    process_alive,
)

REL, BE, VOL, TL = "reliable", "best_effort", "volatile", "transient_local"


def values(report) -> dict[str, str]:
    return dict(report.values)


def test_percentile() -> None:
    assert percentile([3.0, 1.0, 2.0], 50) == 2.0
    assert percentile([0.0, 10.0], 95) == 9.5
    assert math.isnan(percentile([], 50))


def test_a_topic_never_heard_is_an_error_or_a_warning() -> None:
    r = TopicStats("/depth", stale_after=1.0).report(now=10.0, started=0.0)
    assert r.level == Level.ERROR and "no message" in r.message
    assert values(r)["messages"] == "0" and values(r)["age of the latest (s)"] == "none"
    optional = TopicStats("/joints", stale_after=1.0, required=False).report(now=10.0, started=0.0)
    assert optional.level == Level.WARN


def test_rate_age_and_gaps_of_a_streaming_topic() -> None:
    s = TopicStats("/depth", stale_after=1.0)
    for i in range(300):  # 30 Hz for 10 s, with one 0.5 s hole
        s.note(100.0 + i / 30 + (0.5 if i >= 150 else 0.0))
    now = s.last + 0.01
    r = s.report(now, started=100.0)
    v = values(r)
    assert r.level == Level.OK
    assert abs(float(v["rate (Hz)"]) - 300 / (now - 100.0)) < 0.05
    assert float(v["age of the latest (s)"]) == round(0.01, 3)
    assert abs(float(v["longest gap since start (s)"]) - (0.5 + 1 / 30)) < 1e-3
    assert v["longest gap last minute (s)"] == v["longest gap since start (s)"]
    # a minute later the hole has left the window, not the since-start figure
    for i in range(1, 1900):
        s.note(now + i / 30)
    v = values(s.report(s.last, started=100.0))
    assert float(v["longest gap last minute (s)"]) < 0.05 < float(v["longest gap since start (s)"])
    assert abs(float(v["rate (Hz)"]) - 30.0) < 0.1


def test_a_topic_that_stops_goes_stale_and_its_open_gap_grows() -> None:
    s = TopicStats("/depth", stale_after=1.0)
    for i in range(30):
        s.note(i / 30)
    r = s.report(now=3.0, started=0.0)
    assert r.level == Level.ERROR and "stale" in r.message
    assert float(values(r)["longest gap since start (s)"]) > 2.0


def test_messages_lost_in_transport_warn() -> None:
    s = TopicStats("/depth", stale_after=1.0)
    for i in range(10):
        s.note(i / 30)
    s.note_lost(50)
    r = s.report(now=0.4, started=0.0)
    assert r.level == Level.WARN and "lost in transport" in r.message and values(r)["lost in transport"] == "50"


def test_request_latency_over_the_last_minute_and_failures_by_status() -> None:
    rs = RequestStats()
    assert "no request" in rs.report(0.0).message
    for i in range(100):
        rs.note(float(i), latency=0.1 + i / 1000, failure="timed_out" if i % 10 == 0 else None, depth_age=0.02)
    rs.note(100.0, latency=5.0, failure="invalid_input")  # its own image: no depth age
    v = values(rs.report(100.0))
    assert v["requests"] == "101" and v["failures"] == "11"
    assert v["failures by status"] == "invalid_input 1, timed_out 10"
    recent = [0.1 + i / 1000 for i in range(40, 100)] + [5.0]
    assert float(v["latency p50 last minute (s)"]) == round(percentile(recent, 50), 3)
    assert float(v["latency p95 last minute (s)"]) == round(percentile(recent, 95), 3)
    assert v["oldest depth image planned against since start (s)"] == "0.020"
    later = values(rs.report(100.0 + 2 * WINDOW))
    assert later["requests last minute"] == "0" and later["failures by status"] == "invalid_input 1, timed_out 10"


def test_workers_alive_dead_and_replaced() -> None:
    w = WorkerStats()
    me = os.getpid()
    assert w.report(0.0, [me, me], expected=2, restarts=0).level == Level.OK
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    assert not process_alive(dead.pid)
    r = w.report(1.0, [me, dead.pid], expected=2, restarts=0)
    assert r.level == Level.ERROR and "1 of 2" in r.message
    r = w.report(2.0, [me, me], expected=2, restarts=1)
    assert r.level == Level.WARN and values(r)["replaced"] == "1"
    assert w.report(2.0 + WINDOW + 1, [me, me], expected=2, restarts=1).level == Level.OK


def test_workers_starting_are_a_warning_until_ready() -> None:
    w = WorkerStats()
    me = os.getpid()
    r = w.report(0.0, [me, me], expected=2, restarts=0, ready=1)
    assert r.level == Level.WARN and "1 starting" in r.message
    assert values(r)["ready"] == "1" and values(r)["starting"] == "1"
    assert w.report(1.0, [me, me], expected=2, restarts=0, ready=2).level == Level.OK


# --- the publishers' QoS and what a refusal says ---------------------------------------------------------------


def test_the_subscription_takes_what_every_publisher_offers_and_best_effort_when_they_differ() -> None:
    cam, other = "/camera/driver", "/other"
    assert match_offers([]) == (BE, VOL)  # (accepts any publisher)
    assert match_offers([Offer(cam, REL, VOL)]) == (REL, VOL)
    assert match_offers([Offer(cam, BE, VOL)]) == (BE, VOL)
    assert match_offers([Offer(cam, REL, VOL), Offer(other, BE, VOL)]) == (BE, VOL)
    assert match_offers([Offer(cam, REL, TL), Offer(other, REL, TL)]) == (REL, TL)
    assert match_offers([Offer(cam, REL, TL), Offer(other, REL, VOL)]) == (REL, VOL)
    # what each matched choice asks, every publisher it was matched to can give
    for offers in ([Offer(cam, REL, TL), Offer(other, BE, VOL)], [Offer(cam, BE, TL)], [Offer(cam, REL, VOL)]):
        rel, dur = match_offers(offers)
        assert all(incompatible(o, rel, dur) == [] for o in offers)
    assert incompatible(Offer(cam, BE, VOL), REL, TL) == ["reliability", "durability"]
    assert incompatible(Offer(cam, REL, TL), BE, VOL) == []


def _requested(rel: str = BE, source: str = "matched to the publishers") -> Requested:
    return Requested(rel, VOL, 1, source)


def test_a_refusal_names_a_missing_publisher() -> None:
    s = TopicStats("/cam/depth", stale_after=1.0, what="depth image")
    s.set_graph([], _requested(source="no publisher yet: accepts any"))
    why = s.problem(5.0)
    assert why.startswith("no depth image received on /cam/depth: no publisher on /cam/depth"), why
    r = s.report(5.0, started=0.0)
    assert r.level == Level.ERROR and r.message == why
    assert values(r)["publishers"] == "0" and values(r)["publishers' QoS"] == "none"


def test_a_refusal_names_the_incompatible_qos_offered_and_requested() -> None:
    s = TopicStats("/cam/depth", stale_after=1.0, what="depth image")
    s.set_graph([Offer("/cam", BE, VOL)], _requested(REL, "qos_overrides: reliability"))
    why = s.problem(5.0)
    assert why == ("no depth image received on /cam/depth: incompatible QoS (reliability): /cam offers best_effort, "
                   "volatile; the subscription requests reliable, volatile (qos_overrides: reliability)"), why
    v = values(s.report(5.0, started=0.0))
    assert v["incompatible QoS"] == "/cam offers best_effort, volatile: reliability"
    assert v["subscription QoS"] == "reliable, volatile, keep last 1 (qos_overrides: reliability)"
    # one publisher the subscription can hear is enough: then it is not the QoS
    s.set_graph([Offer("/cam", BE, VOL), Offer("/cam2", REL, VOL)], _requested(REL, "qos_overrides: reliability"))
    assert "incompatible" not in s.problem(5.0)


def test_a_refusal_counts_the_frames_lost_in_transport() -> None:
    s = TopicStats("/cam/depth", stale_after=1.0, what="depth image")
    s.hint = "raise net.core.rmem_max"
    s.set_graph([Offer("/cam", BE, VOL)], _requested())
    s.note_lost(40, subscription=0)
    s.note_lost(7, subscription=1)  # (a subscription made again counts anew)
    why = s.problem(5.0)
    assert why == ("no depth image received on /cam/depth: 47 messages lost in transport (the middleware's "
                   "count); raise net.core.rmem_max"), why
    # a stale image: the losses since it came
    s.note(10.0)
    s.note_lost(50, subscription=1)
    why = s.problem(11.5)
    assert why.startswith("the latest depth image is 1.50 s old (planner.max_depth_age 1.00 s): 43 messages lost "
                          "in transport since it came"), why
    assert s.problem(10.5) is None  # fresh


def test_a_stale_image_with_no_loss_says_the_publisher_sent_nothing_the_node_heard() -> None:
    s = TopicStats("/cam/depth", stale_after=1.0, what="depth image")
    s.set_graph([Offer("/cam", REL, VOL)], _requested(REL))
    s.note(1.0)
    why = s.problem(3.25)
    assert why == ("the latest depth image is 2.25 s old (planner.max_depth_age 1.00 s): 1 publisher "
                   "(/cam (reliable, volatile)), none of its messages arrived since it came, none reported lost"), why
    r = s.report(3.25, started=0.0)
    assert r.level == Level.ERROR and r.message == f"stale: {why}"
    s.set_graph([], _requested(REL))
    assert "no publisher on /cam/depth now" in s.problem(3.25)
