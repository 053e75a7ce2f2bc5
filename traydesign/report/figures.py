"""The report's figures: the paper's Sec. VI / VII-A plots regenerated from study results.

Every function takes a study's ``summary`` (the JSON object) and ``series`` (name -> array, the
series contract of ``notes/context.md``) and returns a matplotlib ``Figure``; :func:`render`
turns it into PNG and SVG bytes.  One palette (:data:`PALETTE`) colours each variant the same way
in every figure; the signal (pivot vs tray) is told apart by line style, so the plots also read
in grey-scale print.  Axes are in SI units except where a figure says otherwise (cm).
"""

from __future__ import annotations

import io
import zlib
from dataclasses import dataclass
from typing import Any, Mapping

import matplotlib

matplotlib.use("Agg")  # no display, no network; must precede pyplot

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..scoreboard import is_accurate, is_safe  # noqa: E402
from .figcheck import MIN_TEXT_PX, legend_overlaps, place_legends, png_width, smallest_text_px  # noqa: E402

#: colour of each variant, the same in every figure (Okabe-Ito, colour-blind safe)
PALETTE: dict[str, str] = {
    "static": "#D55E00",       # static tray (held rigidly by the end effector)
    "hanging": "#56B4E9",      # hanging tray, no stabilizer
    "hanging_lqr": "#0072B2",  # hanging tray with the integral LQR
    "point_mass": "#009E73",   # hanging point-mass tray with the LQR
    "lqr": "#0072B2",          # the integral LQR (with gamma) = hanging_lqr
    "lqr-noint": "#CC79A7",    # LQR without gamma
    "mpc": "#E69F00",
    "base": "#000000",         # the robot's base / pivot velocity where one variant is shown
    "reference": "#444444",    # paper values, thresholds, markers
}
#: colours for variants the palette does not name (controller candidates), in a fixed order
EXTRA = ("#882255", "#44AA99", "#332288", "#999933", "#117733", "#AA4499", "#661100", "#888888")
#: offsets (integral-term study) use one sequential map so 0 -> 5 cm reads as an order
OFFSET_CMAP = "viridis"

LABELS: dict[str, str] = {
    "static": "static tray",
    "hanging": "hanging tray, no stabilizer",
    "hanging_lqr": "hanging tray + LQR",
    "point_mass": "hanging point-mass tray + LQR",
    "lqr": "LQR with γ",
    "lqr-noint": "LQR without γ",
}
VARIANTS = ("static", "hanging", "hanging_lqr", "point_mass")
MARKERS = {"static": "s", "hanging": "o", "hanging_lqr": "^", "point_mass": "D"}

STYLE = {
    "font.size": 10, "axes.titlesize": 10.5, "axes.labelsize": 10, "legend.fontsize": 9.5,
    "xtick.labelsize": 9, "ytick.labelsize": 9, "figure.titlesize": 11.5,
    "axes.grid": True, "grid.alpha": 0.35, "grid.linewidth": 0.6, "lines.linewidth": 1.6,
    "axes.spines.top": False, "axes.spines.right": False, "legend.framealpha": 0.9,
    "svg.fonttype": "path", "figure.dpi": 100,
}
PNG_DPI = 150


def color(name: str, others: tuple[str, ...] = ()) -> str:
    """Colour of a variant; names outside :data:`PALETTE` take the next free extra colour by
    their position in ``others`` (pass the sorted list of all such names for stable colours)."""
    if name in PALETTE:
        return PALETTE[name]
    extra = [n for n in others if n not in PALETTE]
    i = extra.index(name) if name in extra else zlib.crc32(name.encode())  # stable across runs
    return EXTRA[i % len(EXTRA)]


@dataclass(frozen=True)
class RenderedFigure:
    """One figure ready for the report: file stem, title, caption and the bytes of both formats."""

    stem: str
    title: str
    caption: str
    png: bytes
    svg: bytes
    #: what :mod:`.figcheck` found wrong at save time (a legend over data, text below 9 px shown)
    problems: tuple[str, ...] = ()


