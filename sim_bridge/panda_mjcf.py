"""A MuJoCo MJCF of the Franka Panda (or the FR3) built from its URDF at run time, cached.

``build_panda_mjcf(...)`` translates the URDF tree itself (MuJoCo's own import rounds inertials), so the
plant and the controller's Pinocchio model share one description: M(q) and G(q) agree to 1e-14.
Inertials verbatim, visuals dropped, STL collision meshes kept (the FR3 has none offline: no contacts),
unlimited hinges (FCI checks limits), fingers welded, no actuators (torque via ``qfrc_applied``),
optional floor and payload. Cached under ``$ADBSMC_CACHE_DIR/mjcf`` (else ``~/.cache/adbsmc_ros/mjcf``),
keyed by a hash of the URDF, the options and the mujoco version; written atomically.
:data:`ROBOT_MJCF` names each robot's URDF, hand and joints. docs/sim_bridge.md.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

__all__ = [
    "ARMATURE_FR3",
    "ARM_JOINTS",
    "ROBOT_MJCF",
    "FLOOR_GEOM",
    "PAYLOAD_BODY",
    "build_panda_mjcf",
    "load_panda_model",
    "mjcf_cache_dir",
]

_BUILDER_VERSION = "1"

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Reflected rotor inertia [kg·m²]: Franka's FR3 values as quoted by Drake (PANDA.md).
ARMATURE_FR3 = (0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055)
PAYLOAD_BODY = "payload"
PAYLOAD_PARENT = "panda_link8"
#: Per robot: arm joints, the flange body (payload parent), the hand / K-frame body (O_F_ext_hat_K, the
#: default wrench body) and the MJCF model name. The FR3 URDF has no hand: its K frame is the flange
#: ``fr3_link8``, whose origin is the Panda's ``panda_hand`` origin (both 0.107 m along link 7's z).
ROBOT_MJCF = {
    "panda": {"arm_joints": ARM_JOINTS, "flange": PAYLOAD_PARENT, "hand": "panda_hand", "model": "panda_adbsmc"},
    "fr3": {"arm_joints": tuple(f"fr3_joint{i}" for i in range(1, 8)), "flange": "fr3_link8", "hand": "fr3_link8",
            "model": "fr3_adbsmc"},
}
FLOOR_GEOM = "floor"
#: Radius [m] of the solid sphere whose inertia the payload gets (2/5 m r² about each axis).
PAYLOAD_RADIUS = 0.03


def mjcf_cache_dir() -> str:
    """A writable cache folder for generated MJCF files."""
    candidates = []
    if os.environ.get("ADBSMC_CACHE_DIR"):
        candidates.append(os.path.join(os.environ["ADBSMC_CACHE_DIR"], "mjcf"))
    candidates.append(os.path.join(os.path.expanduser("~"), ".cache", "adbsmc_ros", "mjcf"))
    candidates.append(os.path.join(tempfile.gettempdir(), "adbsmc_ros_mjcf"))
    for path in candidates:
        try:
            os.makedirs(path, exist_ok=True)
            if os.access(path, os.W_OK):
                return path
        except OSError:
            continue
    raise OSError(f"no writable cache folder among {candidates}")


def _floats(text: str | None, count: int, default: float = 0.0) -> np.ndarray:
    if text is None:
        return np.full(count, default)
    values = np.array([float(v) for v in text.split()])
    if values.size != count:
        raise ValueError(f"URDF: expected {count} numbers, got {text!r}")
    return values


def _rpy_to_quat(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes X, Y, Z: R = Rz(y) Ry(p) Rx(r)) -> MuJoCo quat (w, x, y, z)."""
    r, p, y = 0.5 * np.asarray(rpy, float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _pose_attrs(origin) -> dict[str, str]:
    if origin is None:
        return {}
    out = {}
    xyz = _floats(origin.get("xyz"), 3)
    rpy = _floats(origin.get("rpy"), 3)
    if np.any(xyz != 0.0):
        out["pos"] = _fmt(xyz)
    if np.any(rpy != 0.0):
        out["quat"] = _fmt(_rpy_to_quat(rpy))
    return out


def _urdf_to_mjcf(
    urdf_text: str,
    meshdir: str,
    *,
    timestep: float,
    integrator: str,
    armature,
    damping: float,
    payload_mass: float,
    payload_com,
    floor: bool,
    self_collision: bool,
    robot: str = "panda",
) -> str:
    """Translate the URDF tree to MJCF at full float precision (``repr``), with our edits.

    (MuJoCo's own URDF import followed by ``mj_saveLastXML`` rounds masses and inertias to 6
    significant digits, a 4e-5 N·m gravity mismatch against Pinocchio, hence this translator.)
    Inertials use ``fullinertia`` in the URDF inertial frame; MuJoCo diagonalises them.
    """
    urdf = ET.fromstring(urdf_text)
    links = {link.get("name"): link for link in urdf.findall("link")}
    joints = urdf.findall("joint")
    children: dict[str, list] = {}
    child_links = set()
    for joint in joints:
        parent = joint.find("parent").get("link")
        child = joint.find("child").get("link")
        children.setdefault(parent, []).append(joint)
        child_links.add(child)
    roots = [name for name in links if name not in child_links]
    if len(roots) != 1:
        raise ValueError(f"URDF must have one root link, has {roots}")
    rob = ROBOT_MJCF[robot]
    arm_joints, payload_parent = rob["arm_joints"], rob["flange"]
    arm = [j.get("name") for j in joints if j.get("name") in arm_joints]
    if sorted(arm) != sorted(arm_joints):
        raise ValueError(f"URDF lacks arm joints {sorted(set(arm_joints) - set(arm))}")
    armature = np.zeros(7) if armature is None else np.asarray(armature, float)

    mujoco_el = ET.Element("mujoco", {"model": rob["model"]})
    ET.SubElement(mujoco_el, "compiler", {
        "angle": "radian", "meshdir": meshdir, "inertiafromgeom": "false", "balanceinertia": "false",
        "autolimits": "true",
    })
    ET.SubElement(mujoco_el, "option", {"timestep": repr(float(timestep)), "integrator": integrator})
    asset = ET.SubElement(mujoco_el, "asset")
    worldbody = ET.SubElement(mujoco_el, "worldbody")
    meshes: dict[str, str] = {}
    # arm geoms: contype 1; conaffinity 1 only with self collision; floor: contype 0, conaffinity 1.
    # MuJoCo collides a pair when (contype_a & conaffinity_b) or (contype_b & conaffinity_a).
    geom_filter = {"contype": "1", "conaffinity": "1" if self_collision else "0"}

    def add_link(name: str, parent_el, joint=None):
        link = links[name]
        attrs = {"name": name}
        if joint is not None:
            attrs.update(_pose_attrs(joint.find("origin")))
        body = ET.SubElement(parent_el, "body", attrs)
        inertial = link.find("inertial")
        if inertial is not None:
            mass = float(inertial.find("mass").get("value"))
            if mass > 0.0:
                inertia = inertial.find("inertia")
                full = [float(inertia.get(k, 0.0)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
                iattrs = {"mass": repr(mass), "fullinertia": _fmt(full)}
                pose = _pose_attrs(inertial.find("origin"))
                iattrs["pos"] = pose.get("pos", "0 0 0")
                if "quat" in pose:
                    iattrs["quat"] = pose["quat"]
                ET.SubElement(body, "inertial", iattrs)
        if joint is not None and joint.get("name") in arm_joints:
            if joint.get("type") not in ("revolute", "continuous"):
                raise ValueError(f"arm joint {joint.get('name')} must be revolute")
            i = arm_joints.index(joint.get("name"))
            axis = joint.find("axis")
            jattrs = {
                "name": joint.get("name"), "type": "hinge",
                "axis": _fmt(_floats(axis.get("xyz"), 3) if axis is not None else [1.0, 0.0, 0.0]),
                "limited": "false", "damping": repr(float(damping)), "armature": repr(float(armature[i])),
            }
            limit = joint.find("limit")
            if limit is not None and limit.get("lower") is not None:
                jattrs["range"] = f"{float(limit.get('lower'))!r} {float(limit.get('upper'))!r}"  # info only
            ET.SubElement(body, "joint", jattrs)
        # other joints (fingers, flange, tcp) are welded: no <joint>, fingers at q = 0.
        for k, collision in enumerate(link.findall("collision")):
            geometry = collision.find("geometry")
            gattrs = {"name": f"{name}_collision{k}", **_pose_attrs(collision.find("origin")), **geom_filter}
            shape = next(iter(geometry))
            if shape.tag == "mesh":
                fname = os.path.basename(shape.get("filename", ""))
                if not os.path.exists(os.path.join(meshdir, fname)):
                    raise FileNotFoundError(f"collision mesh {fname} not found in {meshdir}")
                mesh_name = os.path.splitext(fname)[0]
                if mesh_name not in meshes:
                    meshes[mesh_name] = fname
                    ET.SubElement(asset, "mesh", {"name": mesh_name, "file": fname})
                gattrs.update(type="mesh", mesh=mesh_name)
            elif shape.tag == "box":
                gattrs.update(type="box", size=_fmt(0.5 * _floats(shape.get("size"), 3)))
            elif shape.tag == "cylinder":
                gattrs.update(type="cylinder", size=_fmt([float(shape.get("radius")), 0.5 * float(shape.get("length"))]))
            elif shape.tag == "sphere":
                gattrs.update(type="sphere", size=_fmt([float(shape.get("radius"))]))
            else:
                raise ValueError(f"URDF collision shape {shape.tag} not supported")
            ET.SubElement(body, "geom", gattrs)
        if name == payload_parent and payload_mass > 0.0:
            pbody = ET.SubElement(body, "body", {"name": PAYLOAD_BODY, "pos": _fmt(payload_com)})
            inertia = 0.4 * payload_mass * PAYLOAD_RADIUS**2
            ET.SubElement(pbody, "inertial", {"pos": "0 0 0", "mass": repr(float(payload_mass)),
                                              "diaginertia": _fmt([inertia] * 3)})
        for child_joint in children.get(name, []):
            add_link(child_joint.find("child").get("link"), body, child_joint)

    add_link(roots[0], worldbody)
    if floor:
        ET.SubElement(worldbody, "geom", {"name": FLOOR_GEOM, "type": "plane", "size": "0 0 0.05",
                                          "contype": "0", "conaffinity": "1"})
    if payload_mass > 0.0 and payload_parent not in links:
        raise ValueError(f"payload parent {payload_parent} not in the URDF")
    ET.indent(mujoco_el)
    return ET.tostring(mujoco_el, encoding="unicode")


def build_panda_mjcf(
    *,
    timestep: float = 0.0005,
    integrator: str = "Euler",
    armature=None,
    damping: float = 0.0,
    payload_mass: float = 0.0,
    payload_com=(0.0, 0.0, 0.0),
    floor: bool = True,
    self_collision: bool = False,
    urdf_path: str | None = None,
    cache_dir: str | None = None,
    robot: str = "panda",
) -> str:
    """Return the path of a cached MJCF of the Panda (``robot="fr3"``: the FR3) built with these options.

    Parameters
    ----------
    timestep : physics step [s].
    integrator : MuJoCo integrator name (``Euler``, ``implicitfast``, ``implicit``, ``RK4``).
    armature : 7 reflected rotor inertias [kg·m²], or None for none.
    damping : viscous joint damping [N·m·s/rad] for every arm joint (default 0).
    payload_mass : unmodelled payload [kg] (0: no payload body).
    payload_com : its centre of mass [m] in the flange frame (``panda_link8`` / ``fr3_link8``).
    floor : add a ground plane at z = 0 (the robot base stands on it).
    self_collision : let non-adjacent arm links collide with each other (off by default: the real
        robot avoids self-collision in its controller, and arm–floor pairs keep collision cheap).
    robot : ``panda`` or ``fr3`` (:data:`ROBOT_MJCF`); picks the default URDF and the joint names.
    """
    import mujoco

    if robot not in ROBOT_MJCF:
        raise ValueError(f"robot must be one of {', '.join(ROBOT_MJCF)}, got {robot!r}")
    if urdf_path is None:
        if robot == "fr3":
            from adbsmc_ros.core.robots import fr3_urdf_path

            urdf_path = fr3_urdf_path()
        else:
            from adbsmc_ros.core.models import panda_urdf_path

            urdf_path = panda_urdf_path()
    with open(urdf_path, encoding="utf-8") as fh:
        urdf_text = fh.read()
    meshdir = os.path.normpath(os.path.join(os.path.dirname(urdf_path), "..", "meshes", "collision"))
    options = {
        "timestep": float(timestep),
        "integrator": str(integrator),
        "armature": None if armature is None else [float(a) for a in armature],
        "damping": float(damping),
        "payload_mass": float(payload_mass),
        "payload_com": [float(c) for c in payload_com],
        "floor": bool(floor),
        "self_collision": bool(self_collision),
        "meshdir": meshdir,
        "mujoco": mujoco.__version__,
        "builder": _BUILDER_VERSION,
    }
    if robot != "panda":  # (the Panda's key stays what it was)
        options["robot"] = robot
    if armature is not None and len(options["armature"]) != 7:
        raise ValueError(f"armature needs 7 values, got {len(options['armature'])}")
    if len(options["payload_com"]) != 3:
        raise ValueError("payload_com needs 3 values")
    key = hashlib.sha256((urdf_text + json.dumps(options, sort_keys=True)).encode()).hexdigest()[:20]
    folder = cache_dir or mjcf_cache_dir()
    path = os.path.join(folder, f"{robot}_{key}.xml")
    if os.path.exists(path):
        return path
    os.makedirs(folder, exist_ok=True)
    xml = _urdf_to_mjcf(
        urdf_text,
        meshdir,
        timestep=timestep,
        integrator=integrator,
        armature=armature,
        damping=damping,
        payload_mass=payload_mass,
        payload_com=payload_com,
        floor=floor,
        self_collision=self_collision,
        robot=robot,
    )
    mujoco.MjModel.from_xml_string(xml)  # validate before caching
    fd, tmp = tempfile.mkstemp(suffix=".xml.tmp", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(xml)
    os.replace(tmp, path)  # atomic: concurrent builders never see a half-written file
    return path


def load_panda_model(**options):
    """``mujoco.MjModel`` of :func:`build_panda_mjcf` (same keyword options)."""
    import mujoco

    return mujoco.MjModel.from_xml_path(build_panda_mjcf(**options))
