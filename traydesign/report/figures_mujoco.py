"""Figures of the studies on the second engine: the MuJoCo cross-check, the object error of the
Sec. VII-A experiment with the base-vibration sweep, and the liquid slosh against the freeboard.
Same conventions as :mod:`traydesign.report.figures` (palette, style, SI units except where a
figure says mm)."""

from __future__ import annotations

from typing import Any, Mapping

import matplotlib.pyplot as plt
import numpy as np

from .figures import LABELS, PALETTE, styled

_FLOOR_MM = 1e-5  #: mm, where bars of (numerically) zero slip are drawn on the log axis
#: legend text of the mark on a run whose object left the tray (its distance is then a fall, not an error)
LEFT_TRAY = "object left the tray"


def _mark_left(ax, x, y_mm) -> None:
    """A black cross on each run (``x``, ``y_mm``) whose object left the tray; one legend entry."""
    if len(x):
        ax.scatter(x, y_mm, marker="x", s=60, color="black", linewidths=1.6, zorder=6, label=LEFT_TRAY)


@styled
def crosscheck(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Object slip vs traydesign's s_min, one marker per grid point: MuJoCo (filled) and the
    Coulomb block driven by the rigid model's contact forces (open)."""
    pts = summary["points"]
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    for var, marker in (("static", "s"), ("hanging", "o"), ("hanging_lqr", "^")):
        sel = [p for p in pts if p["variant"] == var]
        if not sel:
            continue
        x = [p["s_min"] for p in sel]
        ax.scatter(x, [max(p["slip_max_m"] * 1e3, _FLOOR_MM) for p in sel], marker=marker, color=PALETTE[var],
                   label=f"{LABELS[var]} (MuJoCo)", zorder=3)
        ax.scatter(x, [max(p["slip_coulomb_m"] * 1e3, _FLOOR_MM) for p in sel], marker=marker, s=70,
                   facecolors="none", edgecolors=PALETTE[var], zorder=4)
    ax.scatter([], [], marker="o", s=70, facecolors="none", edgecolors="black", label="Coulomb block")
    left = [p for p in pts if p.get("left_tray")]
    _mark_left(ax, [p["s_min"] for p in left], [max(p["slip_max_m"] * 1e3, _FLOOR_MM) for p in left])
    bounds = [p["creep_bound_m"] for p in pts if p.get("creep_bound_m")]
    if bounds:
        ax.axhline(min(bounds) * 1e3, color=PALETTE["reference"], linestyle=":", label="elastic creep bound")
    ax.axvline(0.0, color="black", linewidth=0.9)
    ax.set_yscale("log")
    ax.set_xlabel("rigid model's friction margin s_min (N)")
    ax.set_ylabel("max object displacement on the tray (mm)")
    conv = summary.get("convergence") or {}
    ax.set_title("Friction margin vs object slip"
                 + (f" (MuJoCo step {conv['timestep_s'] * 1e3:g} ms)" if conv.get("timestep_s") else ""))
    ax.legend(loc="center left")
    fig.tight_layout()
    return fig


@styled
def object_error(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Largest object error per profile/object/tray: ideal base, then each swept sigma (log scale)."""
    res, sig = summary["results"], summary["sigmas"]
    combos = [(p, o, t) for p, objs in res.items() for o, trays in objs.items() for t in trays]
    labels = ["ideal base"] + [f"σ = {s:g} m/s²" for s in sig]
    n = len(labels)
    fig, ax = plt.subplots(figsize=(max(8.0, 1.3 * len(combos)), 4.6))
    width = 0.8 / n
    cmap = plt.get_cmap("viridis")
    left_x, left_y = [], []
    for j, lab in enumerate(labels):
        vals = []
        x = np.arange(len(combos)) + (j - (n - 1) / 2) * width
        for k, (p, o, t) in enumerate(combos):
            cell = res[p][o][t]
            v = cell.get("ideal_slip_m") if j == 0 else cell["slip_max_m"][j - 1]
            vals.append(max((v or 0.0) * 1e3, _FLOOR_MM))
            if j > 0 and (cell.get("left_tray") or [False] * len(sig))[j - 1]:
                left_x.append(x[k])
                left_y.append(vals[-1])
        ax.bar(x, vals, width, color="#BBBBBB" if j == 0 else cmap(j / max(1, n - 1)), label=lab,
               edgecolor="black", linewidth=0.4)
    _mark_left(ax, left_x, left_y)
    ax.axhline(summary["static_min_m"] * 1e3, color=PALETTE["static"], linestyle="--", label="paper: static > 20 mm")
    ax.axhline(summary["hanging_max_m"] * 1e3, color=PALETTE["hanging_lqr"], linestyle=":",
               label="paper: hanging ≤ 3 mm")
    ax.set_xticks(np.arange(len(combos)), [f"{p}\n{o}\n{t} tray" for p, o, t in combos])
    ax.set_yscale("log")
    ax.set_ylabel("max object error (mm)")
    m = summary.get("sigma_match")
    ax.set_title("Object error on MuJoCo with a lagging, vibrating base"
                 + (f" (σ_match = {m:g} m/s²)" if m is not None else " (no σ reproduces the paper)"))
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


@styled
def slosh(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Free-surface rise at the cup wall vs time on both trays (fast profile), against the freeboard."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for tray in ("static", "hanging"):
        t = series[f"fast_{tray}_t"]
        ax.plot(t, series[f"fast_{tray}_height"] * 1e3, color=PALETTE["hanging_lqr" if tray == "hanging" else tray],
                label=f"{tray} tray (spilled {summary['profiles']['fast'][tray]['spilled_ml']:.3g} ml)")
    t = series["fast_static_t"]
    ax.plot(t, series["fast_static_freeboard"] * 1e3, color=PALETTE["reference"], linestyle="--", label="freeboard")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("surface rise at the wall (mm)")
    ax.set_title(f"Slosh of {summary['fill_ml']:g} ml in the cup, fast profile")
    ax.legend(loc="upper right")
    fig.tight_layout()
    return fig


@styled
def object_error_vs_sigma(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Object error vs vibration RMS, one line per profile/object (solid static, dashed hanging)."""
    res, sig = summary["results"], np.asarray(summary["sigmas"], dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    cmap = plt.get_cmap("tab10")
    combos = [(p, o) for p, objs in res.items() for o in objs]
    left_x, left_y = [], []
    for i, (p, o) in enumerate(combos):
        for tray, style in (("static", "-"), ("hanging", "--")):
            cell = res[p][o].get(tray)
            if cell is None:
                continue
            y = np.maximum(np.asarray(cell["slip_max_m"], dtype=float) * 1e3, _FLOOR_MM)
            ax.plot(sig, y, style, marker="o", markersize=3, color=cmap(i), label=f"{p}, {o}, {tray} tray")
            gone = np.asarray(cell.get("left_tray") or [False] * len(sig), dtype=bool)
            left_x += list(sig[gone])
            left_y += list(y[gone])
    _mark_left(ax, left_x, left_y)
    ax.axhline(summary["static_min_m"] * 1e3, color=PALETTE["static"], linestyle=":", linewidth=1.1)
    ax.axhline(summary["hanging_max_m"] * 1e3, color=PALETTE["hanging_lqr"], linestyle=":", linewidth=1.1)
    ax.set_yscale("log")
    ax.set_xlabel("base vibration RMS σ per axis (m/s²)")
    ax.set_ylabel("max object error (mm)")
    ax.set_title("Object error vs base vibration (solid: static tray, dashed: hanging tray)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig
