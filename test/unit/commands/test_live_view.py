"""The live view's bag server (adbsmc_ros/report/live.py) over the Foxglove WebSocket protocol, loopback only,
and the Foxglove layout: a protocol client (test/helpers/foxglove_client.py) subscribes like Foxglove does and
decodes what it receives with rosbags; the expected values are the bag's, read with the independent ``mcap``
reader. No ROS graph (the relay node and ``adbsmc run --foxglove``: test/graph/test_live_relay.py)."""
from __future__ import annotations

import os
import re
import threading

import pytest

from helpers import foxglove_client
from helpers.live import BAG, bag_states, check_equal, message_count
from helpers.paths import REPO


def test_bag_served_over_foxglove_websocket_equals_the_bag():
    """Every state arrives by design, however fast client and server run: playback starts once the client
    subscribed (wait_client), the server's per-client backlog holds the whole bag (a client that reads slower
    than the 4x playback falls behind, nothing is dropped), and the server keeps serving until the client has
    every state (hold); the server's own count of what it sent is the bag's."""
    from adbsmc_ros.report.live import HOST, serve_bag

    expected, _raw = bag_states(BAG)
    topics = ["/joint_states", "/diagnostics"]
    n_messages = message_count(BAG, topics)
    ready, stop, port, played = threading.Event(), threading.Event(), {}, threading.Event()
    result = {}

    def log(line, *a, **k):
        if "end of the bag" in str(line):
            played.set()

    def serve():
        result["sent"] = serve_bag(BAG, port=0, rate=4.0, wait_client=True, topics=topics,
                                   log=log, stop=stop, backlog=n_messages, hold=True,
                                   ready=lambda s: (port.update(port=s.port), ready.set()))

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        assert ready.wait(120), "the server did not start listening within 120 s"
        assert HOST == "127.0.0.1"
        # (the timeout bounds the wait only: the client returns once it has every state)
        got, chans = foxglove_client.collect(f"ws://{HOST}:{port['port']}", ["/joint_states"],
                                             lambda g: len(g["/joint_states"]) >= len(expected), timeout=200)
        assert played.wait(60), "the server did not reach the end of the bag within 60 s"
    finally:
        stop.set()
        th.join(60)
    assert not th.is_alive(), "the bag server did not stop within 60 s of stop"
    assert result["sent"] == n_messages, f"the server sent {result['sent']} of the bag's {n_messages} messages"
    js = [c for c in chans.values() if c["topic"] == "/joint_states"]
    assert js and js[0]["encoding"] == "cdr" and js[0]["schemaEncoding"] == "ros2msg"
    assert js[0]["schemaName"] == "sensor_msgs/msg/JointState" and "float64[] position" in js[0]["schema"]
    assert {c["topic"] for c in chans.values()} == {"/joint_states", "/diagnostics"}
    assert len(got["/joint_states"]) == len(expected) == 3300, "every state of the bag arrives"
    check_equal(got["/joint_states"], expected)


def test_bag_server_rejects_bad_input(tmp_path):
    from adbsmc_ros.report.live import serve_bag

    with pytest.raises(FileNotFoundError):
        serve_bag(str(tmp_path / "missing"), port=0, log=lambda *a: None)
    with pytest.raises(ValueError, match="rate"):
        serve_bag(BAG, port=0, rate=-1.0, log=lambda *a: None)


def test_foxglove_layout_names_topics_and_fields_that_exist():
    """docs/foxglove_layout.json: valid JSON, every panel of the tree configured, every path on a topic the
    recorder writes, and every internals index the label the plot claims (checked on the full-topic bag)."""
    import json

    from adbsmc_ros.report.bags import read_topics
    from adbsmc_ros.nodes.recorder_node import DEFAULT_TOPICS

    layout = json.load(open(os.path.join(REPO, "docs", "foxglove_layout.json"), encoding="utf-8"))
    cfg = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(cfg), "panels in the tree = panels configured"
    paths = [p["value"] for c in cfg.values() for p in c.get("paths", [])]
    paths += [c[k] for c in cfg.values() for k in ("topicPath", "topicToRender") if k in c]
    for p in paths:
        topic = "/" + p.lstrip("/").split(".")[0]
        assert topic in DEFAULT_TOPICS, f"{p}: {topic} is not recorded"
    labels = list(read_topics(BAG, ["/adbsmc_controller/internals"])["/adbsmc_controller/internals"][0].name)
    claims = {"s": "s[{}]", "h_hat": "h_hat", "K_hat": "K_hat[{}]", "xi_hat": "xi_hat[{}]"}
    for c in cfg.values():
        for p in c.get("paths", []):
            m = re.fullmatch(r"/adbsmc_controller/internals\.position\[(\d+)\]", p["value"])
            if not m:
                continue
            label = labels[int(m.group(1))]
            key = re.match(r"[A-Za-z_]+", p["label"]).group(0)
            want = claims[key]
            if "{}" in want:
                digits = re.search(r"\d+$", p["label"]).group(0)
                want = want.format(int(digits) - (0 if key == "K_hat" else 1))
            assert label == want, f"{p['value']} is {label!r}, the plot calls it {p['label']!r}"