def render(fig, stem: str, title: str, caption: str) -> RenderedFigure:
    """PNG (``PNG_DPI``) and SVG bytes of ``fig``, without timestamps so a rebuild is identical.

    Before saving, a legend that covers plotted data is moved (:func:`.figcheck.place_legends`);
    what still covers data, and text smaller than :data:`.figcheck.MIN_TEXT_PX` at the size the
    report shows the PNG, are listed in ``problems``."""
    place_legends(fig)
    problems = legend_overlaps(fig)
    with plt.rc_context({"svg.hashsalt": stem}):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=PNG_DPI, bbox_inches="tight", metadata={"Software": None})
        png = buf.getvalue()
        buf = io.BytesIO()
        fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None, "Creator": None})
        svg = buf.getvalue()
    px, text = smallest_text_px(fig, PNG_DPI, png_width(png))
    if px < MIN_TEXT_PX:
        problems.append(f"text {text!r} shows at {px:.1f} px (< {MIN_TEXT_PX:g} px) in the report")
    plt.close(fig)
    return RenderedFigure(stem, title, caption, png, svg, tuple(problems))


def styled(fn):
    """Run a figure function under :data:`STYLE`."""

    def wrapper(*args, **kw):
        with plt.rc_context(STYLE):
            return fn(*args, **kw)

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    return wrapper


def vline(ax, x: float, label: str | None, style: str = "--", color: str | None = None) -> None:
    """A vertical marker at ``x`` (data units of the x axis) in the reference colour unless ``color``."""
    ax.axvline(x, color=color or PALETTE["reference"], linestyle=style, linewidth=1.1, label=label)


def zero(ax) -> None:
    """The y = 0 line (where a friction margin becomes a violation)."""
    ax.axhline(0.0, color="black", linewidth=0.9, zorder=1)


def _sorted_grid(block: Mapping[str, Any]) -> list[tuple[float, Mapping[str, Any]]]:
    return sorted(((float(k), v) for k, v in block.items()), key=lambda kv: kv[0])


# --------------------------------------------------------------------------- Sec. VI-A
PARAM_AXES = (("accel", "pivot acceleration a (m/s²)", 1.0),
              ("height", "object height h (m)", 0.10),
              ("length", "pendulum length l (m)", 0.30))


@styled
def param_variation(summary: Mapping[str, Any], series: Mapping[str, np.ndarray], *, mu_g: float | None = None):
    """s_min vs a, h and l (one panel each), one line per tray variant; zero line = violation."""
    blocks = [(k, xl, nom) for k, xl, nom in PARAM_AXES if k in summary]
    fig, axes = plt.subplots(1, len(blocks), figsize=(4.0 * len(blocks), 4.3), squeeze=False)
    for ax, (key, xlabel, nominal) in zip(axes[0], blocks):
        grid = _sorted_grid(summary[key])
        xs = np.array([x for x, _ in grid])
        for var in VARIANTS:
            ys = np.array([np.nan if row.get(var) is None else float(row[var]) for _, row in grid])
            if np.all(np.isnan(ys)):
                continue
            ax.plot(xs, ys, marker=MARKERS[var], markersize=5, color=PALETTE[var], label=LABELS[var])
        zero(ax)
        vline(ax, nominal, "nominal value", style=":")
        if key == "accel" and mu_g is not None:
            vline(ax, mu_g, f"μ|g| = {mu_g:.3f} m/s²", style="-.", color=PALETTE["static"])
        ax.set_xlabel(xlabel)
        ax.set_ylabel("friction margin s_min (N)")
        ax.set_title(f"s_min vs {xlabel.split(' (')[0]}")
    # one legend for all panels (the first panel has every entry), below the axes
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), frameon=False)
    fig.suptitle("Friction constraint margin s_min over the trajectory (s_min < 0: object slides)")
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    return fig


# --------------------------------------------------------------------------- Sec. VI-B
#: the integral-term figure starts this long before the stabilizer (the end of the move), s
TRANSPORT_TAIL_S = 2.0

