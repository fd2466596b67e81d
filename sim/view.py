"""The view of the engine floor: what a video shows of a robot's run, and the drawing helpers.

:class:`RobotView` is the default view a robot's ``render_view`` returns (camera, displayed
pose, extra geometry, on-screen notes per frame); :func:`add_line` adds a line (capsule) to a
MuJoCo scene; :class:`TextOverlay` draws text into frames. :mod:`sim.render` (the entry point)
and :mod:`sim.panel` draw with them; it names no robot.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["TextOverlay", "add_line", "RobotView"]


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
        self._lines: dict[str, np.ndarray] = {}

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

    #: line masks kept per overlay (most lines repeat from frame to frame: the certificate, the notes)
    _LINE_CACHE = 256

    def line_mask(self, line: str) -> np.ndarray:
        """Alpha mask (h, len(line) w, 1) of a line: its glyphs side by side (up to
        :attr:`_LINE_CACHE` lines are kept, the first made dropped first; read only)."""
        lines = self._lines
        m = lines.get(line)
        if m is None:
            m = np.concatenate([self.glyph(ch) for ch in line], axis=1)[..., None] if line \
                else np.zeros((self.h, 0, 1), np.float32)
            m.setflags(write=False)
            if len(lines) >= self._LINE_CACHE:
                lines.pop(next(iter(lines)))
            lines[line] = m
        return m

    def draw(self, frame: np.ndarray, lines: list[str], xy=(8, 8), box_rgb=None) -> np.ndarray:
        """Draw ``lines`` at ``xy`` (a negative y counts from the bottom edge); box_rgb: the
        colour of the translucent box behind the text (default: darkened background). A line
        is cut at the last character that fits the frame's width; one below its bottom edge is
        not drawn. Each line is composited in one array operation (the glyphs do not overlap:
        per pixel the same arithmetic as one glyph at a time)."""
        if not lines:
            return frame
        x0, y0 = xy
        H, W = frame.shape[:2]
        width = max(len(s) for s in lines) * self.w + 8
        height = len(lines) * (self.h + 2) + 6
        if y0 < 0:
            y0 = max(0, H + y0 - height)
        x1, y1 = min(W, x0 + width), min(H, y0 + height)
        box = frame[y0:y1, x0:x1].astype(np.float32)
        if box_rgb is None:
            frame[y0:y1, x0:x1] = (0.45 * box).astype(np.uint8)
        else:
            frame[y0:y1, x0:x1] = (0.25 * box + 0.75 * np.asarray(box_rgb, np.float32)).astype(np.uint8)
        xs = x0 + 4
        fit = max(0, (W - xs) // self.w) if xs <= W else 0  # characters whose glyph ends inside the frame
        for li, line in enumerate(lines):
            y = y0 + 3 + li * (self.h + 2)
            n = min(len(line), fit)
            if n == 0 or y + self.h > H:
                continue
            a = self.line_mask(line)[:, : n * self.w]
            x_end = xs + n * self.w
            region = frame[y:y + self.h, xs:x_end].astype(np.float32)
            frame[y:y + self.h, xs:x_end] = (region * (1 - a) + 255.0 * a).astype(np.uint8)
        return frame


_ZERO3 = np.zeros(3)
_EYE9 = np.eye(3).ravel()
_ZERO3.setflags(write=False)
_EYE9.setflags(write=False)


def add_line(scene: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, rgba, width: float,
              kind=mujoco.mjtGeom.mjGEOM_CAPSULE) -> bool:
    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, kind, _ZERO3, _ZERO3, _EYE9, np.asarray(rgba, np.float32))
    mujoco.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
    scene.ngeom += 1
    return True


def add_disc(scene: mujoco.MjvScene, centre: np.ndarray, radius: float, rgba) -> bool:
    """A flat disc (radius, 1 cm thick) lying at ``centre``: one robot of a large formation seen from far."""
    if scene.ngeom >= scene.maxgeom:
        return False
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([radius, radius, 0.01]),
                        np.asarray(centre, float), _EYE9, np.asarray(rgba, np.float32))
    scene.ngeom += 1
    return True


def error_rgba(frac: np.ndarray) -> np.ndarray:
    """(N, 4) colours of errors as fractions of a reference (0: green, 1 and above: red)."""
    f = np.clip(np.asarray(frac, float), 0.0, 1.0)
    return np.stack([0.15 + 0.8 * f, 0.8 - 0.65 * f, np.full_like(f, 0.2), np.ones_like(f)], axis=1).astype(np.float32)


class RobotView:
    """What a video shows of one robot's trajectory; a robot's :meth:`sim.robots.Robot.render_view`
    returns one (this default, or a subclass). gain: visual gain on the displayed deviations; the
    default view has none (gain must be 1).

    camera() -> MjvCamera; update_camera(cam, k) per frame; qpos(k) -> the displayed qpos;
    positions(idx, k) -> (len(idx), N, 3) displayed agent positions of samples idx as seen in the
    frame of sample k (trails and edges); decorate(scene, data, k) adds geometry after the scene
    update and returns extra overlay lines; notes() -> static overlay lines (e.g. the visual gain).
    """

    def __init__(self, robot, model, traj, gain: float = 1.0):
        gain = float(gain)
        if not (np.isfinite(gain) and gain > 0):
            raise ValueError(f"--visual-gain: expected a positive number, got {gain!r}")
        if gain != 1.0 and not self.supports_gain:
            raise ValueError(f"--visual-gain: robot {robot.name!r} has no displayed-deviation frame; "
                             f"expected 1, got {gain:g}")
        self.robot, self.model, self.traj, self.gain = robot, model, traj, gain

    #: whether the view has a displayed-deviation frame that a visual gain can scale
    supports_gain = False

    def setup(self) -> None:
        """Called once before the first frame (model and traj are set); the constructor only
        stores its arguments and checks the gain, so a view can be built to check options."""

    def camera(self):
        return self.robot.camera(self.traj)

    def update_camera(self, cam, k: int) -> None:
        self.robot.follow(cam, self.traj.positions[k])

    def qpos(self, k: int) -> np.ndarray:
        return self.traj.qpos[k]

    def positions(self, idx, k: int) -> np.ndarray:
        return self.traj.positions[idx]

    def decorate(self, scene, data, k: int) -> list[str]:
        return []

    def notes(self) -> list[str]:
        return []
