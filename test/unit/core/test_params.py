"""Typed parameters in the ROS 2 parameter-file layout."""
import textwrap

import numpy as np
import pytest

from adbsmc_ros.core.params import PER_JOINT, Param, ParameterError, Schema, load_param_file
from adbsmc_ros.offline.two_dof import load_paper_config

S = Schema("demo", (
    Param("gain", float, 1.0, "1/s", lo=0.0, lo_open=True),
    Param("mode", str, "a", choices=("a", "b")),
    Param("vec", float, 0.5, "rad", lo=-1.0, hi=1.0, size=PER_JOINT),
    Param("flag", bool, False),
    Param("count", int, 3, lo=1, hi=10),
))


def write(tmp_path, text):
    p = tmp_path / "p.yaml"
    p.write_text(textwrap.dedent(text))
    return str(p)


def test_defaults_broadcast_per_joint():
    p = S.defaults(n_joints=3)
    assert p.gain == 1.0 and p.mode == "a" and p.flag is False and p.count == 3
    assert np.array_equal(p.vec, [0.5, 0.5, 0.5])


@pytest.mark.parametrize("values, match", [
    ({"gain": 0.0}, r"'gain' = 0.0 is out of range; allowed: \(0.0, inf\) 1/s"),
    ({"gain": float("nan")}, "finite"),
    ({"gain": "x"}, "must be a number"),
    ({"gain": True}, "must be a number"),
    ({"mode": "c"}, "one of 'a', 'b'"),
    ({"vec": [0.0, 2.0]}, r"vec\[1\].*out of range"),
    ({"vec": [0.0]}, "must have 2 values"),
    ({"flag": 1}, "must be a bool"),
    ({"count": 2.5}, "integer"),
    ({"nope": 1}, "unknown parameter"),
])
def test_bad_values_name_parameter_and_range(values, match):
    with pytest.raises(ParameterError, match=match):
        S.resolve(values, n_joints=2)


def test_ros2_layout_merges_wildcard_and_node_sections(tmp_path):
    path = write(tmp_path, """
        /**:
          ros__parameters:
            a: 1
            group:
              b: 2.0
        my_node:
          ros__parameters:
            a: 5
        other:
          ros__parameters:
            c: 3
    """)
    assert load_param_file(path, "my_node") == {"a": 5, "group.b": 2.0}
    assert load_param_file(path) == {"a": 1, "group.b": 2.0}


@pytest.mark.parametrize("text, match", [
    ("x: {a: 1}\n", "no 'ros__parameters'"),
    ("- 1\n- 2\n", "top level must be a mapping"),
    ("/**: {ros__parameters: {a: 1}, extra: 2}\n", "unknown keys"),
    ("/**: {ros__parameters: [1]}\n", "must be a mapping"),
    ("a: [\n", "not valid YAML"),
])
def test_malformed_files_raise(tmp_path, text, match):
    with pytest.raises(ParameterError, match=match):
        load_param_file(write(tmp_path, text))


def test_missing_file_raises(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        load_param_file(str(tmp_path / "missing.yaml"))


def test_paper_config_loads_and_rejects_bad_values(tmp_path):
    exp, gains = load_paper_config()
    assert exp.controllers == ("smc", "t2f_sfosmc", "aismc", "adbsmc")
    assert gains["adbsmc"]["alpha"] == [18.0, 20.0]
    with pytest.raises(ParameterError, match="adbsmc.delta"):
        load_paper_config(overrides={"adbsmc.delta": 2.0})
    with pytest.raises(ParameterError, match="unknown parameter.*'durashun'"):
        load_paper_config(overrides={"durashun": 1.0})
    with pytest.raises(ParameterError, match="unknown controller 'pid'"):
        load_paper_config(overrides={"controllers": ["pid"]})
