"""The recorder takes in batches (issue 15, item 2): every queued sample of every topic per ``take_period``,
written in reception order with the log time at reception, and what was lost before a take counted.

One process (a real rclpy context, a real MCAP bag) holds the recorder and a publisher node: a publication
reaches the recorder's reader history synchronously (Fast DDS's intra-process delivery), so a test decides
exactly what is queued when ``Recorder.take`` runs — no timing, no machine load:

- overflow: ``depth`` + 250 states published between two takes overflow the KEEP_LAST history; the bag
  then lacks the oldest 250, and the count of lost samples (publication sequence gaps) is exactly that:
  recorded + lost = published, per sample (the bag holds exactly the newest ``depth``);
- order and log time: /clock ticks and states published interleaved land in the bag in publication order
  and each state is logged at the sim time of the last tick published before it (``ros2 bag record
  --use-sim-time`` semantics), although the batch took the topics one after the other;
- a depth too small for the take period stops the node at start-up (exit 2, naming ``depth``);
- the batch writer (``bag_io.write_batch``) writes the same bytes as rosbags' own ``Writer.write``.
"""
from __future__ import annotations





def test_write_batch_writes_the_bytes_rosbags_writes(tmp_path):
    """The independent path is rosbags' own per-message ``Writer.write``: same messages (three channels,
    sizes 0–20 kB, log times out of order, > 2 MiB so that chunks close mid-batch), byte-identical files."""
    import numpy as np
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from adbsmc_ros.ros.bag_io import write_batch

    ts = get_typestore(Stores.ROS2_JAZZY)
    rng = np.random.default_rng(15)
    msgs = [(int(rng.integers(3)), int(rng.integers(0, 2**40)), rng.bytes(int(rng.integers(0, 20_000))))
            for _ in range(400)]
    assert sum(len(m[2]) for m in msgs) > 2 * 2**20

    def bag(parent, batched):  # the same bag name in two folders: the name is inside the files
        (tmp_path / parent).mkdir()
        path = tmp_path / parent / "bag"
        w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        w.open()
        conns = [w.add_connection(f"/t{i}", "std_msgs/msg/String", typestore=ts) for i in range(3)]
        items = [(conns[c], t, data) for c, t, data in msgs]
        if batched:
            write_batch(w, items[:150])
            write_batch(w, items[150:])
        else:
            for conn, t, data in items:
                w.write(conn, t, data)
        w.close()
        return (path / "bag.mcap").read_bytes(), (path / "metadata.yaml").read_text()

    one = bag("one_by_one", False)
    batched = bag("batched", True)
    assert one[0] == batched[0] and one[1] == batched[1]
