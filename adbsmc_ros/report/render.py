"""``adbsmc render BAG --mp4 OUT.mp4``: a video of a run from its bag (also ``adbsmc run --video``).

MuJoCo renders the bag's joint states offscreen on the plant's own MJCF (:func:`sim_bridge.panda_mjcf.
build_panda_mjcf` with the plant's default options, so the frames show what was simulated; the FR3
model has no geometry, so its links are drawn as capsules between the joint frames) at ``fps`` frames
per second of sim time: frame i shows the state sampled at t_i = i / fps (the last sample at or before
t_i), the impact force as a red arrow onto its body while it acts (from the bag's
``/mujoco_bridge/disturbance_wrench``, else recomputed from the scenario), and under the arm the run's
tracking error max_j |e_j| (t) with a cursor at t_i. Frames are encoded to H.264 MP4 by the ffmpeg
binary that the ``imageio-ffmpeg`` wheel ships.

The OpenGL context is chosen once per process when mujoco is imported, so the rendering runs in a
child process (``python -m adbsmc_ros.report.render --worker SPEC``) with ``MUJOCO_GL=egl``
(headless EGL, Debian's libegl1 + libegl-mesa0), and with ``osmesa`` (libosmesa6) when EGL fails;
``MUJOCO_GL`` set by the caller is tried first. docs/report.md.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

__all__ = ["command", "render_video", "render_still", "frame_times", "frame_indices", "FPS", "SIZE", "GL_BACKENDS"]

FPS = 30
SIZE = (640, 480)  # width, height (multiples of 16: H.264 macro blocks)
STRIP = 96          # px of the error strip at the bottom
HEADER = 26         # px of the text line at the top
GL_BACKENDS = ("egl", "osmesa")
GL_FAILED = 3       # the worker's exit code when no OpenGL context could be made
FORCE_SCALE = 0.03  # m of arrow per N (10 N → 0.3 m)


def frame_times(duration: float, fps: float = FPS) -> np.ndarray:
    """t_i = i / fps for the round(duration · fps) frames of a run of ``duration`` seconds."""
    n = int(round(duration * fps))
    return np.arange(n) / float(fps)


def frame_indices(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each frame time (1 ns slack for the float stamps)."""
    return np.clip(np.searchsorted(t, times + 1e-9, side="right") - 1, 0, len(t) - 1)


def _robot_of(joint_names) -> str:
    return "fr3" if str(joint_names[0]).startswith("fr3") else "panda"


def _spec(result, view_force=None, body="", fps=FPS, size=SIZE, title="") -> dict:
    """What the worker needs: the frames' q, force and the error trace (arrays), as plain data."""
    duration = float(result.t[-1] - result.t[0]) + float(result.info.get("control_dt") or 0.001)
    times = frame_times(duration, fps)
    idx = frame_indices(result.t - result.t[0], times)
    e = np.abs(result.e).max(axis=1)
    force = np.zeros((len(times), 3)) if view_force is None else np.asarray(view_force)[idx]
    return {"q": result.q[idx], "force": force, "body": body, "times": times, "sample_t": result.t[idx],
            "e_t": result.t - result.t[0], "e": e, "robot": _robot_of(result.joint_names), "fps": float(fps),
            "width": int(size[0]), "height": int(size[1]), "title": title}


def _disturbance_force(bag: str, result):
    """(force (N, 3) [N], body) of the run: the bag's wrench, else recomputed from the scenario."""
    from adbsmc_ros.report.run_view import disturbance_of, read_json, scenario_of
    from adbsmc_ros.report.bags import read_topics

    folder = os.path.dirname(os.path.abspath(bag).rstrip("/"))
    topics = {"disturbance_torque": "/mujoco_bridge/disturbance_torque",
              "disturbance_wrench": "/mujoco_bridge/disturbance_wrench"}
    data = read_topics(bag, list(topics.values()))
    d = disturbance_of(data, result, scenario_of(result.scenario, read_json(os.path.join(folder, "run.json"))), topics)
    return d.get("force"), d.get("body") or ""


