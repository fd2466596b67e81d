"""Render a physics closed-loop run to mp4 (simulate first, then render the finished trajectory).

``python -m sim.render ROBOT --controller FILE.json --out renders/NAME.mp4
[--seconds T] [--size WxH] [--agents N] [--fps F] [--seed S]``

Any registered robot (:mod:`sim.robots`); its camera, edge width and lift come from the robot.
Off-screen with ``mujoco.Renderer`` (MUJOCO_GL=egl on a machine without a display: the entry
point sets it when nothing else was chosen; a program importing this module sets it itself
before MuJoCo is imported), frames streamed into
``mediapy.VideoWriter`` (ffmpeg from imageio-ffmpeg). Each frame shows the current graph's
edges between communicating agents (so switching is visible), trails of the recent motion and
an overlay with time, sigma, the delay and the consensus error. The video is written to a temp
file and moved into place only when complete.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402

import lpvctrl  # noqa: E402

from ._cli import check_output  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["RenderError", "parse_size", "ensure_ffmpeg", "TextOverlay", "render_trajectory",
           "render", "main"]

EDGE_RGBA = np.array([0.1, 0.8, 0.3, 0.9], dtype=np.float32)
TRAIL_SECONDS = 3.0
TRAIL_STRIDE_S = 0.1


class RenderError(RuntimeError):
    """Rendering cannot proceed (no OpenGL, no ffmpeg); the message says what to do."""


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H), each 16..4096."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"--size: expected each side in [16, 4096] pixels, got {w}x{h}")
    return w, h


def ensure_ffmpeg() -> str:
    """Point mediapy at an ffmpeg binary (imageio-ffmpeg's, else one on PATH); RenderError if none."""
    path = None
    try:
        import imageio_ffmpeg

        path = imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # noqa: BLE001 - any failure means "not available from imageio-ffmpeg"
        path = None
    if not path or not Path(path).exists():
        path = shutil.which("ffmpeg")
    if not path:
        raise RenderError("no ffmpeg found: install imageio-ffmpeg (pip) or ffmpeg (apt install ffmpeg)")
    import mediapy

    mediapy.set_ffmpeg(path)
    return path


def _make_renderer(model, width: int, height: int, max_geom: int):
    if model.vis.global_.offwidth < width or model.vis.global_.offheight < height:
        model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
        model.vis.global_.offheight = max(height, model.vis.global_.offheight)
    try:
        return mujoco.Renderer(model, height=height, width=width, max_geom=max_geom)
    except Exception as exc:  # noqa: BLE001 - GL failures come as several exception types
        gl = os.environ.get("MUJOCO_GL", "<unset>")
        loaded = sys.modules.get("mujoco.rendering.classic.gl_context")
        if loaded is not None and getattr(loaded, "_MUJOCO_GL", None) is not None:
            gl = getattr(loaded, "_MUJOCO_GL") or "<unset when MuJoCo's GL module loaded>"
        raise RenderError(
            f"could not create an OpenGL context for off-screen rendering (MUJOCO_GL={gl}): {exc}. "
            "Set MUJOCO_GL=egl (or MUJOCO_GL=osmesa) in the environment before Python starts, e.g. "
            "`MUJOCO_GL=egl python -m sim.render ...`"
        ) from exc


class TextOverlay:
    """Draws text into RGB frames with glyphs rasterised once by matplotlib's Agg backend.

    size_px: glyph height in pixels. ``draw(frame, lines, xy)`` composites white text on a dark
    translucent box, in place; frame (H, W, 3) uint8.
    """

    _cache: dict[tuple[int, str], np.ndarray] = {}  # (size_px, char) -> alpha mask, shared

    def __init__(self, size_px: int = 16):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.h = int(size_px)
        self.w = int(round(0.62 * size_px))
        self._fig = Figure(figsize=(self.w / 100, self.h / 100), dpi=100)
        self._fig.patch.set_alpha(0.0)
        self._canvas = FigureCanvasAgg(self._fig)

    def glyph(self, ch: str) -> np.ndarray:
        """Alpha mask (h, w) in [0, 1] for one character."""
        g = self._cache.get((self.h, ch))
        if g is None:
            self._fig.clear()
            self._fig.text(0.02, 0.22, ch, fontsize=self.h * 0.72 * 72 / 100,
                           family="DejaVu Sans Mono", color="white")
            self._canvas.draw()
            rgba = np.asarray(self._canvas.buffer_rgba())
            g = rgba[: self.h, : self.w, 3].astype(np.float32) / 255.0
            if g.shape != (self.h, self.w):
                g = np.pad(g, ((0, self.h - g.shape[0]), (0, self.w - g.shape[1])))
            self._cache[(self.h, ch)] = g
        return g

    def draw(self, frame: np.ndarray, lines: list[str], xy=(8, 8)) -> np.ndarray:
        x0, y0 = xy
        H, W = frame.shape[:2]
        width = max(len(s) for s in lines) * self.w + 8
        height = len(lines) * (self.h + 2) + 6
        x1, y1 = min(W, x0 + width), min(H, y0 + height)
        box = frame[y0:y1, x0:x1].astype(np.float32)
        frame[y0:y1, x0:x1] = (0.45 * box).astype(np.uint8)
        for li, line in enumerate(lines):
            y = y0 + 3 + li * (self.h + 2)
            for ci, ch in enumerate(line):
                x = x0 + 4 + ci * self.w
                if x + self.w > W or y + self.h > H:
                    break
                a = self.glyph(ch)[..., None]
                region = frame[y:y + self.h, x:x + self.w].astype(np.float32)
                frame[y:y + self.h, x:x + self.w] = (region * (1 - a) + 255.0 * a).astype(np.uint8)
        return frame


def _add_line(scene: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, rgba, width: float,
              kind=mujoco.mjtGeom.mjGEOM_CAPSULE) -> bool:
    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, np.float32))
    mujoco.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
    scene.ngeom += 1
    return True


