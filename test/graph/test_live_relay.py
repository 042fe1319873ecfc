"""The live view on a ROS graph, loopback only: the rclpy relay node that ``adbsmc run --foxglove`` starts (a real
process on a private ROS domain, fed the bag's messages) and ``adbsmc run --foxglove --video`` end to end; a
protocol client (test/helpers/foxglove_client.py) subscribes like Foxglove does. The bag server alone:
test/unit/commands/test_live_view.py."""
from __future__ import annotations

import re
import struct
import threading
import time

import pytest

from helpers import foxglove_client
from helpers.live import GOLDEN, bag_states, check_equal, decode


def test_relay_node_forwards_joint_states_from_the_graph(tmp_path):
    """The relay process subscribes on a private domain; a participant here publishes the golden bag's
    /joint_states (raw CDR, as recorded); the Foxglove client receives exactly those values."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from adbsmc_ros.graph.supervisor import Graph

    expected, raw = bag_states(GOLDEN)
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
    stamps = {decode(p).header.stamp.sec * 10**9 + decode(p).header.stamp.nanosec for _t, p in received}
    assert want <= stamps, f"{len(want - stamps)} of the bag's states never arrived"
    check_equal(received, expected)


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
    expected, _raw = bag_states(str(out / "bag"))
    received = got["r"]["/joint_states"]
    assert received, "the client received no state"
    check_equal(received, expected)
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
