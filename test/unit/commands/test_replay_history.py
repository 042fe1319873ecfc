"""The replay's rule for where a bag stops holding the recorded controller's history (adbsmc_ros/regression/
replay.py, history_break), on small cases; the replay itself on real bags: test/graph/test_fci_bridge_replay.py,
test/graph/test_golden_replay.py."""


def test_history_break_is_where_the_bag_stops_holding_the_controllers_history():
    """The rule of :func:`history_break` on small cases (steps; topics as the replay names them)."""
    from adbsmc_ros.regression.replay import history_break

    cmd, ref = "/effort_controller/commands", "/adbsmc_controller/reference"
    answered = [0, 1, 2, 4, 5]  # state 3 not answered (the controller skipped it)
    assert history_break(answered, {0, 1, 2, 3, 4, 5}, None, [cmd, ref]) == (None, "")
    # an answered state the bag lacks: the history breaks there
    assert history_break(answered, {0, 1, 2, 3, 5}, None, [cmd, ref])[0] == 4
    # a state without a recorded answer is unsure only when every answer topic lost samples
    some = {"lost": {cmd: 2, ref: 0, "/joint_states": 0}, "unchecked": []}
    every = {"lost": {cmd: 2, ref: 1, "/joint_states": 0}, "unchecked": []}
    assert history_break(answered, {0, 1, 2, 3, 4, 5}, some, [cmd, ref]) == (None, "")
    assert history_break(answered, {0, 1, 2, 3, 4, 5}, every, [cmd, ref])[0] == 3
    # a topic the recorder could not judge (several writers) is no complete witness
    unjudged = {"lost": {cmd: 2, ref: 0}, "unchecked": [ref]}
    assert history_break(answered, {0, 1, 2, 3, 4, 5}, unjudged, [cmd, ref])[0] == 3
