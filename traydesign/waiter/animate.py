"""Pictures of a waiter run: a top-down animation and a camera still like the paper's Fig. 10.

The animation (GIF through matplotlib's PillowWriter, or MP4 when ffmpeg is installed) shows the
room, the people (red: hand up), the base with its heading, the path so far, the camera's field
of view, the tray's horizontal offset from the pivot (exaggerated 5x) and the current state.
The still shows the camera view during the first FOLLOW: hand-up masks black, hand-down masks
white (as in Fig. 10), and the servoing target (median column, median row of the mask) green.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from .camera import SyntheticDetector
from .fsm import FOLLOW, STATES

FPS = 10  #: frames per second of the animation
FRAME_STEP = 0.2  #: s of simulated time per frame (so it plays at 2x speed)
MAX_FRAMES = 1500  #: bound on the work: longer runs are sampled more coarsely
SWING_SCALE = 5.0  #: exaggeration of the tray's offset in the top-down view
SUFFIXES = (".gif", ".mp4")


def check_target(path: str | Path) -> Path:
    """The animation's file name, checked before any work: .gif or .mp4 (with ffmpeg), and a
    regular file (or nothing) in a folder that can be written (:func:`traydesign.io.check_writable`)."""
    from ..io import check_writable

    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise ValueError(f"animate: file must end in .gif or .mp4, got {str(p)!r}")
    if p.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError("animate: .mp4 needs ffmpeg on the PATH (use .gif)")
    return check_writable("animate", path, folder=False)


def still_path(path: str | Path) -> Path:
    """The camera still written beside the animation ``path``: ``x.gif`` -> ``x-camera.png``."""
    p = Path(path)
    return p.with_name(p.stem + "-camera.png")


def check_targets(path: str | Path) -> tuple[Path, Path]:
    """The animation and its camera still (:func:`still_path`), both checked before any work
    (``ValueError`` naming ``animate`` and the file): neither is written unless both can be."""
    from ..io import check_writable

    return check_target(path), check_writable("animate", still_path(path), folder=False)


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_room(ax, res) -> None:
    """Room outline, people and the home pose on ``ax`` (world frame, m)."""
    sc = res.scene
    w, h = sc.room.size
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.3", lw=1)
    hx, hy, hyaw = sc.base.home
    ax.plot(hx, hy, marker="s", mfc="none", color="0.5", ms=10)
    ax.annotate("home", (hx, hy), textcoords="offset points", xytext=(0, -16), ha="center", fontsize=7, color="0.4")
    for p in sc.people:
        ax.annotate(p.id, p.position, textcoords="offset points", xytext=(0, 12), ha="center", fontsize=7)
    ax.set_xlim(-0.2, w + 0.2)
    ax.set_ylim(-0.2, h + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def animate(res, path: str | Path) -> Path:
    """Write the top-down animation of ``res`` (:class:`~traydesign.waiter.demo.DemoResult`)."""
    from ..io import atomic_write_bytes

    p = check_target(path)
    atomic_write_bytes(p, animation_bytes(res, p.suffix.lower()))
    return p


def animation_bytes(res, suffix: str = ".gif") -> bytes:
    """The top-down animation of ``res`` as the bytes of a ``.gif`` or ``.mp4`` file (rendered
    in a private temporary folder: nothing is written beside the target)."""
    import tempfile

    from matplotlib import animation
    from matplotlib.patches import Circle, Polygon

    plt = _mpl()
    sc, sim = res.scene, res.sim
    dt = float(sim.meta["dt"])
    step = max(1, int(round(FRAME_STEP / dt)), int(math.ceil(len(sim.t) / MAX_FRAMES)))
    ks = np.arange(0, len(sim.t), step)
    xy, yaw = res.base_xy, res.yaw
    piv = sim.r[:, :2] + res.origin[:2]
    off = (sim.r_tray - sim.r)[:, :2] * SWING_SCALE
    swing = res.swing_deg
    tk = res.ticks
    fov = math.atan(sc.camera.cx / sc.camera.fx), math.atan((sc.camera.width - 1 - sc.camera.cx) / sc.camera.fx)
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=80)
    draw_room(ax, res)
    heads = [Circle(pp.position, 0.22, color="0.6") for pp in sc.people]
    for c in heads:
        ax.add_patch(c)
    path_line, = ax.plot([], [], color="tab:blue", lw=1)
    body = Polygon(np.zeros((4, 2)), closed=True, color="tab:blue", alpha=0.6)
    ax.add_patch(body)
    cone, = ax.plot([], [], color="tab:green", lw=0.8)
    tray_line, = ax.plot([], [], color="tab:orange", lw=2)
    tray_dot, = ax.plot([], [], "o", color="tab:orange", ms=4)
    text = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8, family="monospace",
                   bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none"})
    from .demo import hands_up

    def draw(k):
        t = float(sim.t[k])
        for c, up in zip(heads, hands_up(sc, res.meta["lowered_at"], t)):
            c.set_color("tab:red" if up else "0.6")
        path_line.set_data(xy[: k + 1, 0], xy[: k + 1, 1])
        c, s = math.cos(yaw[k]), math.sin(yaw[k])
        R = np.array([[c, -s], [s, c]])
        corners = np.array([[-0.35, -0.3], [0.35, -0.3], [0.45, 0.0], [0.35, 0.3], [-0.35, 0.3]])
        body.set_xy(xy[k] + corners @ R.T)
        far = 2.0
        left = piv[k] + far * (R @ [1.0, math.tan(fov[0])])
        right = piv[k] + far * (R @ [1.0, -math.tan(fov[1])])
        cone.set_data([left[0], piv[k, 0], right[0]], [left[1], piv[k, 1], right[1]])
        tray_line.set_data([piv[k, 0], piv[k, 0] + off[k, 0]], [piv[k, 1], piv[k, 1] + off[k, 1]])
        tray_dot.set_data([piv[k, 0] + off[k, 0]], [piv[k, 1] + off[k, 1]])
        j = min(int(np.searchsorted(tk["t"], t + 1e-9)) - 1, len(tk["t"]) - 1)
        state = STATES[int(tk["state"][max(j, 0)])]
        text.set_text(f"t = {t:5.1f} s  {state:<7s}\nswing {swing[k]:5.2f} deg (tray offset x{SWING_SCALE:g})\n"
                      f"s* = {sim.s_star[k]:+.3f} N")
        return heads + [path_line, body, cone, tray_line, tray_dot, text]

    anim = animation.FuncAnimation(fig, draw, frames=ks, blit=False)
    writer = animation.PillowWriter(fps=FPS) if suffix == ".gif" else animation.FFMpegWriter(fps=FPS)
    try:
        with tempfile.TemporaryDirectory(prefix="traydesign-animate-") as tmp:
            f = Path(tmp) / f"animation{suffix}"
            anim.save(str(f), writer=writer)
            return f.read_bytes()
    finally:
        plt.close(fig)


def still_step(res) -> int:
    """The simulator step of the camera still: midway through the first FOLLOW (else the start)."""
    tr = res.transitions
    for i, (t, s) in enumerate(tr):
        if s == FOLLOW:
            t_end = tr[i + 1][0] if i + 1 < len(tr) else float(res.sim.t[-1])
            return int(np.searchsorted(res.sim.t, 0.5 * (t + t_end)))
    return 0


def camera_picture(res, k: int | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """The camera view at simulator step ``k`` (default :func:`still_step`) as Fig. 10 shows it:
    image (H, W, 3, uint8) with hand-up masks black and hand-down masks white, the servoing
    target pixel ``(u, v)`` (NaN if no hand is up; the machine's rule: nearest the centre), and
    the time (s)."""
    from .servo import alpha_x

    k = still_step(res) if k is None else k
    frame = res.frame(k)
    cam = res.scene.camera
    dets = SyntheticDetector(cam.min_pixels, cam.min_hand_pixels).detect(frame)
    img = frame.rgb()
    for d in dets:
        img[d.mask] = 15 if d.hand_up else 245
    target = np.full(2, np.nan)
    ups = [d for d in dets if d.hand_up]
    if ups:
        d = min(ups, key=lambda d: abs(alpha_x(d.mask)))
        target = np.array([0.5 * (cam.width - 1) * (1.0 + alpha_x(d.mask)), float(np.median(np.nonzero(d.mask)[0]))])
    return img, target, float(res.sim.t[k])


def draw_camera(ax, img: np.ndarray, target: np.ndarray, t: float) -> None:
    """Draw a :func:`camera_picture` on ``ax``."""
    ax.imshow(img, interpolation="nearest")
    if np.all(np.isfinite(target)):
        ax.plot([target[0]], [target[1]], "o", color="lime", ms=12, mec="k")
    ax.set_title(f"camera at t = {t:.1f} s: hand-up black, hand-down white, target green", fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def camera_still(res, path: str | Path) -> Path:
    """Write the camera still (PNG) of ``res``."""
    from ..io import atomic_write_bytes, check_writable

    p = check_writable("camera still", path, folder=False)
    atomic_write_bytes(p, camera_still_bytes(res))
    return p


def camera_still_bytes(res) -> bytes:
    """The camera still (:func:`camera_picture`) as the bytes of a PNG file."""
    import io

    plt = _mpl()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    try:
        draw_camera(ax, *camera_picture(res))
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        return buf.getvalue()
    finally:
        plt.close(fig)


def write_pictures(res, path: str | Path) -> tuple[Path, Path]:
    """Write the animation ``path`` and its camera still (:func:`still_path`); both are checked
    (:func:`check_targets`) and rendered before either is written."""
    from ..io import atomic_write_bytes

    anim, still = check_targets(path)
    gif, png = animation_bytes(res, anim.suffix.lower()), camera_still_bytes(res)
    check_targets(path)  # again, after the rendering: refuse before writing either
    atomic_write_bytes(still, png)
    atomic_write_bytes(anim, gif)
    return anim, still