@styled
def swing_attenuation(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Pivot (top) and tray-CoM (bottom) x-velocity, with and without the LQR."""
    t = series["t"]
    fig, (ax_p, ax_t) = plt.subplots(2, 1, figsize=(8.0, 5.6), sharex=True)
    # LQR first so the dashed no-stabilizer line stays visible where the two runs coincide (t < t_stab)
    runs = (("lqr", "hanging_lqr", "LQR"), ("none", "hanging", "no stabilizer"))
    for suffix, var, lab in runs:
        ax_p.plot(t, series[f"v_pivot_{suffix}"], color=PALETTE[var], label=f"pivot, {lab}",
                  linestyle="--" if suffix == "none" else "-")
        ax_t.plot(t, series[f"v_tray_{suffix}"], color=PALETTE[var], label=f"tray CoM, {lab}",
                  linestyle="--" if suffix == "none" else "-")
    t_stab = summary.get("t_stabilize")
    for ax in (ax_p, ax_t):
        if t_stab is not None:
            vline(ax, float(t_stab), f"LQR on (t = {float(t_stab):g} s)")
        zero(ax)
        ax.legend(loc="upper right")
    ax_p.set_ylabel("pivot velocity ẋ (m/s)")
    ax_t.set_ylabel("tray CoM velocity (m/s)")
    ax_t.set_xlabel("time t (s)")
    ax_p.set_title("Pivot (end effector) x-velocity")
    ax_t.set_title("Tray CoM x-velocity")
    fig.suptitle("Swing attenuation: nominal run (a = 1 m/s², h = 0.10 m, l = 0.30 m) with and without LQR")
    fig.tight_layout()
    return fig


@styled
def integral_term(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Pivot error vs time per CoM offset without / with gamma, and the final error vs offset."""
    t = series["t"]
    offsets = np.asarray(summary["offsets"], dtype=float)
    with_i = np.atleast_2d(series["error_with_integral"])
    without_i = np.atleast_2d(series["error_without_integral"])
    cmap = plt.get_cmap(OFFSET_CMAP)
    shades = [cmap(0.05 + 0.85 * i / max(len(offsets) - 1, 1)) for i in range(len(offsets))]
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 4.0), gridspec_kw={"width_ratios": [1.2, 1.2, 1.0]})
    t_stab = summary.get("t_stabilize")
    # during the move the error is just the distance still to go; show the end of the move onward
    t0 = max(float(t_stab) - TRANSPORT_TAIL_S, float(t[0])) if t_stab is not None else float(t[0])
    win = t >= t0
    top = max(float(np.nanmax(without_i[:, win])), float(np.nanmax(with_i[:, win])), 1e-3) * 100 * 1.1
    for ax, data, name in ((axes[0], without_i, "lqr-noint"), (axes[1], with_i, "lqr")):
        for off, row, c in zip(offsets, data, shades):
            ax.plot(t[win], 100 * row[win], color=c, label=f"offset {100 * off:g} cm")
        if t_stab is not None:
            vline(ax, float(t_stab), f"LQR on (t = {float(t_stab):g} s)")
        ax.set_ylim(0, top)
        ax.set_xlim(t0, float(t[-1]))
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("horizontal pivot position error (cm)")
        ax.set_title(f"{LABELS[name]}: pivot error vs time")
    ax = axes[2]
    for key, name in (("error_without_integral", "lqr-noint"), ("error_with_integral", "lqr")):
        final = np.array([np.nan if v is None else float(v) for v in summary[key]])
        ax.plot(100 * offsets, 100 * final, marker="o", color=PALETTE[name], label=LABELS[name])
    ax.axhline(25.0, color=PALETTE["reference"], linestyle=":", linewidth=1.1, label="paper: > 25 cm at 5 cm")
    zero(ax)
    ax.set_xlabel("object CoM x-offset (cm)")
    ax.set_ylabel("final pivot position error (cm)")
    ax.set_title("Final pivot error vs object offset")
    ax.legend(loc="upper left")
    # the offsets' legend (shared by the two time panels) goes below them, clear of the curves
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.05, 0.0), ncol=min(len(labels), 7),
               frameon=False)
    fig.suptitle("Integral term γ: steady-state pivot error when the object sits off the tray's centre")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