def render_trajectory(traj, model: mujoco.MjModel, out: str | Path, size=(640, 480), fps: int = 30,
                      progress: bool = True, hq: bool = False) -> Path:
    """Render ``traj`` (a :class:`sim.closedloop.Trajectory` on ``model``) to ``out`` (mp4).

    Frames at ``fps`` from t = 0 to the end of the run; qpos is taken from the nearest control
    sample. Written to a temp file first; on any failure nothing is left at ``out``.
    hq: shadow mapping and 4x multisampling (each about 4x slower on a CPU rasteriser); off by
    default, so a CPU renders 640x480 at tens of frames per second.
    """
    import mediapy

    from .robots import get

    out = Path(out)
    if out.suffix.lower() != ".mp4":
        raise ValueError(f"--out: expected a .mp4 path, got {str(out)!r}")
    if fps < 1:
        raise ValueError(f"fps: expected a positive integer, got {fps}")
    ensure_ffmpeg()
    width, height = size
    n_frames = int(np.floor(traj.t[-1] * fps + 1e-9)) + 1
    N = traj.n_agents
    trail_len = int(round(TRAIL_SECONDS / TRAIL_STRIDE_S))
    stride = max(1, int(round(TRAIL_STRIDE_S / traj.control_dt)))
    max_geom = model.ngeom + 4 * N * N + N * (trail_len + 2) + 100
    if not hq:
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
    data = mujoco.MjData(model)
    overlay = TextOverlay(size_px=max(12, height // 30))
    e = traj.consensus_error()
    robot = get(traj.robot)
    cam = robot.camera(traj)
    lift = np.array([0.0, 0.0, float(robot.render_lift)])
    edge_w = float(robot.render_edge_width)
    trail_px = 2.0  # trails are GL lines (width in pixels): far cheaper than capsules on a CPU
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_frames, desc=f"render {out.name}", unit="frame", leave=False)
    try:
        with lpvctrl.atomic_output(out) as tmp, _make_renderer(model, width, height, max_geom) as renderer:
            with mediapy.VideoWriter(tmp, shape=(height, width), fps=fps) as writer:
                for f in range(n_frames):
                    t = f / fps
                    s = min(int(round(t / traj.control_dt)), traj.t.size - 1)
                    data.qpos[:] = traj.qpos[s]
                    mujoco.mj_kinematics(model, data)
                    pos = traj.positions[s]
                    robot.follow(cam, pos)
                    renderer.update_scene(data, camera=cam)
                    sc = renderer.scene
                    P = traj.patterns[traj.sigma[s]]
                    for i in range(N):
                        for j in range(i + 1, N):
                            if P[i, j] != 0:
                                _add_line(sc, pos[i] + lift, pos[j] + lift, EDGE_RGBA, edge_w)
                    k0 = max(0, s - trail_len * stride)
                    idx = np.arange(k0, s + 1, stride)
                    if idx.size >= 2:
                        for i in range(N):
                            hue = i / max(N, 1)
                            rgba = (0.9 - 0.6 * hue, 0.35 + 0.3 * hue, 0.2 + 0.7 * hue, 0.8)
                            pts = traj.positions[idx, i] + lift * 0.5
                            for a, b in zip(pts[:-1], pts[1:]):
                                _add_line(sc, a, b, rgba, trail_px, kind=mujoco.mjtGeom.mjGEOM_LINE)
                    frame = renderer.render().copy()
                    lines = [
                        f"t = {traj.t[s]:6.2f} s   sigma = {traj.sigma[s] + 1}   N = {N}",
                        f"tau = {traj.tau[s]:.3f} s   |x| rms = {e[s]:.3g}",
                    ]
                    overlay.draw(frame, lines)
                    writer.add_image(frame)
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def render(robot, controller_path, out, seconds: float | None = None, size=(640, 480),
           n_agents: int | None = None, fps: int = 30, seed: int = 0, progress: bool = True,
           hq: bool = False) -> Path:
    """Simulate ``robot``'s scenario with the controller file (None: the published gains of its
    plant), then render it to ``out``. Defaults (agents, seconds) are the robot's."""
    from .closedloop import load_controller_for, run_scenario
    from .robots import get
    from .scenes import build_scene

    r = get(robot)
    if n_agents is not None and n_agents < 2:
        raise ValueError(f"--agents: expected at least 2 agents, got {n_agents}")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"--seconds: expected a positive duration, got {seconds}")
    if Path(out).suffix.lower() != ".mp4":
        raise ValueError(f"--out: expected a .mp4 path, got {str(out)!r}")
    ctrl, plant = load_controller_for(r, controller_path)
    ensure_ffmpeg()
    traj = run_scenario(r, ctrl, n_agents, seconds or r.default("render_seconds"), rng=seed, plant=plant,
                        progress=progress)
    model = build_scene(r, traj.n_agents).model
    return render_trajectory(traj, model, out, size=size, fps=fps, progress=progress, hq=hq)


def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.render", description=__doc__.splitlines()[0])
    ap.add_argument("robot", metavar="ROBOT", help=f"a registered robot: {', '.join(names())}")
    ap.add_argument("--controller", required=True, help="controller JSON file, or 'published'")
    ap.add_argument("--out", required=True, help="output .mp4")
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (default 640x480)")
    ap.add_argument("--agents", type=int, default=None, help="number of agents (>= 2)")
    ap.add_argument("--fps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--hq", action="store_true", help="shadows and multisampling (slower on CPU)")
    args = ap.parse_args(argv)
    try:
        if args.robot not in names():
            raise ValueError(f"robot: unknown robot {args.robot!r}; expected one of {names()}")
        check_output(args.out, ".mp4")
        size = parse_size(args.size)
        ctrl_path = None if args.controller == "published" else args.controller
        path = render(args.robot, ctrl_path, args.out, seconds=args.seconds, size=size,
                      n_agents=args.agents, fps=args.fps, seed=args.seed, progress=not args.no_progress,
                      hq=args.hq)
    except (ValueError, RenderError) as exc:
        print(f"sim.render: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sim.render: interrupted (no video written)", file=sys.stderr)
        return 130
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
