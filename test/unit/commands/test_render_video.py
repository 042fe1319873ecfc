"""The run video (adbsmc_ros/report/render.py): frame count, frames that move, and a frame at a
known time equal to a render of the bag's q at that time.

Input: test/data/report/adbsmc_impact (3.3 s, the 10 N impact at 3.1 s). q comes from the bag read
with the ``mcap`` library (not the report's reader). The 3-D part of a frame is compared with a still
rendered from that q (``render_still``: no encoding, no frame timing); the only difference allowed is
H.264's (CRF 20) compression error. Headless OpenGL is EGL (libegl1, libegl-mesa0) or OSMesa
(libosmesa6); ``make viz-deps`` installs them, as .ci/run does.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from adbsmc_ros.report import render
from helpers.paths import DATA

BAG = os.path.join(DATA, "report", "adbsmc_impact", "bag")
FPS = 30
#: a pixel "differs" when a colour channel (0–255) differs by more than this: H.264 at CRF 20 leaves at most
#: ~37 levels on edges here, a moved link changes its edge pixels from arm white to floor grey (~100 levels)
PIXEL_TOL = 40
#: a frame equals a render when fewer than this fraction of its pixels differ (codec ringing on a few edges)
SAME_FRACTION = 1e-3


def _frames(path):
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(path)
    meta = next(gen)
    w, h = meta["size"]
    return meta, np.array([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen])


def _bag_q():
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(os.path.join(BAG, "bag.mcap"), "rb") as fh:
        for _s, _ch, _m, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/joint_states"]):
            out.setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, np.array(m.position))
    stamps = np.array(sorted(out))
    return (stamps - stamps[0]) * 1e-9, np.array([out[s] for s in stamps])


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("video") / "run.mp4")
    try:
        summary = render.render_video(BAG, path, fps=FPS, log=None)
    except RuntimeError as exc:
        if "EGL" in str(exc) and os.environ.get("CI") != "true":
            pytest.skip(f"no headless OpenGL here: {exc} (make viz-deps)")
        raise
    return path, summary


def _scene(frame):
    return frame[render.HEADER:render.HEADER + render._scene_height(frame.shape[0])].astype(float)


def _differs(a, b) -> float:
    """Fraction of pixels of two 3-D views that differ by more than PIXEL_TOL in some channel."""
    return float((np.abs(a - b).max(axis=2) > PIXEL_TOL).mean())


def test_video_has_duration_times_fps_frames(video):
    path, summary = video
    import imageio_ffmpeg

    t, _q = _bag_q()
    duration = t[-1] + 0.001  # 3300 samples of 1 ms
    n_expected = int(round(duration * FPS))
    assert summary["frames"] == n_expected == 99
    n, secs = imageio_ffmpeg.count_frames_and_secs(path)
    assert n == n_expected, "the file holds every frame"
    assert secs == pytest.approx(duration, abs=1.0 / FPS)
    meta, frames = _frames(path)
    assert len(frames) == n_expected and tuple(meta["size"]) == render.SIZE
    diffs = [np.abs(frames[i].astype(int) - frames[i - 1]).mean() for i in range(1, len(frames))]
    assert min(diffs) > 0.0, "every frame differs from the one before (time, cursor, moving arm)"
    moved = _differs(_scene(frames[15]), _scene(frames[75]))
    assert moved > 5 * SAME_FRACTION, f"the arm moves between 0.5 s and 2.5 s ({moved:.4f} of the pixels differ)"


@pytest.mark.parametrize("i", [30, 90])
def test_frame_at_a_known_time_matches_a_render_of_the_bags_q(video, tmp_path, i):
    from PIL import Image

    path, _ = video
    _meta, frames = _frames(path)
    t, q = _bag_q()
    t_i = i / FPS
    k = int(np.nonzero(t <= t_i + 1e-9)[0][-1])  # the last sample at or before the frame's time
    still = str(tmp_path / "still.png")
    render.render_still(q[k], still)
    ref = np.asarray(Image.open(still), dtype=float)
    got = _scene(frames[i])
    assert got.shape == ref.shape
    same = _differs(got, ref)
    assert same < SAME_FRACTION, f"frame {i} (t = {t_i:.3f} s): {same:.4f} of its pixels differ from a render of q(t)"
    other = str(tmp_path / "other.png")
    render.render_still(q[k + 1500] if k + 1500 < len(q) else q[k - 1500], other)
    far = _differs(got, np.asarray(Image.open(other), dtype=float))
    assert far > 5 * SAME_FRACTION, f"a render 1.5 s away differs in only {far:.4f} of the pixels: the check is blind"


def test_impact_arrow_drawn_only_while_the_force_acts(video):
    path, _ = video
    _meta, frames = _frames(path)

    def red(frame):
        s = _scene(frame)
        return int(np.sum((s[..., 0] > 150) & (s[..., 1] < 80) & (s[..., 2] < 80)))

    inside = [i for i in range(len(frames)) if 3.1 < i / FPS < 3.15]  # the half-sine pulse: 0 at 3.1 s, 50 ms long
    assert inside, "no frame falls inside the pulse"
    during = min(red(frames[i]) for i in inside)
    before = red(frames[int(2.9 * FPS)])
    after = red(frames[int(3.25 * FPS)])
    assert during > 50 and before == 0 and after == 0, (before, during, after)


def test_bad_fps_is_a_clear_error():
    with pytest.raises(ValueError, match="fps"):
        render.render_video(BAG, "/nonexistent/x.mp4", fps=0, log=None)


def test_osmesa_is_the_fall_back_when_egl_fails_and_renders_the_same(tmp_path, monkeypatch):
    """EGL made to fail (libglvnd finds no EGL vendor) → the worker reports no GL context and the
    parent renders with OSMesa; the still equals the EGL one."""
    from PIL import Image

    _t, q = _bag_q()
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    egl = render.render_still(q[500], str(tmp_path / "egl.png"))
    assert egl["gl"] == "egl"
    monkeypatch.setenv("__EGL_VENDOR_LIBRARY_FILENAMES", str(tmp_path / "no_such_vendor.json"))
    fb = render.render_still(q[500], str(tmp_path / "osmesa.png"))
    assert fb["gl"] == "osmesa"
    a = np.asarray(Image.open(tmp_path / "egl.png"), dtype=float)
    b = np.asarray(Image.open(tmp_path / "osmesa.png"), dtype=float)
    assert _differs(a, b) < SAME_FRACTION


def test_report_page_embeds_the_video_and_chromium_plays_it(video, tmp_path):

    from helpers import headless_browser

    if not headless_browser.available() and os.environ.get("CI") != "true":  # CI installs it: fail there
        pytest.skip("headless Chromium missing: run `make viz-deps`")
    from adbsmc_ros.report import html as html_report

    path, summary = video
    view = html_report.load_run_view(BAG)
    view.video = path
    page = html_report.write_html([view], str(tmp_path / "report.html"))
    with headless_browser.Browser(1400, 900, timeout=120.0) as b:
        b.load(page)
        b.wait_for("window.__report && window.__report.ready")
        duration = b.wait_for("(() => { const v = document.getElementById('run-video'); "
                              "return v && v.readyState >= 1 ? v.duration : 0; })()", timeout=60)
        assert b.errors == [], b.errors
    assert duration == pytest.approx(summary["duration_s"], abs=1.0 / FPS), "the embedded video decodes in the browser"