# --------------------------------------------------------------------------- Sec. VI-C
def _pump_zoom(ax, series: Mapping[str, np.ndarray], t_fail: float, paper: float) -> None:
    """The last tenths of a second before the failure: the simulated and the paper's failure
    times (a hundredth of a second apart, one line at the full run's scale), each labelled."""
    lo, hi = min(t_fail, paper), max(t_fail, paper)
    t, s = np.asarray(series["t"]), np.asarray(series["s_star"])
    win = (t >= lo - 0.25) & (t <= hi + 0.1)
    ax.plot(t[win], s[win], color=PALETTE["hanging"])
    ax.axvline(t_fail, color=PALETTE["hanging_lqr"], linestyle="--", linewidth=1.3)
    ax.axvline(paper, color=PALETTE["reference"], linestyle=":", linewidth=1.6)
    ax.axhline(0.0, color="black", linewidth=0.9)
    ax.set_xlim(lo - 0.25, hi + 0.1)
    tr = ax.get_xaxis_transform()
    ax.text(t_fail, 0.97, f"simulated {t_fail:.2f} s ", transform=tr, rotation=90, ha="right", va="top",
            color=PALETTE["hanging_lqr"])
    ax.text(paper, 0.97, f" paper {paper:.2f} s", transform=tr, rotation=90, ha="left", va="top",
            color=PALETTE["reference"])
    ax.set_xlabel("time t (s), zoomed")
    ax.set_ylabel("friction margin s* (N)")
    ax.set_title("Around the failure")


@styled
def pump_failure(summary: Mapping[str, Any], series: Mapping[str, np.ndarray], *, t_push: float | None = None):
    """s*(t) of the energy-pumping run (hanging tray) and of the static tray, failure time marked;
    on the right, the last tenths of a second before the failure."""
    t_fail = summary.get("t_fail")
    paper = summary.get("paper_t_fail", 4.69)
    zoom = t_fail is not None and paper is not None
    fig, axes = plt.subplots(1, 2 if zoom else 1, figsize=(10.0 if zoom else 8.0, 4.4), squeeze=False,
                             gridspec_kw={"width_ratios": [2.6, 1.0]} if zoom else None)
    ax = axes[0][0]
    ax.plot(series["t"], series["s_star"], color=PALETTE["hanging"], label="hanging tray, eq. (11) pumping")
    if "t_static" in series and "s_star_static" in series:
        ax.plot(series["t_static"], series["s_star_static"], color=PALETTE["static"],
                label="static tray, same |a|", linestyle="--")
    zero(ax)
    if t_fail is not None:
        vline(ax, float(t_fail), f"first violation, simulated: t = {float(t_fail):.2f} s",
               color=PALETTE["hanging_lqr"])
    if paper is not None:
        vline(ax, float(paper), f"paper: t = {float(paper):.2f} s", style=":")
    if t_push is not None:
        vline(ax, float(t_push), f"pumping law on (t = {float(t_push):g} s)", style="-.", color="#999999")
    ends = [float(series["t"][-1])] + [float(x) for x in (t_fail, paper) if x is not None]
    ax.set_xlim(float(series["t"][0]), max(ends) + 0.04 * max(ends))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("friction margin s* (N)")
    ax.set_title("Energy pumping (a = 0.5 m/s², μ = 0.1) until the object slides")
    if zoom:
        _pump_zoom(axes[0][1], series, float(t_fail), float(paper))
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.13, 1, 1))
    return fig


# --------------------------------------------------------------------------- Sec. VII-A
HW_PROFILES = ("slow", "fast")
HW_OBJECTS = ("cup", "bottle")


@styled
def hardware_profiles(summary: Mapping[str, Any], series: Mapping[str, np.ndarray], *, tray: str = "hanging"):
    """Base and tray x-velocity for the slow/fast profiles (rows) and each object present (columns)."""
    objects = [o for o in HW_OBJECTS if any(f"{p}_{o}_{tray}_t" in series for p in HW_PROFILES)]
    if not objects:
        raise KeyError(f"{HW_PROFILES[0]}_{HW_OBJECTS[0]}_{tray}_t")
    fig, axes = plt.subplots(2, len(objects), figsize=(max(8.0, 5.0 * len(objects)), 6.2), sharex=True, sharey=True,
                             squeeze=False)
    t_stab = summary.get("t_stabilize", {}) or {}
    var = "hanging_lqr" if tray == "hanging" else "static"
    for i, prof in enumerate(HW_PROFILES):
        for j, obj in enumerate(objects):
            ax = axes[i][j]
            k = f"{prof}_{obj}_{tray}"
            if f"{k}_t" not in series:
                ax.text(0.5, 0.5, f"no series for {k}", ha="center", transform=ax.transAxes)
                continue
            t = series[f"{k}_t"]
            ax.plot(t, series[f"{k}_v_base"], color=PALETTE["base"], linestyle=(0, (6, 2, 1, 2)), linewidth=1.2,
                    label="base (pivot)")
            ax.plot(t, series[f"{k}_v_tray"], color=PALETTE[var], label="tray CoM")
            if t_stab.get(prof) is not None:
                vline(ax, float(t_stab[prof]), f"LQR on (t = {float(t_stab[prof]):g} s)",
                       color=PALETTE["reference"])
            zero(ax)
            ax.set_title(f"{prof} profile, {obj}")
            if i == 1:
                ax.set_xlabel("time t (s)")
            if j == 0:
                ax.set_ylabel("x-velocity (m/s)")
            ax.legend(loc="upper right")
    fig.suptitle(f"Hardware-like runs (25 Hz, velocity-controlled base): {tray} tray velocity response")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- controllers