def _run_worker(spec: dict, out: str, mode: str, log=None) -> dict:
    """Write ``spec`` to a temp .npz, run the worker on it (EGL, then OSMesa); return its JSON summary.
    The worker writes ``out`` under its partial name (:func:`~adbsmc_ros.report.outputs.partial_path`),
    renamed when complete; a write failure it (or its ffmpeg) reports is an
    :class:`~adbsmc_ros.report.outputs.OutputError` naming ``out``, and nothing is left there."""
    from . import outputs

    part = outputs.partial_path(out)
    with tempfile.TemporaryDirectory(prefix="adbsmc_render_") as tmp:
        path = os.path.join(tmp, "spec.npz")
        arrays = {k: v for k, v in spec.items() if isinstance(v, np.ndarray)}
        meta = {k: v for k, v in spec.items() if not isinstance(v, np.ndarray)}
        with outputs.writing(path, record=False):
            np.savez(path, __meta__=np.array(json.dumps(meta)), **arrays)
        tried = []
        order = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") in GL_BACKENDS else []
        order += [b for b in GL_BACKENDS if b not in order]
        for backend in order:
            env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            proc = subprocess.run([sys.executable, "-m", "adbsmc_ros.report.render", "--worker", path, part, mode],
                                  env=env, capture_output=True, text=True)
            why = outputs.reason_in_text(proc.stderr)  # ffmpeg may end "successfully" on a file it could not write
            if why is not None:
                for p in (part, out):
                    if os.path.exists(p):
                        os.unlink(p)
                raise outputs.OutputError(out, why)
            if proc.returncode == 0:
                with outputs.writing(out, partial=(part,)):
                    os.replace(part, out)
                summary = json.loads(proc.stdout.strip().splitlines()[-1])
                summary["gl"] = backend
                return summary
            if os.path.exists(part):
                os.unlink(part)
            tried.append(f"MUJOCO_GL={backend}: exit {proc.returncode}: {proc.stderr.strip()[-600:]}")
            if proc.returncode != GL_FAILED:
                break
        raise RuntimeError("rendering failed (" + "; ".join(tried) + "). Headless rendering needs EGL "
                           "(apt-get install libegl1 libegl-mesa0) or OSMesa (libosmesa6): make viz-deps")


def render_video(bag: str, out_mp4: str, fps: float = FPS, size=SIZE, log=print, result=None, **topics) -> dict:
    """Render the run in ``bag`` to ``out_mp4``; return {frames, fps, duration_s, wall_s, gl, bytes}."""
    from adbsmc_ros.core.controllers import LABELS

    from adbsmc_ros.report.bags import read_run

    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    t0 = time.monotonic()
    result = result or read_run(bag, **topics)
    force, body = _disturbance_force(bag, result)
    title = f"{LABELS.get(result.controller, result.controller)}, {result.scenario}"
    spec = _spec(result, force, body, fps, size, title)
    from .outputs import makedirs

    makedirs(os.path.dirname(os.path.abspath(out_mp4)))
    summary = _run_worker(spec, out_mp4, "video")
    summary.update({"wall_s": time.monotonic() - t0, "bytes": os.path.getsize(out_mp4), "path": out_mp4})
    if log:
        log(f"wrote {out_mp4}: {summary['frames']} frames at {fps:g} fps ({summary['duration_s']:.2f} s), "
            f"{summary['bytes'] / 1e6:.2f} MB, MUJOCO_GL={summary['gl']}, {summary['wall_s']:.1f} s")
    return summary


def render_still(q, out_png: str, robot: str = "panda", size=SIZE, force=None, body="") -> dict:
    """One frame of the 3-D view (no header, no strip: those are drawn by the video only) at joint
    positions ``q``, written as PNG — what a video frame's 3-D part must equal."""
    spec = {"q": np.asarray(q, float)[None, :], "force": np.zeros((1, 3)) if force is None else np.asarray(force)[None, :],
            "body": body, "times": np.zeros(1), "sample_t": np.zeros(1), "e_t": np.zeros(2), "e": np.zeros(2),
            "robot": robot, "fps": 1.0, "width": int(size[0]), "height": int(size[1]), "title": ""}
    return _run_worker(spec, out_png, "still")


# -- the worker (runs in the child process) --------------------------------------------------------------

