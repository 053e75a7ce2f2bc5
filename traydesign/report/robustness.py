"""The report's robustness section: failure probabilities with their intervals, task-time
distributions and ``s_min`` against the parameter that drives it most (Monte Carlo study
``robustness``)."""

from __future__ import annotations

from typing import Any, Mapping

import matplotlib.pyplot as plt
import numpy as np

from . import figures as F
from .cache import CachedResult
from .document import Doc, data_link
from .numbers import fmt
from .render import Para, Table

#: what each uncertain parameter is, with its unit (for axis labels and tables)
PARAM_LABELS = {"mu": "friction coefficient μ", "noise_sigma": "measurement noise σ (m)",
                "object_mass": "object mass (kg)", "object_height": "object height (m)",
                "length_ratio": "rope length / nominal", "com_offset_x": "CoM offset x (m)",
                "com_offset_y": "CoM offset y (m)", "latency_periods": "latency (control periods)",
                "swing_angle_deg": "initial swing (°)", "swing_direction_deg": "initial swing direction (°)",
                "a_max": "acceleration limit a_max (m/s²)"}


def param_label(name: str) -> str:
    return PARAM_LABELS.get(name, name.replace("_", " "))


RATES = (("p_slide", "P(slide): s_min < 0", "o"), ("p_unsettled", "P(unsettled)", "s"),
         ("p_fail", "P(fail the pass rule)", "D"))


def _cands(summary: Mapping[str, Any]) -> list[str]:
    return list(summary.get("candidates") or summary["results"])