#: ratios above this are drawn in the darkest colour (the number is still printed)
RATIO_CLIP = 3.0
#: size (pt) of the heat map's cell labels and tick labels: at the report's page width (about 1070
#: CSS px for a figure SCOREBOARD_WIDTH_IN wide at PNG_DPI) they show at least as large as body text
SCOREBOARD_FONT_PT = 12.0
SCOREBOARD_WIDTH_IN = 10.0
#: at most this many scenarios side by side; more go into further panels (by distance first)
SCOREBOARD_MAX_COLUMNS = 8


def by_distance(scens: list[str]) -> dict[str, list[str]]:
    """Scenarios grouped by their task distance (the ``-1m`` / ``-3m`` suffix; '' without one), in order."""
    import re

    groups: dict[str, list[str]] = {}
    for sc in scens:
        m = re.search(r"-(\d+(?:\.\d+)?m)$", sc)
        groups.setdefault(m.group(1) if m else "", []).append(sc)
    return groups


def _scoreboard_panels(scens: list[str]) -> list[list[str]]:
    """Scenarios split into panels: one per task distance (:func:`by_distance`), then chunks of
    at most :data:`SCOREBOARD_MAX_COLUMNS`."""
    groups = by_distance(scens)
    if len(groups) > 1 and any(len(g) < 2 for g in groups.values()):
        groups = {"": list(scens)}  # no distance structure worth splitting by
    n = SCOREBOARD_MAX_COLUMNS
    return [g[i:i + n] for g in groups.values() for i in range(0, len(g), n)]


