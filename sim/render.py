"""Render a physics closed-loop run to mp4 (simulate first, then render the finished trajectory).

``python -m sim.render ROBOT --controller FILE.json [--out renders/NAME.mp4] [--seconds T]
[--size WxH] [--agents N] [--fps F] [--seed S] [--no-panel] [--visual-gain K] [--rerun FILE.rrd]
[--sheet SHEET.png [--sheet-times t1,...,t6]]``

Any registered robot (:mod:`sim.robots`); its view (camera, displayed pose, extra geometry) comes
from ``Robot.render_view`` (:class:`sim.view.RobotView`), its edge width and lift from the robot.
Off-screen with ``mujoco.Renderer`` (MUJOCO_GL=egl on a machine without a display: the entry
point sets it when nothing else was chosen; a program importing this module sets it itself
before MuJoCo is imported), frames streamed into ``mediapy.VideoWriter`` (ffmpeg from
imageio-ffmpeg). Each frame shows the current graph's edges between communicating agents (so
switching is visible), trails of the recent motion, an overlay with time, sigma, the delay and
the consensus error, the certified gamma with what it covers and whether the run stayed inside
its envelope ("envelope not monitored" when the run carries none), and beside the 3D view the
live plot panel of :mod:`sim.panel` (``--no-panel`` leaves it out). ``--sheet`` writes a 2x3
contact sheet of frames; ``--rerun`` a rerun recording (:mod:`sim.recording`). Every output is
written to a temp file and moved into place only when complete.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.render")  # an unavailable backend: one line and exit 2, not a traceback

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402

import lpvctrl  # noqa: E402

import numpy as np  # noqa: E402

from ._cli import check_output  # noqa: E402
from .view import RobotView, TextOverlay, add_disc, add_line, error_rgba  # noqa: E402,F401 - RobotView, TextOverlay kept importable from here

__all__ = ["RenderError", "parse_size", "ensure_ffmpeg", "TextOverlay", "render_trajectory",
           "render", "main"]

EDGE_RGBA = np.array([0.1, 0.8, 0.3, 0.9], dtype=np.float32)
#: ``render(robot, PHYSICAL, ...)``: the robot's physical, certified controller (the default of ``python -m sim.render``)
PHYSICAL = "physical"
#: the decades of |x_i| a large formation's discs span, green to red (log scale)
ERROR_DECADES = 3
#: the graph's edges of a large formation, under the robots' discs coloured by their errors
FAR_EDGE_RGBA = np.array([0.55, 0.55, 0.6, 0.6], dtype=np.float32)
TRAIL_SECONDS = 3.0
TRAIL_STRIDE_S = 0.1
#: the largest formation drawn with trails (beyond it: the graph's edges only)
TRAIL_MAX_AGENTS = 64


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


def _wrap(text: str, width: int, max_lines: int = 3) -> list[str]:
    import textwrap

    lines = textwrap.wrap(text, width=max(width, 20), subsequent_indent="  ") or [""]
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        lines[-1] = lines[-1][: max(width - 3, 1)] + "..."
    return lines


class FrameMaker:
    """Frames of a finished trajectory: the 3D view (``size``), with the plot panel
    (:class:`sim.panel.Panel`) beside it unless ``panel=False``.

    controller: the controller that ran (its gamma and certificate coverage are shown when the
    trajectory carries no envelope summary); box: (lower, upper) certified scheduling box drawn in
    the panel (default: the controller's); visual_gain: passed to the robot's view.
    plant: the LPV plant (what a certificate covers when the controller does not record it).
    renderer: an open ``mujoco.Renderer`` of ``size`` on ``model`` to draw with (the caller's: it
    stays open at exit; e.g. an environment that renders frame after frame); default: one of its own.
    ``frame(t)`` -> (H, W [+ panel width], 3) uint8; ``timing`` accumulates seconds spent in
    the 3D view and in the panel. Use as a context manager (it owns an OpenGL context).
    """

    def __init__(self, traj, model, size=(640, 480), panel: bool = True, controller=None, box=None,
                 params=None, visual_gain: float = 1.0, hq: bool = False, plant=None, renderer=None):
        from .panel import Panel, certificate_view

        self.traj, self.model = traj, model
        self.width, self.height = size
        N = traj.n_agents
        self.trail_len = int(round(TRAIL_SECONDS / TRAIL_STRIDE_S))
        self.stride = max(1, int(round(TRAIL_STRIDE_S / traj.control_dt)))
        # a large formation (more than TRAIL_MAX_AGENTS) is drawn with its graph's edges only (its
        # trails would be N x trail segments a frame); the scene holds what is drawn
        self.trails = N <= TRAIL_MAX_AGENTS
        pairs = N * N if N <= TRAIL_MAX_AGENTS else int(max(np.count_nonzero(np.triu(P, 1)) for P in traj.patterns))
        self.max_geom = model.ngeom + 4 * pairs + (N * (self.trail_len + 2) if self.trails else 0) + 20 * N + 100
        if not hq:
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
        self.robot = traj.robot
        self.view = self.robot.render_view(model, traj, visual_gain)
        self.view.setup()
        if plant is None:
            plant = self.robot.plants()["paper"]
        self.cert = certificate_view(traj, controller, plant)
        if box is None and controller is not None:
            box = (controller.lower, controller.upper)
        if params is None and controller is not None:
            params = controller.params
        self.panel = None
        if panel:
            pw = max(240, (self.width // 2) // 2 * 2)
            if self.height < 160:
                raise ValueError(f"--size: the plot panel needs a height of at least 160 pixels, got "
                                 f"{self.height}; use a larger --size or --no-panel")
            self.panel = Panel(traj, pw, self.height, box=box, params=params, cert=self.cert)
        self.data = mujoco.MjData(model)
        self.overlay = TextOverlay(size_px=max(12, self.height // 30))
        self.small = TextOverlay(size_px=max(10, self.height // 40))
        self.e = traj.consensus_error()
        self.cam = self.view.camera()
        if not self.trails:
            # a large formation, seen from far enough to hold it, makes each robot a pixel or two: each
            # is drawn as a disc 1 % of the formation's extent across, coloured by its own |x_i| on a
            # log scale over three decades below the largest at the start (green: a thousandth of it or
            # less; red: as far out as the worst at t = 0): a consensus converges exponentially
            norms = np.linalg.norm(traj.x, axis=2)  # (T, N)
            self.err_ref = float(norms[0].max()) if norms.size and norms[0].max() > 0 else 1.0
            with np.errstate(divide="ignore"):
                self.err_frac = 1.0 + np.log10(norms / self.err_ref) / ERROR_DECADES
            extent = float(np.abs(traj.positions[..., :2]).max()) if traj.positions.size else 1.0
            self.disc_r = max(0.05, 0.01 * extent)
        self.lift = np.array([0.0, 0.0, float(self.robot.render_lift)])
        self.edge_w = float(self.robot.render_edge_width)
        chars = max(20, (self.width - 16) // self.small.w)
        self.cert_lines = []
        for ln in self.cert.lines():
            self.cert_lines += _wrap(ln, chars)
        self.timing = {"view_s": 0.0, "panel_s": 0.0, "frames": 0}
        self._renderer = None
        self._given = renderer

    def __enter__(self):
        self._renderer = (self._given if self._given is not None
                          else _make_renderer(self.model, self.width, self.height, self.max_geom))
        return self

    def __exit__(self, *exc):
        if self._renderer is not None and self._renderer is not self._given:
            self._renderer.close()
        self._renderer = None
        return False

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of a frame."""
        return self.height, self.width + (self.panel.width if self.panel is not None else 0)

    def sample(self, t: float) -> int:
        return min(int(round(t / self.traj.control_dt)), self.traj.t.size - 1)

    def view3d(self, s: int) -> np.ndarray:
        """The 3D view with its overlay at control sample s: (H, W, 3) uint8."""
        traj, model, data, view = self.traj, self.model, self.data, self.view
        data.qpos[:] = view.qpos(s)
        mujoco.mj_kinematics(model, data)
        view.update_camera(self.cam, s)
        r = self._renderer
        r.update_scene(data, camera=self.cam)
        sc = r.scene
        N = traj.n_agents
        pos = view.positions([s], s)[0]
        P = traj.patterns[traj.sigma[s]]
        for i, j in zip(*np.nonzero(np.triu(P, 1))):  # the edges i < j, row by row
            if self.trails:
                add_line(sc, pos[i] + self.lift, pos[j] + self.lift, EDGE_RGBA, self.edge_w)
            else:  # a large formation seen from far: edges as 2-pixel lines (a 12 mm tube is sub-pixel)
                add_line(sc, pos[i] + self.lift, pos[j] + self.lift, FAR_EDGE_RGBA, 2.0,
                         kind=mujoco.mjtGeom.mjGEOM_LINE)
        if not self.trails:
            for p, rgba in zip(pos + 2 * self.lift, error_rgba(self.err_frac[s])):
                add_disc(sc, p, self.disc_r, rgba)
        k0 = max(0, s - self.trail_len * self.stride)
        idx = np.arange(k0, s + 1, self.stride)
        if idx.size >= 2 and self.trails:
            trail = view.positions(idx, s)
            for i in range(N):
                hue = i / max(N, 1)
                rgba = (0.9 - 0.6 * hue, 0.35 + 0.3 * hue, 0.2 + 0.7 * hue, 0.8)
                pts = trail[:, i] + self.lift * 0.5
                for a, b in zip(pts[:-1], pts[1:]):
                    add_line(sc, a, b, rgba, 2.0, kind=mujoco.mjtGeom.mjGEOM_LINE)
        extra = view.decorate(sc, data, s)
        frame = r.render().copy()
        lines = [
            f"t = {traj.t[s]:6.2f} s   sigma = {traj.sigma[s] + 1}   N = {N}",
            f"tau = {traj.tau[s]:.3f} s   |x| rms = {self.e[s]:.3g}",
        ] + view.notes() + extra
        if not self.trails:
            lines.append(f"discs: |x_i| per robot, log scale: green <= {self.err_ref * 10 ** -ERROR_DECADES:.2g}, "
                         f"red >= {self.err_ref:.3g} (max at t = 0)")
        if self.panel is None and self.cert.inside is not None:  # the panel shows it otherwise
            if self.cert.inside[s]:
                lines.append("envelope: INSIDE")
            else:
                from .panel import violation_names

                names = violation_names(getattr(traj, "envelope_series", None), s)
                lines.append("envelope: OUTSIDE (" + (", ".join(names) or "bound not named") + ")")
        self.overlay.draw(frame, lines)
        colour = None
        if self.cert.monitored:
            colour = (20, 110, 45) if self.cert.stayed_inside else (150, 30, 25)
        self.small.draw(frame, self.cert_lines, xy=(8, -8), box_rgb=colour)
        return frame

    def frame(self, t: float) -> np.ndarray:
        import time

        s = self.sample(t)
        t0 = time.perf_counter()
        img = self.view3d(s)
        t1 = time.perf_counter()
        if self.panel is not None:
            img = np.concatenate([img, self.panel.frame(s)], axis=1)
        self.timing["view_s"] += t1 - t0
        self.timing["panel_s"] += time.perf_counter() - t1
        self.timing["frames"] += 1
        return img


def render_trajectory(traj, model: mujoco.MjModel, out: str | Path, size=(640, 480), fps: int = 30,
                      progress: bool = True, hq: bool = False, panel: bool = True, controller=None,
                      visual_gain: float = 1.0, box=None, plant=None) -> Path:
    """Render ``traj`` (a :class:`sim.loop.Trajectory` on ``model``) to ``out`` (mp4).

    Frames at ``fps`` from t = 0 to the end of the run; qpos is taken from the nearest control
    sample. panel: the plot panel beside the 3D view (:mod:`sim.panel`); controller: the
    controller that ran (its certified gamma and coverage are shown); visual_gain: exaggerate
    the displayed deviations (robots that support it; the video says so). Written to a temp file
    first; on any failure nothing is left at ``out``.
    hq: shadow mapping and 4x multisampling (each about 4x slower on a CPU rasteriser); off by
    default, so a CPU renders 640x480 at tens of frames per second.
    """
    import mediapy

    out = Path(out)
    if out.suffix.lower() != ".mp4":
        raise ValueError(f"--out: expected a .mp4 path, got {str(out)!r}")
    if fps < 1:
        raise ValueError(f"fps: expected a positive integer, got {fps}")
    ensure_ffmpeg()
    n_frames = int(np.floor(traj.t[-1] * fps + 1e-9)) + 1
    fm = FrameMaker(traj, model, size=size, panel=panel, controller=controller, visual_gain=visual_gain,
                    hq=hq, box=box, plant=plant)
    bar = None
    if progress:
        from lpvctrl.console import progress_bar

        bar = progress_bar(progress, n_frames, f"render {out.name}", "frame", leave=False)
    try:
        with lpvctrl.atomic_output(out) as tmp, fm:
            # x264's veryfast preset: a third of the default preset's encoding CPU, about the same size
            # for these scenes (flat shading, a few moving bodies)
            with mediapy.VideoWriter(tmp, shape=fm.shape, fps=fps, ffmpeg_args=["-preset", "veryfast"]) as writer:
                for f in range(n_frames):
                    writer.add_image(fm.frame(f / fps))
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def parse_times(text: str | None, t_end: float, n: int = 6) -> list[float]:
    """``t1,...,tn`` -> n times in [0, t_end]; None: spread over the run (0 to the end)."""
    if text is None:
        return [float(v) for v in np.linspace(0.0, t_end, n).round(3)]
    try:
        ts = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise ValueError(f"--sheet-times: expected {n} comma-separated times in seconds, got {text!r}") from None
    if len(ts) != n:
        raise ValueError(f"--sheet-times: expected {n} times, got {len(ts)} ({text!r})")
    bad = [t for t in ts if not (0.0 <= t <= t_end + 1e-9)]
    if bad:
        raise ValueError(f"--sheet-times: expected times in [0, {t_end:g}] s (the run), got {bad}")
    return ts


def render_sheet(traj, model, out, times=None, size=(640, 480), panel: bool = True, controller=None,
                 visual_gain: float = 1.0, tile_width: int = 640, colours: int = 256, box=None,
                 plant=None) -> Path:
    """A 2x3 contact sheet of frames at ``times`` (6 values; default spread over the run) as a
    PNG at ``out``: each tile (3D view and panel) scaled to ``tile_width`` pixels, the sheet
    quantised to ``colours`` colours to stay small. Written atomically."""
    from PIL import Image

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--sheet: expected a .png path, got {str(out)!r}")
    times = parse_times(None if times is None else ",".join(str(t) for t in times), float(traj.t[-1]))
    fm = FrameMaker(traj, model, size=size, panel=panel, controller=controller, visual_gain=visual_gain, box=box,
                    plant=plant)
    tiles = []
    with fm:
        for t in times:
            img = Image.fromarray(fm.frame(t))
            h = int(round(img.height * tile_width / img.width))
            tiles.append(img.resize((tile_width, h), Image.LANCZOS) if img.width != tile_width else img)
    tw, th = tiles[0].size
    gap = 4
    sheet = Image.new("RGB", (3 * tw + 2 * gap, 2 * th + gap), (255, 255, 255))
    for k, tile in enumerate(tiles):
        sheet.paste(tile, ((k % 3) * (tw + gap), (k // 3) * (th + gap)))
    sheet = sheet.quantize(colors=int(colours), method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    with lpvctrl.atomic_output(out) as tmp:
        with open(tmp, "wb") as fh:
            sheet.save(fh, format="PNG", optimize=True)
    return out


def render(robot, controller_path, out=None, seconds: float | None = None, size=(640, 480),
           n_agents: int | None = None, fps: int = 30, seed: int = 0, progress: bool = True,
           hq: bool = False, panel: bool = True, visual_gain: float = 1.0, rerun=None, sheet=None,
           sheet_times=None, trajectory=None) -> Path | None:
    """Simulate ``robot``'s scenario with the controller file (None: the published gains of its
    plant; :data:`PHYSICAL`: the robot's physical, certified controller,
    :func:`sim.closedloop.physical_controller`, or the published gains for a robot without a
    physical plant), then render it to ``out`` (mp4; None: no video), and/or write a contact sheet
    (``sheet``, PNG, at ``sheet_times``) and a rerun recording (``rerun``, .rrd). Defaults
    (agents, seconds) are the robot's. ``trajectory``: a run of this robot with this controller
    already made (:func:`sim.closedloop.run_scenario`), rendered as it is instead of simulating
    again (``n_agents``, ``seconds`` and ``seed`` are then its own). Returns ``out``."""
    from .closedloop import load_controller_for, run_scenario
    from .robots import get
    from .scenes import build_scene

    r = get(robot)
    if n_agents is not None and n_agents < 2:
        raise ValueError(f"--agents: expected at least 2 agents, got {n_agents}")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"--seconds: expected a positive duration, got {seconds}")
    from ._cli import check_physics_run

    check_physics_run(n_agents, seconds)  # before the physics: --seconds 1e9 ran 108 s into an allocation error
    if out is None and sheet is None and rerun is None:
        raise ValueError("--out: expected an output (--out VIDEO.mp4, --sheet SHEET.png or --rerun FILE.rrd), got none")
    if out is not None and Path(out).suffix.lower() != ".mp4":
        raise ValueError(f"--out: expected a .mp4 path, got {str(out)!r}")
    if sheet is not None and Path(sheet).suffix.lower() != ".png":
        raise ValueError(f"--sheet: expected a .png path, got {str(sheet)!r}")
    if rerun is not None and Path(rerun).suffix.lower() != ".rrd":
        raise ValueError(f"--rerun: expected a .rrd path, got {str(rerun)!r}")
    if not (np.isfinite(visual_gain) and visual_gain > 0):
        raise ValueError(f"--visual-gain: expected a positive number, got {visual_gain!r}")
    r.render_view(None, None, visual_gain)  # the view checks the gain; it sets up in setup()
    if controller_path == PHYSICAL and r.physical_plant:
        from .closedloop import physical_controller

        ctrl, plant = physical_controller(r.name, progress=bool(progress))
    else:
        ctrl, plant = load_controller_for(r, None if controller_path == PHYSICAL else controller_path)
    if out is not None:
        ensure_ffmpeg()
    T = seconds or r.default("render_seconds")
    if sheet_times is not None:
        parse_times(sheet_times, float(T))
    if trajectory is None:
        traj = run_scenario(r, ctrl, n_agents, T, rng=seed, plant=plant, progress=progress)
    else:
        traj = trajectory
        if traj.robot.name != r.name:
            raise ValueError(f"trajectory: a run of robot {traj.robot.name!r}, expected one of {r.name!r}")
    # the scene the run was compiled on (the scenario built it): drawn as it is, not compiled again
    model = traj.scene.model if traj.scene is not None else build_scene(r, traj.n_agents).model
    if rerun is not None:
        from .recording import write_physics_recording

        write_physics_recording(traj, model, rerun, plant=plant)
    if sheet is not None:
        render_sheet(traj, model, sheet, times=None if sheet_times is None else parse_times(sheet_times, traj.t[-1]),
                     size=size, panel=panel, controller=ctrl, visual_gain=visual_gain, plant=plant)
    if out is not None:
        return render_trajectory(traj, model, out, size=size, fps=fps, progress=progress, hq=hq, panel=panel,
                                 controller=ctrl, visual_gain=visual_gain, plant=plant)
    return None


def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from lpvctrl.app.flags import add_rerun_arguments, add_seed_arguments

    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.render", description=__doc__.splitlines()[0])
    ap.add_argument("robot", metavar="ROBOT", help=f"a registered robot: {', '.join(names())}")
    ap.add_argument("--controller", default=None,
                    help="controller JSON file, 'published' (the paper's gains) or 'physical' (default: the robot's "
                         "physical, certified controller, as python -m sim.closedloop)")
    ap.add_argument("--out", default=None, help="output .mp4")
    ap.add_argument("--seconds", type=float, default=None, help="duration, s (default: the robot's)")
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT of the 3D view (default 640x480)")
    ap.add_argument("--agents", type=int, default=None, help="number of agents (>= 2)")
    ap.add_argument("--fps", type=int, default=30, help="frames per second of the video (default 30)")
    add_seed_arguments(ap)
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--progress", action="store_true",
                    help="a progress bar even where stderr is not a terminal (default: only on a terminal)")
    ap.add_argument("--hq", action="store_true", help="shadows and multisampling (slower on CPU)")
    ap.add_argument("--no-panel", action="store_true", help="no plot panel beside the 3D view")
    ap.add_argument("--visual-gain", type=float, default=1.0, metavar="K",
                    help="exaggerate the displayed deviations K times (robots with a trim frame, e.g. vtol)")
    add_rerun_arguments(ap)
    ap.add_argument("--sheet", default=None, metavar="SHEET.png", help="write a 2x3 contact sheet of frames")
    ap.add_argument("--sheet-times", default=None, metavar="T1,...,T6",
                    help="the six times of the sheet (default: spread over the run)")
    args = ap.parse_args(argv)
    from lpvctrl.atomic import sigterm_as_interrupt, stop_exit_code, stop_words

    try:
        with sigterm_as_interrupt():  # SIGTERM during encoding: the temp video removed, exit 143
            return _main(args)
    except KeyboardInterrupt as exc:
        print(f"sim.render: {stop_words(exc)} (no video written)", file=sys.stderr)
        return stop_exit_code(exc)


def _main(args) -> int:
    from ._cli import check_finite_args
    from .robots import names

    try:
        check_finite_args(args)
        if args.robot not in names():
            raise ValueError(f"robot: unknown robot {args.robot!r}; expected one of {names()}")
        if args.out is None and args.sheet is None and args.rerun is None:
            raise ValueError("--out: expected an output (--out VIDEO.mp4, --sheet SHEET.png or --rerun FILE.rrd), got none")
        from lpvctrl.app.flags import check_outputs

        check_outputs(args, {"out": ".mp4", "sheet": ".png", "rerun": ".rrd"})
        size = parse_size(args.size)
        ctrl_path = None if args.controller == "published" else (args.controller or PHYSICAL)
        path = render(args.robot, ctrl_path, args.out, seconds=args.seconds, size=size,
                      n_agents=args.agents, fps=args.fps, seed=args.seed, progress=False if args.no_progress else ("always" if args.progress else True),
                      hq=args.hq, panel=not args.no_panel, visual_gain=args.visual_gain, rerun=args.rerun,
                      sheet=args.sheet, sheet_times=args.sheet_times)
    except (ValueError, RenderError, FloatingPointError) as exc:
        print(f"sim.render: error: {exc}", file=sys.stderr)
        return 2
    for p in (path, args.sheet, args.rerun):
        if p is not None:
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
