"""Constants the tests share (one place: issue 24)."""

#: nice value of franka-sim, fci_bridge and the controller in the fci_bridge tests: the 1 kHz loop
#: runs with real-time priority on a robot PC; on this shared 2-core machine (load often > 5) it
#: needs a larger CPU share to keep up. Timing is never asserted; robot time is judged.
LOOP_NICENESS = -10
#: franka-sim paced at this fraction of real time in the fci_bridge tests: the Python bridge and
#: controller, a recorder and franka-sim share 2 cores with other jobs (load 10-15 seen), and answering
#: a state within 1 ms of wall time is what a real-time robot PC is for. Robot time, the dynamics and
#: FCI's cycle-counted rules are unchanged (tools/franka_sim_server.py slow_down).
PEER_REAL_TIME_FACTOR = 0.25

#: s: node start-up on a loaded 2-core machine — a bound on a wait, never a rate or a verdict
START_TIMEOUT = 120.0

#: every node executable (both bridges, controller, injector, recorder) -> its Python module
NODE_MODULES = {"mujoco_bridge": "sim_bridge.mujoco_bridge", "fci_bridge": "adbsmc_ros.hardware.fci_bridge",
                "adbsmc_controller": "adbsmc_ros.nodes.controller_node",
                "disturbance_injector": "adbsmc_ros.nodes.injector_node", "bag_recorder": "adbsmc_ros.nodes.recorder_node"}