@styled
def scoreboard(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Task time / minimum-time bound per candidate (rows) and scenario (columns) as an annotated
    heat map, one panel per task distance; '–' did not settle, '!' settled but s_min < 0 or final
    pivot error >= 1 cm.  Labels are :data:`SCOREBOARD_FONT_PT` so they read at page width."""
    res = summary["results"]
    cands = list(summary.get("candidates") or res.keys())
    scens = list(summary.get("scenarios") or sorted({s for c in cands for s in res.get(c, {})}))
    panels = _scoreboard_panels(scens)
    fs = SCOREBOARD_FONT_PT
    row_in = 0.36 * fs / 10.0
    heights = [len(cands) * row_in + 1.6 for _ in panels]  # rows plus the rotated scenario names
    width = min(SCOREBOARD_WIDTH_IN, 4.0 + 0.95 * max(len(p) for p in panels))
    fig, axes = plt.subplots(len(panels), 1, figsize=(width, sum(heights) + 0.9), squeeze=False,
                             gridspec_kw={"height_ratios": heights}, layout="constrained")
    cmap = plt.get_cmap("YlOrRd").with_extremes(bad="#dddddd")  # grey: never settled
    winner = summary.get("winner")
    im = None
    for ax, cols in zip(axes[:, 0], panels):
        ratio = np.full((len(cands), len(cols)), np.nan)
        bad = np.zeros_like(ratio, dtype=bool)
        for i, c in enumerate(cands):
            for j, sc in enumerate(cols):
                m = (res.get(c, {}) or {}).get(sc) or {}
                if m.get("ratio_to_bound") is not None:
                    ratio[i, j] = float(m["ratio_to_bound"])
                s_min, err = m.get("s_min"), m.get("final_pivot_error")
                bad[i, j] = (s_min is not None and not is_safe(m)) or (err is not None and not is_accurate(m))
        im = ax.imshow(np.ma.masked_invalid(np.minimum(ratio, RATIO_CLIP)), cmap=cmap, vmin=1.0,
                       vmax=RATIO_CLIP, aspect="auto")
        for i in range(len(cands)):
            for j in range(len(cols)):
                v = ratio[i, j]
                txt = ("–" if not np.isfinite(v) else f"{v:.2f}") + ("!" if bad[i, j] else "")
                dark = np.isfinite(v) and v > 1.0 + 0.6 * (RATIO_CLIP - 1.0)
                ax.text(j, i, txt, ha="center", va="center", fontsize=fs, color="white" if dark else "black")
        ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right", fontsize=fs)
        ax.set_yticks(range(len(cands)), cands, fontsize=fs)
        for lab in ax.get_yticklabels():
            if lab.get_text() == winner:
                lab.set_fontweight("bold")
        ax.grid(False)
        ax.set_ylabel("candidate (winner in bold)", fontsize=fs)
        ax.set_xlabel("scenario", fontsize=fs)
    cb = fig.colorbar(im, ax=list(axes[:, 0]), fraction=0.025, pad=0.02)
    cb.set_label(f"task time / bound (–; ≥ {RATIO_CLIP:g} darkest)", fontsize=fs)
    cb.ax.tick_params(labelsize=fs)
    fig.suptitle("Task time / minimum-time bound\n(–: never settled; !: s_min < 0 or final error ≥ 1 cm)",
                 fontsize=fs + 1)
    return fig


def runs_scenarios(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]) -> list[str]:
    """The scoreboard's scenarios whose velocity series were recorded (what :func:`controller_runs` can draw)."""
    scens = list(summary.get("scenarios") or [])
    return [s for s in scens if any(k.endswith(f"__{s}__v_tray") for k in series)]


def _family_style(c: str) -> str:
    """Line style of a candidate's family: feedback solid, planned moves dashed, planned + feedback dash-dot."""
    return "-." if "+" in c else ("--" if c.startswith(("ruckig", "mintime")) else "-")


#: colour of the candidates a controller-runs figure does not highlight
MUTED = "#BBBBBB"


def _label_bound(ax, b: float) -> None:
    """A minimum-time bound as a dotted line with its value written next to it, at the top."""
    vline(ax, b, None, style=":")
    ax.text(b, 0.97, f" bound {b:.2f} s", transform=ax.get_xaxis_transform(), ha="left", va="top",
            color=PALETTE["reference"])


@styled
def controller_runs(summary: Mapping[str, Any], series: Mapping[str, np.ndarray],
                    highlight: tuple[str, ...] = ()):
    """Pivot (top) and tray (bottom) x-velocity in the scenarios with series (the nominal ones):
    the ``highlight`` candidates (default: the winner and the LQR) in colour, every other candidate
    as a thin grey line, and each scenario's minimum-time bound dotted and labelled with its value."""
    scens = runs_scenarios(summary, series)
    if not scens:
        raise KeyError("<candidate>__<scenario>__v_tray")
    cands = [c for c in (summary.get("candidates") or []) if any(k.startswith(f"{c}__") for k in series)]
    shown = [c for c in dict.fromkeys(highlight or (summary.get("winner"), "lqr")) if c in cands]
    muted = [c for c in cands if c not in shown]
    others = tuple(sorted(c for c in cands if c not in PALETTE))
    fig, axes = plt.subplots(2, len(scens), figsize=(max(8.0, 5.5 * len(scens)), 6.4), sharex="col",
                             squeeze=False)
    bounds = summary.get("bounds") or {}
    for j, sc in enumerate(scens):
        for c in muted + shown:  # highlighted curves drawn last, on top
            k = f"{c}__{sc}"
            if f"{k}__t" not in series:
                continue
            t = series[f"{k}__t"]
            hi = c in shown
            label = c if hi else (f"other candidates ({len(muted)})" if c == muted[0] else "_nolegend_")
            for i, sig in enumerate(("v_pivot", "v_tray")):
                axes[i][j].plot(t, series[f"{k}__{sig}"], color=color(c, others) if hi else MUTED, label=label,
                                linewidth=1.8 if hi else 0.9, zorder=3 if hi else 2,
                                linestyle=_family_style(c) if hi else "-")
        for i in range(2):
            if bounds.get(sc) is not None:
                b = float(bounds[sc])
                axes[i][j].set_xlim(0.0, min(float(axes[i][j].get_xlim()[1]), 2.5 * b + 2.0))
                _label_bound(axes[i][j], b)
            zero(axes[i][j])
        axes[0][j].set_title(f"{sc}: pivot x-velocity")
        axes[1][j].set_title(f"{sc}: tray CoM x-velocity")
        axes[1][j].set_xlabel("time t (s)")
        axes[0][j].set_ylabel("pivot velocity (m/s)")
        axes[1][j].set_ylabel("tray CoM velocity (m/s)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), frameon=False)
    fig.suptitle("Controller candidates on the same rest-to-rest transport (nominal scenarios)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


# --------------------------------------------------------------------------- Sec. V / VII-B: the waiter
#: colour of each waiter state (Okabe-Ito, as the palette)
WAITER_STATE_COLORS = {"HOME": "#999999", "FOLLOW": "#0072B2", "SERVE": "#009E73", "RETREAT": "#E69F00"}


def _waiter_states(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]) -> tuple[np.ndarray, list[str]]:
    """The state code per stored sample and the state names."""
    names = list(summary.get("states") or WAITER_STATE_COLORS)
    idx = np.searchsorted(series["tick_t"], series["t"] + 1e-9) - 1
    return series["tick_state"][np.clip(idx, 0, len(series["tick_t"]) - 1)].astype(int), names


@styled
def waiter_path(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Top-down view: room, people, home, the base's path coloured by state and the pivot's path."""
    fig, ax = plt.subplots(figsize=(6.6, 5.4))
    w, h = summary["room"]
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.3", lw=1)
    hx, hy, _ = summary["home"]
    ax.plot(hx, hy, "s", mfc="none", color="0.4", ms=10, label="home")
    state, names = _waiter_states(summary, series)
    x, y = series["base_x"], series["base_y"]
    for i, name in enumerate(names):
        xm = np.where(state == i, x, np.nan)  # NaN breaks the line outside the state
        ax.plot(xm, np.where(state == i, y, np.nan), color=WAITER_STATE_COLORS.get(name, "k"), lw=2, label=name)
    if "pivot_x" in series:
        ax.plot(series["pivot_x"], series["pivot_y"], color="k", lw=0.8, ls="--", label="pivot (tray)")
    for p in summary["people"]:
        ax.add_patch(plt.Circle(p["position"], 0.22, color="#CC79A7", alpha=0.7))
        ax.annotate(p["id"], p["position"], textcoords="offset points", xytext=(0, 14), ha="center", fontsize=8)
    for s in summary.get("serves") or []:
        k = int(np.searchsorted(series["t"], s["t_arrive"]))
        if k < len(x):
            ax.plot(x[k], y[k], "*", color="k", ms=10)
    ax.set_aspect("equal")
    ax.set_xlim(-0.2, w + 0.2)
    ax.set_ylim(-0.2, h + 0.2)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Base path by state (stars: arrival at a person)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


@styled
def waiter_timeline(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """State timeline, tray swing and friction margin s* over the demo."""
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 6.0), sharex=True, gridspec_kw={"height_ratios": [0.6, 1.5, 1.5]})
    t = series["t"]
    state, names = _waiter_states(summary, series)
    ax = axes[0]
    edges = np.flatnonzero(np.diff(state)) + 1
    starts, ends = np.r_[0, edges], np.r_[edges, len(t) - 1]
    for a, b in zip(starts, ends):
        name = names[state[a]]
        ax.axvspan(t[a], t[b], color=WAITER_STATE_COLORS.get(name, "k"), alpha=0.8, lw=0)
        if t[b] - t[a] > 0.06 * (t[-1] - t[0]):
            ax.text(0.5 * (t[a] + t[b]), 0.5, name, ha="center", va="center", fontsize=8, color="white")
    ax.set_yticks([])
    ax.grid(False)
    ax.set_title("State machine, tray swing and friction margin over the demo")
    axes[1].plot(t, series["swing_deg"], color=PALETTE["hanging"])
    axes[1].axhline(1.0, color=PALETTE["reference"], ls=":", lw=1, label="1°")
    for s in summary.get("serves") or []:
        if s.get("t_done") is not None:
            axes[1].plot(s["t_done"], s["swing_deg_at_done"], "v", color=PALETTE["hanging_lqr"])
    axes[1].set_ylabel("swing (°)")
    axes[1].legend(loc="upper right")
    axes[2].plot(t, series["s_star"], color=PALETTE["hanging_lqr"])
    zero(axes[2])
    axes[2].set_ylabel("s* (N)")
    axes[2].set_xlabel("time t (s)")
    fig.tight_layout()
    return fig


@styled
def waiter_camera(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """The camera still (as Fig. 10): hand-up masks black, hand-down white, the target green."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.imshow(series["camera_rgb"], interpolation="nearest")
    tg = series["camera_target"]
    if np.all(np.isfinite(tg)):
        ax.plot([tg[0]], [tg[1]], "o", color="lime", ms=12, mec="k")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    ax.set_title(f"Camera view at t = {summary.get('camera_still_t', float('nan')):.1f} s")
    return fig


# --------------------------------------------------------------------------- fastest transport
@styled
def fastest_transport(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """t_min vs a_max (hanging and static tray, per preset and distance), the rope-length
    sweep, and the robust plan's planned vs simulated s*(t)."""
    rows = summary["table"]
    has_robust = "robust__t_sim" in series
    fig, axes = plt.subplots(1, 3 if has_robust else 2, figsize=(13 if has_robust else 9, 5.0))
    ax = axes[0]
    keys = sorted({(r["preset"], r["distance_m"]) for r in rows})
    for i, (p, d) in enumerate(keys):
        sel = sorted((r for r in rows if (r["preset"], r["distance_m"]) == (p, d)), key=lambda r: r["a_max"])
        a = [r["a_max"] for r in sel]
        c = f"C{i % 10}"
        ax.plot(a, [r["t_hanging_s"] for r in sel], "o-", color=c, label=f"{p}, {d:g} m hanging")
        ax.plot(a, [r["t_static_s"] for r in sel], "s--", color=c, label=f"{p}, {d:g} m static")
    ax.set_xlabel("acceleration limit a_max (m/s²)")
    ax.set_ylabel("shortest transport time t_min (s)")
    ax.set_title("t_min vs a_max")
    handles, labels = ax.get_legend_handles_labels()
    ax = axes[1]
    sw = [r for r in summary["length_sweep"] if r["t_min_s"] is not None]
    ax.plot([r["length_m"] for r in sw], [r["t_min_s"] for r in sw], "o-", color=PALETTE["reference"])
    ax.set_xlabel("rope length l (m)")
    ax.set_ylabel("t_min (s), paper preset, hanging")
    ax.set_title("t_min vs rope length")
    if has_robust:
        ax = axes[2]
        nom, worst = PALETTE["hanging_lqr"], PALETTE["mpc"]
        ax.plot(series["robust__t_sim"], series["robust__s_sim"], color=nom,
                label="simulated (dt = 0.01 s), nominal object")
        tp = series["robust__t_planned"]
        order = np.argsort(tp)
        ax.plot(tp[order], series["robust__s_planned_nominal"][order], "o", ms=3.5, color="black",
                label="planned, nominal object")
        ax.plot(tp[order], series["robust__s_planned"][order], "x", ms=4.5, color="black",
                label="planned, least-margin model")
        if "robust__t_sim_worst" in series:
            ax.plot(series["robust__t_sim_worst"], series["robust__s_sim_worst"], color=worst,
                    label="simulated, least-margin model")
        zero(ax)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("friction margin s* (N)")
        ax.set_title("Robust plan: planned vs simulated s*")
        h2, l2 = ax.get_legend_handles_labels()
        fig.legend(h2, l2, loc="lower right", bbox_to_anchor=(0.99, 0.0), frameon=False)
    # the presets' legend under the first two panels, the robust plan's under the third
    fig.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.03, 0.0), ncol=3, frameon=False)
    rows_of_legend = -(-len(labels) // 3)
    fig.tight_layout(rect=(0, min(0.45, 0.05 * rows_of_legend + 0.02), 1, 1))
    return fig
