"""The live plot panel drawn beside the 3D view of every video (``sim.render``; ``--no-panel``).

It shows, for a finished :class:`sim.loop.Trajectory`:

* the consensus error of each agent, |x_i(t)| (every agent goes to x = 0, so this is agent i's
  distance from consensus), and the formation's rms;
* rho of each agent (one axis per scheduling parameter, at most two), with the certified box
  (green band; a box edge outside the plotted range is named in the axis) and, when the
  certificate's coverage has a mismatch bound delta, the band rho_bar(t) +- delta around the
  formation mean;
* sigma(t) as a colour strip;
* the envelope state as a strip: green where the run is inside the certified envelope, red
  outside (``traj.envelope_series["inside"]``); grey and "envelope not monitored" when the
  trajectory carries no envelope;
* a cursor at the current time; what lies ahead of the cursor is faded.

Cost: the whole figure is drawn once by matplotlib's Agg backend into two RGB buffers (bright and
faded); each frame is a copy of the bright part left of the cursor and the faded part right of it,
a one-pixel cursor and a few lines of status text (the envelope state and the bound it leaves):
well under a millisecond per frame on a CPU (``bench/bench_render.py`` measures it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CertificateView", "certificate_view", "plant_coverage", "coverage_text", "violation_names",
           "agent_errors", "Panel"]

GREEN = (40, 170, 70)
RED = (205, 45, 40)
GREY = (120, 120, 120)


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "inf" if np.isinf(v) else f"{float(v):.3g}"
    if isinstance(v, str):
        return v
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} {_fmt(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def coverage_text(coverage) -> str:
    """One line saying what a certificate covers: a string passes through, a mapping becomes
    ``key value; key value; ...`` in its own order (whatever keys the certificate records)."""
    if coverage is None:
        return "coverage not recorded"
    if isinstance(coverage, str):
        return coverage
    if isinstance(coverage, dict):
        return "; ".join(f"{k} {_fmt(v)}" for k, v in coverage.items())
    return _fmt(coverage)


def envelope_coverage_text(cert: dict) -> str | None:
    """One line from an envelope's ``certificate`` record (``sim.envelope.coverage_of``: box,
    rate, tau_bar, delay_rate, mismatch, hold, actuators, model_error, lam_range, network, region), or None if
    it has no box."""
    box = cert.get("box")
    if not isinstance(box, dict) or "names" not in box:
        return None
    parts = []
    rates = list(cert.get("rate") or [None] * len(box["names"]))
    for name, lo, hi, r in zip(box["names"], box["lower"], box["upper"], rates):
        rate = "any rate" if r is None or str(r) in ("inf", "None") or (isinstance(r, float) and not np.isfinite(r)) \
            else f"|rate| <= {_fmt(r)}"
        parts.append(f"{name} in [{_fmt(lo)}, {_fmt(hi)}], {rate}")
    if cert.get("tau_bar") is not None:
        dr = cert.get("delay_rate")
        parts.append(f"tau <= {_fmt(cert['tau_bar'])} s, "
                     + ("any delay rate" if str(dr) in ("inf", "any") else f"delay rate {_fmt(dr)}"))
    mm = cert.get("mismatch")
    if mm is not None and np.any(np.asarray(mm, dtype=float) > 0):
        parts.append(f"mismatch <= {_fmt(mm)} ({cert.get('mismatch_in', '')})")
    else:
        parts.append("one common rho (no mismatch)")
    hold = cert.get("hold")
    parts.append(f"u held {_fmt(hold)} s (controller hold)" if hold else "no hold of u (continuous controller)")
    if cert.get("actuators"):
        parts.append(f"actuators: {cert['actuators']}")
    me = cert.get("model_error")
    if isinstance(me, dict) and me.get("size") is not None:
        q = "|u|" if me.get("on") == "input" else "|(x, u)|"
        parts.append(f"model error <= {_fmt(me['size'])} {q} per agent"
                     + (f" ({me['how']})" if me.get("how") else ""))
    if cert.get("lam_range") is not None:
        parts.append(f"lambda in {_fmt(cert['lam_range'])}")
    parts.append(str(cert.get("network", "any N, any switching in the family")))
    if cert.get("region"):
        parts.append(str(cert["region"]))
    return "; ".join(parts)


def _mismatch(coverage, s: int):
    """(s,) mismatch bound delta from a coverage mapping (a key naming 'mismatch' or 'delta'),
    or None. A scalar applies to every parameter; a zero bound is no band."""
    if not isinstance(coverage, dict):
        return None
    for k, v in coverage.items():
        if "mismatch" in str(k).lower() or "delta" in str(k).lower():
            if isinstance(v, dict):  # e.g. {"delta_bar": [...]} or {"rho1": 0.5, ...}
                v = v.get("delta_bar", v.get("delta", list(v.values())))
            try:
                d = np.broadcast_to(np.asarray(v, dtype=float).reshape(-1), (s,)).copy()
            except (TypeError, ValueError):
                return None
            return d if np.all(np.isfinite(d)) and np.any(d > 0) else None
    return None


@dataclass
class CertificateView:
    """What a video says about the certificate. gamma: the certified (or only claimed, then
    certified is False) gamma or None; coverage:
    one line of what it covers; delta: (s,) mismatch bound or None; monitored: whether the run
    carries an envelope; inside: (T,) bool or None; stayed_inside: bool or None;
    first_exit: (time, bound names) of the first sample outside, or None."""

    gamma: float | None
    certified: bool
    coverage: str
    delta: np.ndarray | None
    monitored: bool
    inside: np.ndarray | None
    stayed_inside: bool | None
    first_exit: tuple[float, list[str]] | None
    #: where the gamma comes from: "certified in this run" or "recorded ..., not re-checked"
    checked: str | None = None

    def lines(self) -> list[str]:
        """The text every video shows: gamma with its coverage and whether the run stayed inside."""
        out = []
        if self.gamma is None:
            out.append("no certified gamma for this controller")
        elif not self.certified:
            out.append(f"claimed gamma = {self.gamma:.4g}, NOT certified (no passed certificate recorded)")
        else:
            how = f" ({self.checked})" if self.checked else ""
            out.append(f"certified gamma = {self.gamma:.4g}{how}, covers: {self.coverage}")
        if not self.monitored:
            out.append("envelope not monitored")
        elif self.stayed_inside:
            out.append("run stayed inside the certified envelope")
        else:
            t, names = self.first_exit if self.first_exit else (float("nan"), [])
            out.append(f"run LEFT the envelope at t = {t:.2f} s ({', '.join(names) or 'bound not named'})")
        return out


def violation_names(series, k: int) -> list[str]:
    """Names of the bounds violated at sample ``k`` of ``envelope_series``: its ``violations``
    may map bound name -> (T,) or (T, ...) bool, be a (T, q) bool array with the q bound names in
    ``names`` (the physics envelope monitor's layout), or a length-T sequence of names / lists."""
    if not series:
        return []
    v = series.get("violations")
    if v is None:
        return []
    names = series.get("names")
    if names is not None and not isinstance(v, dict):
        row = np.asarray(v[k], dtype=bool).reshape(-1)
        if row.size == len(names):
            return [str(nm) for nm, bad in zip(names, row) if bad]
    if isinstance(v, dict):
        return [str(name) for name, arr in v.items() if np.any(np.asarray(arr)[k])]
    item = v[k]
    if item is None or item is False:
        return []
    if isinstance(item, str):
        return [item] if item else []
    return [str(x) for x in item if x]


def plant_coverage(plant) -> str:
    """What the certificate of MATH §3 covers for ``plant``: a common rho(t) in the box within
    the rate bounds, the delay bound with tau' < 1, any N and any switching in the family."""
    box = ", ".join(f"{nm} in [{lo:.3g}, {hi:.3g}], |{nm}'| <= {r:.3g}"
                    for nm, lo, hi, r in zip(plant.params, plant.box.lower, plant.box.upper, plant.box.rate))
    return (f"a common {box}; tau <= {plant.delay.tau_bar:.3g} s with tau' < 1; any N, any switching "
            "in the family")


def certificate_view(traj, controller=None, plant=None) -> CertificateView:
    """The certificate and envelope facts of ``traj`` (its ``envelope`` / ``envelope_series``
    when present), else of ``controller`` (its gamma and ``info["certificate"]["coverage"]``;
    without a recorded coverage: the run's ``events["certificate_covers"]``, else what MATH §3
    covers for ``plant``)."""
    env = getattr(traj, "envelope", None) or None
    series = getattr(traj, "envelope_series", None) or None
    cert = (env or {}).get("certificate") if isinstance(env, dict) else None
    gamma, cov, checked = None, None, None
    if isinstance(cert, dict):
        gamma = cert.get("gamma")
        cov = cert.get("coverage") or envelope_coverage_text(cert)
        checked = cert.get("checked")
    certified = gamma is not None
    if gamma is None and controller is not None:
        info_cert = dict(controller.info).get("certificate") or {}
        if isinstance(info_cert, dict) and info_cert.get("passed") and info_cert.get("gamma_certified") is not None:
            gamma, certified = info_cert["gamma_certified"], True
        else:
            gamma = controller.gamma  # claimed, not certified
        if isinstance(info_cert, dict):
            cov = info_cert.get("coverage", cov)
        from lpvctrl.model.controller import record_note

        checked = record_note(controller)
        if cov is None and gamma is not None:
            events = getattr(traj, "events", None) or {}
            cov = events.get("certificate_covers") or (plant_coverage(plant) if plant is not None else None)
    s = traj.rho.shape[2]
    inside = None
    if series is not None and series.get("inside") is not None:
        inside = np.asarray(series["inside"], dtype=bool).reshape(-1)
        if inside.size != traj.t.size:
            raise ValueError(f"envelope_series.inside: expected {traj.t.size} samples, got {inside.size}")
    monitored = inside is not None or (isinstance(env, dict) and "inside" in env)
    stayed = None
    first = None
    if monitored:
        stayed = bool(inside.all()) if inside is not None else bool(env.get("inside"))
        if inside is not None and not inside.all():
            k = int(np.flatnonzero(~inside)[0])
            first = (float(traj.t[k]), violation_names(series, k))
    return CertificateView(gamma=None if gamma is None else float(gamma), certified=certified,
                           coverage=coverage_text(cov),
                           delta=_mismatch(cert if isinstance(cert, dict) and "mismatch" in cert else cov, s),
                           monitored=monitored, inside=inside,
                           stayed_inside=stayed, first_exit=first, checked=checked)


def agent_errors(x) -> np.ndarray:
    """|x_i(t)| per agent of states (T, N, n): (T, N)."""
    return np.linalg.norm(np.asarray(x, dtype=float), axis=2)


def _agent_colours(N: int):
    import matplotlib

    cmap = matplotlib.colormaps["viridis"] if N > 10 else matplotlib.colormaps["tab10"]
    return [cmap(i / max(N - 1, 1)) if N > 10 else cmap(i % 10) for i in range(N)]


class Panel:
    """The plot panel for one trajectory, ``width`` x ``height`` pixels.

    box: (lower (s,), upper (s,)) the certified scheduling box (default: none drawn);
    params: names of the scheduling parameters; cert: a :class:`CertificateView`.
    ``frame(k)`` -> (height, width, 3) uint8 for control sample k.
    """

    def __init__(self, traj, width: int, height: int, box=None, params=None, cert: CertificateView | None = None,
                 text=None):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if width < 120 or height < 160:
            raise ValueError(f"panel: expected at least 120x160 pixels, got {width}x{height}")
        self.width, self.height = int(width), int(height)
        self.t = np.asarray(traj.t, dtype=float)
        self.cert = cert if cert is not None else certificate_view(traj)
        self.series = getattr(traj, "envelope_series", None) or None
        self.text = text
        T, N, s = traj.rho.shape
        s_show = min(s, 2)
        params = list(params) if params is not None else [f"rho{j + 1}" for j in range(s)]
        dpi = 100
        fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi, facecolor="white")
        canvas = FigureCanvasAgg(fig)
        top_px = 58  # room for the status text drawn per frame
        ratios = [3.0] + [2.2] * s_show + [0.45, 0.45]
        gs = fig.add_gridspec(len(ratios), 1, height_ratios=ratios, left=0.2, right=0.96,
                              top=1 - top_px / self.height, bottom=0.07, hspace=0.5)
        fs = max(6.0, min(8.0, self.width / 45))
        axes = [fig.add_subplot(gs[i]) for i in range(len(ratios))]
        for ax in axes[1:]:
            ax.sharex(axes[0])
        t_end = float(self.t[-1]) if self.t[-1] > 0 else 1.0
        cols = _agent_colours(N)
        # consensus error per agent
        ax = axes[0]
        e = agent_errors(traj.x)
        # earlier agents drawn wider, so that agents with identical curves stay visible
        lws = [0.8 + (3.0 * (N - 1 - i) / (N - 1) if 1 < N <= 10 else 0.0) for i in range(N)]
        self.linewidths = lws
        for i in range(N):
            ax.plot(self.t, e[:, i], color=cols[i], lw=lws[i], label=f"{i}" if N <= 6 else None)
        ax.plot(self.t, np.sqrt(np.mean(e ** 2, axis=1)), color="k", lw=1.2, ls="--", label="rms")
        ax.set_title("consensus error |x_i|", fontsize=fs, pad=2)
        ax.legend(fontsize=fs - 1.5, ncol=min(N + 1, 7), loc="upper right", frameon=False,
                  handlelength=1.0, columnspacing=0.6, borderaxespad=0.1)
        ax.set_ylim(0, max(float(e.max()) * 1.25, 1e-9))
        # rho per agent, box, mismatch band
        rho = np.asarray(traj.rho, dtype=float)
        for j in range(s_show):
            ax = axes[1 + j]
            r = rho[:, :, j]
            lo_d, hi_d = float(r.min()), float(r.max())
            pad = max(0.15 * (hi_d - lo_d), 1e-3 * max(1.0, abs(hi_d)))
            ylo, yhi = lo_d - pad, hi_d + pad
            notes = []
            if box is not None:
                blo, bhi = float(box[0][j]), float(box[1][j])
                ax.axhspan(max(blo, ylo - 10 * pad), min(bhi, yhi + 10 * pad), color=(0.75, 0.92, 0.78), zorder=0)
                # show the whole box when the data fill a fair part of it, else zoom on the data
                whole = (bhi - blo) <= 4.0 * (yhi - ylo)
                if whole:
                    m_ = 0.06 * (bhi - blo)
                    ylo, yhi = min(ylo, blo - m_), max(yhi, bhi + m_)
                for b, name in ((blo, "lower"), (bhi, "upper")):
                    if ylo <= b <= yhi:
                        ax.axhline(b, color=(0.1, 0.55, 0.2), lw=1.0, ls="--")
                    else:
                        notes.append(f"{name} {b:.3g}")
                kind = "certified" if self.cert.certified else "design"
                title = f"{params[j]}: {kind} box [{blo:.3g}, {bhi:.3g}]"
            else:
                title = f"{params[j]} (no box given)"
            if self.cert.delta is not None:
                d = float(self.cert.delta[j])
                m = r.mean(axis=1)
                ax.fill_between(self.t, m - d, m + d, color=(0.55, 0.65, 0.95), alpha=0.45, lw=0,
                                label=f"mismatch +-{d:.3g}")
                ylo, yhi = min(ylo, float((m - d).min())), max(yhi, float((m + d).max()))
            for i in range(N):
                ax.plot(self.t, r[:, i], color=cols[i], lw=lws[i])
            ax.set_ylim(ylo, yhi)
            ax.set_title(title, fontsize=fs, pad=2)
            if notes:
                ax.text(0.01, 0.04, "box edge off-scale: " + ", ".join(notes), transform=ax.transAxes,
                        fontsize=fs - 1.5, color=(0.1, 0.45, 0.15))
        # sigma strip
        ax = axes[1 + s_show]
        sig = np.asarray(traj.sigma, dtype=int)
        m = int(traj.patterns.shape[0]) if hasattr(traj, "patterns") else int(sig.max()) + 1
        ax.imshow(sig[None, :], aspect="auto", cmap="Set2", vmin=0, vmax=max(m - 1, 1),
                  extent=(0.0, t_end, 0, 1), interpolation="nearest")
        ax.set_yticks([])
        ax.set_ylabel("sigma", fontsize=fs, rotation=0, ha="right", va="center")
        # envelope strip
        ax = axes[2 + s_show]
        if self.cert.inside is not None:
            rgb = np.where(self.cert.inside[:, None], np.array(GREEN) / 255, np.array(RED) / 255)
            ax.imshow(rgb[None, :, :], aspect="auto", extent=(0.0, t_end, 0, 1), interpolation="nearest")
        else:
            ax.axvspan(0, t_end, color=(0.8, 0.8, 0.8))
            ax.text(0.5, 0.5, "envelope not monitored", transform=ax.transAxes, ha="center", va="center",
                    fontsize=fs - 1)
        ax.set_yticks([])
        ax.set_ylabel("envelope", fontsize=fs, rotation=0, ha="right", va="center")
        ax.set_xlabel("t (s)", fontsize=fs, labelpad=1)
        for a in axes:
            a.set_xlim(0.0, t_end)
            a.tick_params(labelsize=fs - 1, length=2, pad=1)
        for a in axes[:-1]:
            a.tick_params(labelbottom=False)
        canvas.draw()
        bright = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        # cursor geometry from the first axis (they share the horizontal extent)
        bb = axes[0].get_window_extent()
        self.x0_px, self.x1_px = float(bb.x0), float(bb.x1)
        bots = [a.get_window_extent().y0 for a in axes]
        self.y_top = int(round(self.height - axes[0].get_window_extent().y1))
        self.y_bot = int(round(self.height - min(bots)))
        self.t_end = t_end
        white = np.full_like(bright, 255)
        faded = (0.35 * bright + 0.65 * white).astype(np.uint8)
        self.bright, self.faded = bright, faded
        from .view import TextOverlay

        self._text = TextOverlay(size_px=max(10, min(14, self.height // 36)))

    def cursor_x(self, t: float) -> int:
        """Pixel column of time t."""
        f = min(max(t / self.t_end, 0.0), 1.0)
        return int(round(self.x0_px + f * (self.x1_px - self.x0_px)))

    def frame(self, k: int) -> np.ndarray:
        """The panel at control sample k: (height, width, 3) uint8."""
        k = int(min(max(k, 0), self.t.size - 1))
        xc = self.cursor_x(float(self.t[k]))
        img = self.faded.copy()
        img[:, :xc] = self.bright[:, :xc]
        img[self.y_top:self.y_bot, max(xc - 1, 0):xc + 1] = (200, 30, 30)
        lines = [f"t = {self.t[k]:5.2f} s"]
        colour = None
        if self.cert.inside is not None:
            if self.cert.inside[k]:
                lines.append("envelope: INSIDE")
                colour = GREEN
            else:
                names = violation_names(self.series, k)
                lines.append("envelope: OUTSIDE")
                lines.append("leaves: " + (", ".join(names) if names else "bound not named"))
                colour = RED
        elif self.cert.monitored:
            lines.append("envelope: " + ("inside (whole run)" if self.cert.stayed_inside else "left it"))
            colour = GREEN if self.cert.stayed_inside else RED
        else:
            lines.append("envelope not monitored")
        self._text.draw(img, lines[:3], xy=(4, 2), box_rgb=colour)
        return img