def _scene_height(height: int) -> int:
    return height - STRIP - HEADER


class _Scene:
    """The plant's MJCF, coloured, a fixed camera, and the arrow/skeleton extras."""

    def __init__(self, robot: str, width: int, height: int):
        import mujoco

        from sim_bridge.panda_mjcf import ARMATURE_FR3, ROBOT_MJCF, build_panda_mjcf

        self.mj = mujoco
        # the plant's defaults (sim_bridge.panda_plant.PLANT_SCHEMA): same file as the simulation's
        path = build_panda_mjcf(timestep=0.0005, integrator="Euler", armature=ARMATURE_FR3, floor=True,
                                self_collision=False, robot=robot)
        m = mujoco.MjModel.from_xml_path(path)
        self.arm = ROBOT_MJCF[robot]["arm_joints"]
        self.hand = ROBOT_MJCF[robot]["hand"]
        for g in range(m.ngeom):
            name = m.geom(g).name
            if name == "floor":
                m.geom_rgba[g] = (0.80, 0.82, 0.86, 1.0)
            else:
                dark = any(k in name for k in ("link0", "hand", "finger", "link8"))
                m.geom_rgba[g] = (0.25, 0.26, 0.28, 1.0) if dark else (0.93, 0.93, 0.92, 1.0)
        m.vis.headlight.ambient[:] = (0.35, 0.35, 0.35)
        m.vis.headlight.diffuse[:] = (0.65, 0.65, 0.65)
        m.vis.headlight.specular[:] = (0.15, 0.15, 0.15)
        self.m, self.d = m, mujoco.MjData(m)
        self.has_geometry = any(m.geom_bodyid[g] > 0 for g in range(m.ngeom))
        self.qadr = [m.jnt_qposadr[m.joint(n).id] for n in self.arm]
        self.width, self.height = width, _scene_height(height)
        self.renderer = mujoco.Renderer(m, self.height, width)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (0.15, 0.0, 0.4)
        cam.distance, cam.azimuth, cam.elevation = 1.8, 135.0, -25.0
        self.cam = cam
        self.opt = mujoco.MjvOption()
        self.bodies = [m.body(i).name for i in range(m.nbody)]

    def render(self, q, force=None, body=""):
        mj, m, d = self.mj, self.m, self.d
        d.qpos[self.qadr] = q
        mj.mj_kinematics(m, d)
        r = self.renderer
        r.update_scene(d, camera=self.cam, scene_option=self.opt)
        scn = r.scene
        if not self.has_geometry:  # the FR3 MJCF has no geoms: capsules between the joint frames
            chain = [m.body(n).id for n in self.bodies if n and n != "world"]
            for a, b in zip(chain[:-1], chain[1:]):
                self._connector(scn, mj.mjtGeom.mjGEOM_CAPSULE, 0.045, d.xpos[a], d.xpos[b], (0.9, 0.9, 0.88, 1))
        if force is not None and np.linalg.norm(force) > 1e-9:
            bid = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, body or self.hand)
            if bid >= 0:
                tip = np.array(d.xpos[bid])
                f = np.asarray(force, float)
                self._connector(scn, mj.mjtGeom.mjGEOM_ARROW, 0.012, tip - FORCE_SCALE * f, tip, (0.85, 0.05, 0.05, 1))
        return r.render()

    def _connector(self, scn, kind, width, a, b, rgba):
        mj = self.mj
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mj.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, np.float32))
        mj.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
        scn.ngeom += 1


