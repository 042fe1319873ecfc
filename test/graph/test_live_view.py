"""The live view (adbsmc_ros/report/live.py) over the Foxglove WebSocket protocol, loopback only.

A protocol client (test/helpers/foxglove_client.py, the ``websockets`` package) subscribes like Foxglove does
and decodes what it receives with rosbags; the expected values are the bag's, read with the
independent ``mcap`` reader. Two paths: a bag served by ``adbsmc live`` and the rclpy relay node that
``adbsmc run --foxglove`` starts (real process on a private ROS domain, fed the bag's messages).
"""
from __future__ import annotations

import functools
import os
import re
import struct
import threading
import time

import numpy as np
import pytest

from helpers import foxglove_client  # noqa: E402
from helpers.paths import DATA, REPO

BAG = os.path.join(DATA, "report", "adbsmc_impact", "bag")
GOLDEN = os.path.join(DATA, "golden", "adbsmc_joint_step", "bag")


def _bag_states(bag):
    """{stamp_ns: (name, position, velocity)} and the raw CDR of /joint_states, via the mcap library."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    values, raw = {}, []
    path = os.path.join(bag, next(f for f in os.listdir(bag) if f.endswith(".mcap")))
    with open(path, "rb") as fh:
        for _s, _ch, msg, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/joint_states"]):
            st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            if st not in values:
                values[st] = (tuple(m.name), np.array(m.position), np.array(m.velocity))
                raw.append((st, bytes(msg.data)))
    return values, raw


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _decode(payload):
    return _typestore().deserialize_cdr(payload, "sensor_msgs/msg/JointState")


def _check_equal(received, expected):
    for log_time, payload in received:
        m = _decode(payload)
        st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert st in expected, f"a state with a stamp the bag does not have: {st}"
        name, q, dq = expected[st]
        assert tuple(m.name) == name
        np.testing.assert_array_equal(m.position, q, err_msg=f"q at {st} ns")
        np.testing.assert_array_equal(m.velocity, dq, err_msg=f"dq at {st} ns")
        assert log_time == st, "logged at the header stamp"


def _message_count(bag, topics):
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return sum(c.msgcount for c in reader.connections if c.topic in topics)


def test_bag_served_over_foxglove_websocket_equals_the_bag():
    """Every state arrives by design, however fast client and server run: playback starts once the client
    subscribed (wait_client), the server's per-client backlog holds the whole bag (a client that reads slower
    than the 4x playback falls behind, nothing is dropped), and the server keeps serving until the client has
    every state (hold); the server's own count of what it sent is the bag's."""
    from adbsmc_ros.report.live import HOST, serve_bag

    expected, _raw = _bag_states(BAG)
    topics = ["/joint_states", "/diagnostics"]
    n_messages = _message_count(BAG, topics)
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
    _check_equal(got["/joint_states"], expected)


def test_bag_server_rejects_bad_input(tmp_path):
    from adbsmc_ros.report.live import serve_bag

    with pytest.raises(FileNotFoundError):
        serve_bag(str(tmp_path / "missing"), port=0, log=lambda *a: None)
    with pytest.raises(ValueError, match="rate"):
        serve_bag(BAG, port=0, rate=-1.0, log=lambda *a: None)


def test_relay_node_forwards_joint_states_from_the_graph(tmp_path):
    """The relay process subscribes on a private domain; a participant here publishes the golden bag's
    /joint_states (raw CDR, as recorded); the Foxglove client receives exactly those values."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from adbsmc_ros.graph.supervisor import Graph

    expected, raw = _bag_states(GOLDEN)
    raw = raw[:300]
    want = {st for st, _ in raw}
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        g.start_node("foxglove", "adbsmc_ros.nodes.foxglove_relay", args=["--port", "0", "--topics", "/joint_states"],
                     expect_exit=False)
        line = g.wait_for_output("foxglove", r"ready: foxglove relay on ws://127\.0\.0\.1:(\d+)", timeout=60)
        port = int(line.group(1))
        got, done, seen = {}, threading.Event(), set()

        def until(r):  # cheap (the client must keep up): the stamp from the CDR header of the new messages only
            new = r["/joint_states"][len(got.setdefault("n", [])):]
            got["n"].extend(new)
            for _t, p in new:
                sec, nsec = struct.unpack_from("<iI", p, 4)
                seen.add(sec * 10**9 + nsec)
            return want <= seen or done.is_set()

        def client():
            got["r"], got["c"] = foxglove_client.collect(f"ws://127.0.0.1:{port}", ["/joint_states"], until, timeout=150)

        th = threading.Thread(target=client, daemon=True)
        th.start()
        with g.participant("feeder") as (node, ex):
            pub = node.create_publisher(JointState, "/joint_states", QoSProfile(depth=1000,
                                                                                reliability=ReliabilityPolicy.RELIABLE))
            deadline = time.monotonic() + 150  # bounds the wait only
            while th.is_alive() and time.monotonic() < deadline:  # until the client has every state (discovery)
                for _st, payload in raw:
                    pub.publish(payload)
                    time.sleep(0.001)
                    if not th.is_alive():
                        break
                ex.spin_once(timeout_sec=0.01)
        done.set()
        th.join(30)
        log = open(g.nodes["foxglove"].log_path, encoding="utf-8").read()
        assert re.search(r"ready: foxglove relay on ws://127\.0\.0\.1:", log), "the relay binds to loopback only"
    received = got["r"]["/joint_states"]
    stamps = {_decode(p).header.stamp.sec * 10**9 + _decode(p).header.stamp.nanosec for _t, p in received}
    assert want <= stamps, f"{len(want - stamps)} of the bag's states never arrived"
    _check_equal(received, expected)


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