@F.styled
def rates(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Per candidate: P(slide), P(unsettled) and P(fail) with Wilson 95 % intervals."""
    cands = _cands(summary)
    fig, ax = plt.subplots(figsize=(7.5, 0.6 * len(cands) + 2.0))
    for j, (key, label, marker) in enumerate(RATES):
        y = np.arange(len(cands)) + (j - 1) * 0.22
        p = np.array([summary["results"][c][key] for c in cands])
        ci = np.array([summary["results"][c][key + "_ci95"] for c in cands])
        err = [np.maximum(p - ci[:, 0], 0), np.maximum(ci[:, 1] - p, 0)]  # round-off never makes one negative
        ax.errorbar(p, y, xerr=err, fmt=marker, capsize=3, label=label,
                    color=F.EXTRA[j], markersize=5)
    ax.set_yticks(range(len(cands)), cands)
    ax.invert_yaxis()
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel(f"probability over {summary['samples']} sampled situations (bars: Wilson 95 % interval)")
    ax.set_title("Robustness: how often each controller lets the object slide or fails to settle")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=3, frameon=False)
    fig.tight_layout()
    return fig


@F.styled
def task_times(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """Empirical CDF of the task time per candidate; unsettled samples never arrive, so a curve
    tops out at 1 - P(unsettled)."""
    cands = _cands(summary)
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    n = summary["samples"]
    for c in cands:
        t = np.sort(np.asarray(series[f"{c}__task_time"], float))
        t = t[np.isfinite(t)]
        if t.size:
            ax.step(np.concatenate([[t[0]], t]), np.arange(t.size + 1) / n, where="post",
                    color=F.color(c, tuple(sorted(cands))), label=f"{c} ({t.size}/{n} settled)")
    ax.axhline(0.95, color=F.PALETTE["reference"], linestyle=":", linewidth=1.0, label="95 %")
    end = (summary.get("task") or {}).get("duration_s")
    if end:  # settling must hold for the last second of the run, so nothing settles after end - 1
        F.vline(ax, end - 1.0, "latest possible task time (end of run - 1 s)", ":")
        ax.set_xlim(0, end)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("task time: settled from (s)")
    ax.set_ylabel("fraction of samples settled")
    ax.set_title("Task-time distribution (empirical CDF; the rest never settled)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


@F.styled
def s_min_vs_parameter(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]):
    """``s_min`` of every sample against each candidate's most influential parameter."""
    cands = _cands(summary)
    names = [str(x) for x in series["param_names"]]
    P = np.asarray(series["params"], float)
    fig, axes = plt.subplots(1, len(cands), figsize=(3.2 * len(cands) + 0.8, 3.4), squeeze=False, sharey=True)
    for ax, c in zip(axes[0], cands):
        par = summary["results"][c].get("most_influential")
        s = np.asarray(series[f"{c}__s_min"], float)
        if par is None:
            ax.text(0.5, 0.5, "no varying parameter", ha="center", transform=ax.transAxes)
            continue
        rho = summary["sensitivity"][c][par]
        ax.scatter(P[:, names.index(par)], np.where(np.isfinite(s), s, np.nan), s=9,
                   color=F.color(c, tuple(sorted(cands))), alpha=0.75)
        F.zero(ax)
        ax.set_xlabel(param_label(par))
        ax.set_title(f"{c}: Spearman ρ = {rho:+.2f}", fontsize=9.5)
    axes[0][0].set_ylabel("s_min (N)")
    fig.suptitle("Friction margin against the most influential uncertain parameter")
    fig.tight_layout()
    return fig


def ties(summary: Mapping[str, Any], series: Mapping[str, np.ndarray]) -> str:
    """A sentence for each group of candidates with the same P(slide), P(unsettled) and P(fail):
    whether they fail in the same samples, and what separates them (median task time, the 5th
    percentile of s_min)."""
    groups: dict[tuple, list[str]] = {}
    for c in _cands(summary):
        res = summary["results"][c]
        groups.setdefault(tuple(res[k] for k, _, _ in RATES), []).append(c)
    out = []
    for key, cs in groups.items():
        if len(cs) < 2:
            continue
        fails = [series.get(f"{c}__fail") for c in cs]
        same = all(f is not None for f in fails) and all(np.array_equal(fails[0], f) for f in fails[1:])
        res = {c: summary["results"][c] for c in cs}
        p50 = ", ".join(f"`{c}` {fmt(res[c]['task_time_s'].get('p50'), 3, 's')}" for c in cs)
        s05 = ", ".join(f"`{c}` {fmt(res[c].get('s_min_p05'), 3, 'N')}" for c in cs)
        out.append(f"{', '.join(f'`{c}`' for c in cs)} tie: the same P(slide), P(unsettled) and P(fail)"
                   + (" (they fail in the very same samples)" if same else "")
                   + f". What separates them is how fast and how safely they carry when they succeed: median task "
                   f"time {p50}; 5th percentile of s_min {s05}.")
    return " ".join(out)


def section(doc: Doc, r: CachedResult) -> None:
    """Figures and the summary table of the ``robustness`` study into ``doc``."""
    s = r.summary
    task = s.get("task", {})
    doc.add(Para(f"{s['samples']} situations drawn from the uncertainty model (seed {s['seed']}), the same for every "
                 f"candidate; each runs the scoreboard's transport task ({fmt(task.get('distance_m'), 3, 'm')}, "
                 f"hardware-like 25 Hz loop, {fmt(task.get('duration_s'), 3, 's')} simulated) on the full "
                 "tray-object simulator. The controllers are designed for the nominal system; every sampled value "
                 "is unknown to them. Intervals: Wilson 95 %. Sensitivity: Spearman rank correlation of s_min, "
                 "and of the failure indicator, with each parameter. More samples: "
                 "`traydesign study robustness --samples 2000`, locally or on a Dask cluster "
                 "(`--executor dask`)."))
    doc.figure(lambda: rates(s, r.series), "robustness_rates",
               "P(slide), P(unsettled) and P(fail) per candidate with Wilson 95 % intervals",
               "Fraction of the sampled situations in which the object slides (s_min < 0), the tray never settles "
               "by the scoreboard's rule, or the run fails the pass rule (either, or final error >= 1 cm).")
    doc.figure(lambda: task_times(s, r.series), "robustness_task_times", "Task-time distributions",
               "Empirical CDF of the task time (settled from) over the samples; a curve ends at the fraction "
               "that settled.")
    doc.figure(lambda: s_min_vs_parameter(s, r.series), "robustness_sensitivity",
               "s_min against the most influential parameter",
               "Each dot is one sample; the parameter is the one whose rank correlation with s_min is largest "
               "in magnitude for that candidate.")
    rows = []
    for c in _cands(s):
        res = s["results"][c]

        def pc(key):
            lo, hi = res[key + "_ci95"]
            return f"{res[key]:.3f} [{lo:.3f}, {hi:.3f}]"

        t = res["task_time_s"]
        infl = []
        for key, tab in (("most_influential", "sensitivity"), ("most_influential_fail", "sensitivity_fail")):
            mi = res.get(key)
            infl.append("–" if mi is None else f"{param_label(mi).split(' (')[0]} (ρ = {s[tab][c][mi]:+.2f})")
        rows.append([c, pc("p_slide"), pc("p_unsettled"), pc("p_fail"), fmt(t["p50"], 3, "s"), fmt(t["p95"], 3, "s"),
                     fmt(1e3 * res["final_error_m"]["p95"], 3, "mm"), "; ".join(infl)])
    doc.add(Table(["candidate", "P(slide) [95 %]", "P(unsettled) [95 %]", "P(fail) [95 %]", "task time p50",
                   "task time p95", "final error p95", "drives s_min most; failing most"], rows,
                  caption="Monte Carlo robustness per candidate (a '–' percentile falls on an unsettled sample)"))
    tie = ties(s, r.series)
    if tie:
        doc.add(Para(tie))
    doc.add(data_link(r.name))