def _strip_base(spec, width):
    """The error strip without the cursor: max_j |e_j| over the run, log-free linear scale."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, STRIP), (250, 250, 250))
    dr = ImageDraw.Draw(img)
    e_t, e = spec["e_t"], spec["e"]
    T = float(spec["times"][-1] + 1.0 / spec["fps"]) if len(spec["times"]) else float(e_t[-1])
    top = float(np.nanmax(e)) if np.isfinite(e).any() and np.nanmax(e) > 0 else 1.0
    x0, x1, y0, y1 = 8, width - 8, 16, STRIP - 6
    # min/max per pixel column, so a spike is never lost
    cols = np.clip(((e_t / max(T, 1e-9)) * (x1 - x0)).astype(int), 0, x1 - x0)
    hi = np.zeros(x1 - x0 + 1)
    np.maximum.at(hi, cols, np.nan_to_num(e))
    pts = [(x0 + i, y1 - (y1 - y0) * v / top) for i, v in enumerate(hi)]
    dr.line([(x0, y1), (x1, y1)], fill=(180, 180, 180))
    dr.line(pts, fill=(31, 119, 180), width=1)
    dr.text((x0, 2), f"tracking error max_j |e_j| [rad], full scale {top:.2e}", fill=(60, 60, 60))
    return img, (x0, x1, y0, y1, T)


def _worker(spec_path: str, out: str, mode: str) -> int:
    try:
        import mujoco  # noqa: F401  (the GL backend is chosen here, from MUJOCO_GL)
        from PIL import Image, ImageDraw

        with np.load(spec_path, allow_pickle=False) as z:
            spec = json.loads(str(z["__meta__"]))
            spec.update({k: z[k] for k in z.files if k != "__meta__"})
        w, h = spec["width"], spec["height"]
        try:
            scene = _Scene(spec["robot"], w, h)
            first = scene.render(spec["q"][0])
        except Exception as exc:  # noqa: BLE001 - no GL context on this backend: let the parent try the next
            print(f"no OpenGL context: {exc!r}", file=sys.stderr)
            return GL_FAILED
        if mode == "still":
            Image.fromarray(first).save(out)
            print(json.dumps({"frames": 1, "duration_s": 0.0}))
            return 0
        import imageio_ffmpeg

        strip, (x0, x1, y0, y1, T) = _strip_base(spec, w)
        writer = imageio_ffmpeg.write_frames(out, (w, h), fps=spec["fps"], codec="libx264", pix_fmt_out="yuv420p",
                                             quality=None, macro_block_size=16, ffmpeg_log_level="error",
                                             output_params=["-crf", "20", "-preset", "fast", "-movflags", "+faststart"])
        writer.send(None)
        n = len(spec["times"])
        for i in range(n):
            frame = Image.new("RGB", (w, h), (255, 255, 255))
            f = spec["force"][i]
            frame.paste(Image.fromarray(scene.render(spec["q"][i], f, spec["body"])), (0, HEADER))
            s = strip.copy()
            ds = ImageDraw.Draw(s)
            x = x0 + (x1 - x0) * float(spec["times"][i]) / max(T, 1e-9)
            ds.line([(x, y0 - 4), (x, y1)], fill=(214, 39, 40), width=2)
            frame.paste(s, (0, h - STRIP))
            dr = ImageDraw.Draw(frame)
            k = int(np.searchsorted(spec["e_t"], spec["sample_t"][i] - spec["sample_t"][0] + 1e-9, "right") - 1)
            e_now = float(spec["e"][max(k, 0)])
            text = f"{spec['title']}   t = {spec['times'][i]:6.3f} s   max|e| = {e_now:.2e} rad"
            if np.linalg.norm(f) > 1e-9:
                text += f"   impact {np.linalg.norm(f):.1f} N"
            dr.text((8, 7), text, fill=(20, 20, 20))
            writer.send(np.ascontiguousarray(np.asarray(frame)))
        writer.close()
        print(json.dumps({"frames": n, "duration_s": n / spec["fps"]}))
        return 0
    except Exception as exc:  # noqa: BLE001
        print(f"render worker failed: {exc!r}", file=sys.stderr)
        return 1


# -- CLI ----------------------------------------------------------------------------------------------------

def command(args) -> int:
    from adbsmc_ros.report.bags import BagError

    out = args.mp4 or os.path.join(os.path.dirname(os.path.abspath(args.bag).rstrip("/")), "video.mp4")
    try:
        render_video(args.bag, out, fps=args.fps, size=(args.width, args.height), state_topic=args.state_topic)
    except (BagError, FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"adbsmc render: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--worker":
        sys.exit(_worker(sys.argv[2], sys.argv[3], sys.argv[4]))
    sys.exit("usage: python -m adbsmc_ros.report.render --worker SPEC.npz OUT video|still")