@pytest.mark.slow
@pytest.mark.timeout(900)  # a hang guard: the run, its video and report took > 300 s at load 28 (two busy loops beside)
def test_adbsmc_run_with_foxglove_and_video(tmp_path):
    """`adbsmc run --foxglove --video` end to end (5 s lockstep): a client connected during the run gets
    /joint_states equal to what the run's bag holds, and no more than the relay counted as forwarded; the run
    writes report.html and a video of 30 frames per second.

    The run cannot end before the client is there, however fast it goes: run_graph reports the relay's
    readiness through ``log`` before it starts the controller (no state is published before the controller
    answers), and ``log`` returns only once the client has subscribed."""
    from adbsmc_ros.graph.run import run_graph

    port, ready, subscribed, got = {}, threading.Event(), threading.Event(), {}

    def log(line, *a, **k):
        m = re.search(r"ready: foxglove relay on ws://127\.0\.0\.1:(\d+)", str(line))
        if m:
            port["p"] = int(m.group(1))
            ready.set()
            # hold the run here (the controller not started yet) until the client subscribed /joint_states
            assert subscribed.wait(180), "the Foxglove client did not subscribe to the relay within 180 s"

    def client():
        if ready.wait(240):
            got["r"], _ = foxglove_client.collect(f"ws://127.0.0.1:{port['p']}", ["/joint_states"], lambda r: False,
                                                  timeout=280, subscribed=subscribed)

    th = threading.Thread(target=client, daemon=True)
    th.start()
    out = tmp_path / "run"
    run_graph("adbsmc", "impact", 5.0, "lockstep", str(out), log=log, video=True, foxglove_port=0)
    th.join(60)  # the relay stopped with the run: the server closed the connection
    assert not th.is_alive(), "the client did not see the relay's server close within 60 s of the run's end"
    expected, _raw = _bag_states(str(out / "bag"))
    received = got["r"]["/joint_states"]
    assert received, "the client received no state"
    _check_equal(received, expected)
    # the relay's own count (printed when stopped): the client got nothing it did not forward
    fwd = re.search(r"forwarded .*?/joint_states (\d+)", (out / "logs" / "foxglove.log").read_text(encoding="utf-8"))
    assert fwd, "the relay did not report what it forwarded"
    assert 0 < len(received) <= int(fwd.group(1)), (len(received), fwd.group(0))
    assert (out / "report.html").stat().st_size > 1_000_000
    # the controller waited for the recorder as well as the relay (wait_for_subscribers + 1): its first
    # answer, to state 0, is in the bag (with the relay counted as "the" subscriber it was not: 41 ms lost)
    from adbsmc_ros.report.bags import read_topics

    refs = read_topics(str(out / "bag"), ["/adbsmc_controller/reference"])["/adbsmc_controller/reference"]
    assert min(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in refs) == 0
    import imageio_ffmpeg

    samples = len(expected)  # states in the bag (5000 unless the recorder lost one under load)
    assert imageio_ffmpeg.count_frames_and_secs(str(out / "video.mp4"))[0] == round(samples * 0.001 * 30)
