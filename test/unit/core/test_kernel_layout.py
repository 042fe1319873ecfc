"""How the kernels' constants are laid out (docs/speed.md, "The compiled path").

Each kernel reads its constants as a C struct declared from one X-macro list (adbsmc_ros/core/csrc/
kconsts.h); the Python side packs them from its own (name, length) table (adbsmc_ros.core.compiled.pack).
The extension exports the struct's layout — (name, offset, size) per field for n joints, generated from
that same list (``_layout``) — and every table must give exactly it: a field added, removed, renamed,
resized or moved on one side only fails here (instead of shifting every constant after it in silence).
"""
from __future__ import annotations

import numpy as np
import pytest

from adbsmc_ros.core import compiled
from adbsmc_ros.core.controllers.adbsmc import ADBSMC_CONSTANTS
from adbsmc_ros.core.controllers.aismc import AISMC_CONSTANTS
from adbsmc_ros.core.controllers.ctpd import CTPD_CONSTANTS
from adbsmc_ros.core.controllers.impedance import IMPEDANCE_CONSTANTS
from adbsmc_ros.core.controllers.smc import SMC_CONSTANTS
from adbsmc_ros.core.controllers.t2f_sfosmc import T2F_CONSTANTS
from adbsmc_ros.core.models import TWO_LINK_CONSTANTS
from adbsmc_ros.core.references import SINUSOID_CONSTANTS
from adbsmc_ros.fci.rules import FCI_CONSTANTS
from sim_bridge.panda_plant import FRICTION_CONSTANTS
from sim_bridge.two_link_plant import PAPER_W_CONSTANTS, PLANT_CONSTANTS

#: (extension, the kernel's name in its _layout, the Python table)
TABLES = [
    ("adbsmc_ros.core._kernels", "adbsmc", ADBSMC_CONSTANTS),
    ("adbsmc_ros.core._kernels", "smc", SMC_CONSTANTS),
    ("adbsmc_ros.core._kernels", "aismc", AISMC_CONSTANTS),
    ("adbsmc_ros.core._kernels", "t2f", T2F_CONSTANTS),
    ("adbsmc_ros.core._kernels", "impedance", IMPEDANCE_CONSTANTS),
    ("adbsmc_ros.core._kernels", "ctpd", CTPD_CONSTANTS),
    ("adbsmc_ros.core._kernels", "two_link", TWO_LINK_CONSTANTS),
    ("adbsmc_ros.core._kernels", "sinusoid", SINUSOID_CONSTANTS),
    ("adbsmc_ros.fci._fci_kernels", "fci", FCI_CONSTANTS),
    ("sim_bridge._plant_kernels", "gaz", FRICTION_CONSTANTS),
    ("sim_bridge._plant_kernels", "twolink_plant", PLANT_CONSTANTS),
    ("sim_bridge._plant_kernels", "paper_w", PAPER_W_CONSTANTS),
]
JOINTS = (1, 2, 7)  # a per-joint length and a fixed one differ at each (n = 1 makes "n" and 1 alike: 2, 7 do not)

compiled_only = pytest.mark.skipif(not compiled.enabled(), reason=f"compiled path off: {compiled.why_not()}")


@compiled_only
@pytest.mark.parametrize("module,kernel,table", TABLES, ids=[t[1] for t in TABLES])
def test_the_python_table_is_the_c_struct(module, kernel, table):
    c_layout = compiled.load(module)._layout
    for n in JOINTS:
        assert compiled.layout(table, n) == c_layout(kernel, n), f"{kernel}, n = {n}"


@compiled_only
def test_the_comparison_fails_for_a_field_on_one_side_only():
    """The check above can fail: a field added, dropped, resized or two swapped on the Python side."""
    c = compiled.load("adbsmc_ros.core._kernels")._layout("smc", 7)
    assert compiled.layout(SMC_CONSTANTS, 7) == c
    for changed in (SMC_CONSTANTS + (("extra", 1),), SMC_CONSTANTS[:-1], SMC_CONSTANTS[:-1] + (("phi", 2),),
                    (SMC_CONSTANTS[1], SMC_CONSTANTS[0]) + SMC_CONSTANTS[2:]):
        assert compiled.layout(changed, 7) != c
    with pytest.raises(KeyError, match="no kernel"):
        compiled.load("adbsmc_ros.core._kernels")._layout("nope", 7)


def test_the_plant_arm_is_the_two_link_table():
    assert dict(PLANT_CONSTANTS)["arm"] == compiled.layout(TWO_LINK_CONSTANTS, 2)[-1][1] + 1 == len(TWO_LINK_CONSTANTS)


def test_pack_lays_out_by_the_table_and_refuses_what_does_not_fit():
    table = (("a", "2n"), ("b", 1), ("c", 3), ("d", "n"))
    v = compiled.pack(table, 2, a=[1.0, 2.0, 3.0, 4.0], b=5.0, c=np.array([6.0, 7.0, 8.0]), d=(9.0, 10.0))
    assert v.dtype == np.float64 and v.tolist() == [float(x) for x in range(1, 11)]
    assert compiled.layout(table, 2) == (("a", 0, 4), ("b", 4, 1), ("c", 5, 3), ("d", 8, 2))
    with pytest.raises(ValueError, match="'a' has 3 values"):
        compiled.pack(table, 2, a=[1.0, 2.0, 3.0], b=5.0, c=[6.0, 7.0, 8.0], d=[9.0, 10.0])
    with pytest.raises(ValueError, match=r"missing \['d'\]"):
        compiled.pack(table, 2, a=[1.0] * 4, b=5.0, c=[6.0, 7.0, 8.0])
    with pytest.raises(ValueError, match="unknown"):
        compiled.pack(table, 2, a=[1.0] * 4, b=5.0, c=[6.0, 7.0, 8.0], d=[9.0, 10.0], e=1.0)


def test_every_controller_packs_what_its_kernel_reads(panda_model):
    """The objects' packed vectors have their table's size for their n (the kernels check it too)."""
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.controllers import CONTROLLERS

    tables = {"adbsmc": ADBSMC_CONSTANTS, "smc": SMC_CONSTANTS, "aismc": AISMC_CONSTANTS, "t2f_sfosmc": T2F_CONSTANTS,
              "ctpd": CTPD_CONSTANTS}
    setup = load_panda_setup()
    for name in CONTROLLERS:
        ctrl = setup.make_controller(name, panda_model)
        if not ctrl.compiled:
            continue
        table = tables.get(name, IMPEDANCE_CONSTANTS if "impedance" in name else None)
        assert table is not None, name
        assert ctrl._consts.shape == (compiled.layout(table, 7)[-1][1] + compiled.layout(table, 7)[-1][2],), name
