"""The report's robustness section: failure probabilities with their intervals, task-time
distributions and ``s_min`` against the parameter that drives it most (Monte Carlo study
``robustness``), for each uncertainty model the study ran under, side by side (the built-in
``hardware`` and ``design-point`` models of :mod:`traydesign.uncertainty`)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from .. import uncertainty as unc
from . import figures as F
from .cache import CachedResult
from .document import Doc
from .numbers import fmt
from .render import Para, Table
#: what each uncertain parameter is, with its unit (for axis labels and tables)
PARAM_LABELS = {"mu": "friction coefficient μ", "noise_sigma": "measurement noise σ (m)",
                "object_mass": "object mass (kg)", "object_height": "object height (m)",
                "length_ratio": "rope length / nominal", "com_offset_x": "CoM offset x (m)",
                "com_offset_y": "CoM offset y (m)", "com_offset_r": "CoM offset from the centre (m)",
                "latency_periods": "latency (control periods)",
                "swing_angle_deg": "initial swing (°)", "swing_direction_deg": "initial swing direction (°)",
                "a_max": "acceleration limit a_max (m/s²)"}


def param_label(name: str) -> str:
    return PARAM_LABELS.get(name, name.replace("_", " "))


RATES = (("p_slide", "P(slide): s_min < 0", "o"), ("p_unsettled", "P(unsettled)", "s"),
         ("p_fail", "P(fail the pass rule)", "D"))
def model_name(summary: Mapping[str, Any]) -> str:
    """The built-in uncertainty model a run drew from (:func:`traydesign.uncertainty.name_of`), or
    "a model file" for any other."""
    return unc.name_of(dict(summary["uncertainty"])) or "a model file"


def _range(d: Mapping[str, Any], unit: str = "") -> str:
    lo, hi = unc.support(dict(d))
    return fmt(lo, 3, unit) if lo == hi else f"{fmt(lo, 3)}–{fmt(hi, 3, unit)}"


def model_ranges(summary: Mapping[str, Any]) -> str:
    """The friction and acceleration-limit ranges of a run's model, as text."""
    u = summary["uncertainty"]
    return f"μ {_range(u['mu'])}, a_max {_range(u['a_max'], 'm/s²')}"


def _cands(summary: Mapping[str, Any]) -> list[str]:
    return list(summary.get("candidates") or summary["results"])


def _all_cands(results: Sequence[CachedResult]) -> list[str]:
    """Every candidate of the runs, in the order they first appear."""
    return list(dict.fromkeys(c for r in results for c in _cands(r.summary)))


def _title(r: CachedResult) -> str:
    return f"{model_name(r.summary)} ({model_ranges(r.summary)})"


@F.styled
def rates(results: Sequence[CachedResult]):
    """Per candidate: P(slide), P(unsettled) and P(fail) with Wilson 95 % intervals, one panel per
    run (uncertainty model)."""
    cands = _all_cands(results)
    fig, axes = plt.subplots(1, len(results), figsize=(4.6 * len(results) + 2.4, 0.6 * len(cands) + 2.4),
                             squeeze=False, sharey=True, sharex=True)
    top = max(hi for r in results for res in r.summary["results"].values() for k, _, _ in RATES
              for hi in res[k + "_ci95"][1:])
    for ax, r in zip(axes[0], results):
        s = r.summary
        for j, (key, label, marker) in enumerate(RATES):
            rows = [(i, s["results"][c]) for i, c in enumerate(cands) if c in s["results"]]
            y = np.array([i for i, _ in rows]) + (j - 1) * 0.22
            p = np.array([res[key] for _, res in rows])
            ci = np.array([res[key + "_ci95"] for _, res in rows])
            err = [np.maximum(p - ci[:, 0], 0), np.maximum(ci[:, 1] - p, 0)]  # round-off never makes one negative
            ax.errorbar(p, y, xerr=err, fmt=marker, capsize=3, label=label, color=F.EXTRA[j], markersize=5)
        ax.set_xlabel(f"probability over {s['samples']} samples")
        ax.set_title(_title(r), fontsize=9.5)
    axes[0][0].set_xlim(-0.01, min(1.0, 1.15 * top) + 0.01)  # the largest upper bound sets the scale
    axes[0][0].set_yticks(range(len(cands)), cands)
    axes[0][0].invert_yaxis()
    fig.suptitle("Robustness: how often each controller lets the object slide or fails to settle "
                 "(bars: Wilson 95 % intervals)")
    fig.legend(*axes[0][0].get_legend_handles_labels(), loc="lower center", ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    return fig


@F.styled
def task_times(results: Sequence[CachedResult]):
    """Empirical CDF of the task time per candidate, one panel per run; unsettled samples never
    arrive, so a curve tops out at 1 - P(unsettled)."""
    cands = tuple(sorted(_all_cands(results)))
    fig, axes = plt.subplots(1, len(results), figsize=(4.6 * len(results) + 1.6, 4.8), squeeze=False, sharey=True)
    for ax, r in zip(axes[0], results):
        s, n = r.summary, r.summary["samples"]
        for c in _cands(s):
            t = np.sort(np.asarray(r.series[f"{c}__task_time"], float))
            t = t[np.isfinite(t)]
            if t.size:
                ax.step(np.concatenate([[t[0]], t]), np.arange(t.size + 1) / n, where="post",
                        color=F.color(c, cands), label=c)
        ax.axhline(0.95, color=F.PALETTE["reference"], linestyle=":", linewidth=1.0, label="95 %")
        end = (s.get("task") or {}).get("duration_s")
        if end:  # settling must hold for the last second of the run, so nothing settles after end - 1
            F.vline(ax, end - 1.0, "latest possible task time (end of run - 1 s)", ":")
            ax.set_xlim(0, end)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("task time: settled from (s)")
        ax.set_title(_title(r), fontsize=9.5)
    axes[0][0].set_ylabel("fraction of samples settled")
    fig.suptitle("Task-time distribution (empirical CDF; the rest never settled)")
    fig.legend(*axes[0][0].get_legend_handles_labels(), loc="lower center", ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    return fig


@F.styled
def s_min_vs_parameter(results: Sequence[CachedResult]):
    """``s_min`` of every sample against each candidate's most influential parameter: one column
    per run, one row per candidate (so the panels keep their size in the report's column)."""
    cands = _all_cands(results)
    fig, axes = plt.subplots(len(cands), len(results), figsize=(3.6 * len(results) + 0.8, 2.9 * len(cands)),
                             squeeze=False)
    for col, r in zip(axes.T, results):
        s, series = r.summary, r.series
        names = [str(x) for x in series["param_names"]]
        P = np.asarray(series["params"], float)
        for ax, c in zip(col, cands):
            par = s["results"][c].get("most_influential") if c in s["results"] else None
            if par is None:
                ax.text(0.5, 0.5, "no varying parameter", ha="center", transform=ax.transAxes)
                continue
            sm = np.asarray(series[f"{c}__s_min"], float)
            rho = s["sensitivity"][c][par]
            ax.scatter(P[:, names.index(par)], np.where(np.isfinite(sm), sm, np.nan), s=9,
                       color=F.color(c, tuple(sorted(cands))), alpha=0.75)
            F.zero(ax)
            ax.set_xlabel(param_label(par))
            ax.set_title(f"{c}, {model_name(s)}: ρ = {rho:+.2f}", fontsize=9.5)
    for ax in axes[:, 0]:
        ax.set_ylabel("s_min (N)")
    fig.suptitle("Friction margin against the most influential uncertain parameter (Spearman ρ)")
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


def _interval(res: Mapping[str, Any], key: str) -> str:
    lo, hi = res[key + "_ci95"]
    return f"{res[key]:.3f} [{lo:.3f}, {hi:.3f}]"


def _influence(s: Mapping[str, Any], c: str) -> str:
    res, out = s["results"][c], []
    for key, tab in (("most_influential", "sensitivity"), ("most_influential_fail", "sensitivity_fail")):
        mi = res.get(key)
        out.append("–" if mi is None else f"{param_label(mi).split(' (')[0]} (ρ = {s[tab][c][mi]:+.2f})")
    return "; ".join(out)


def data_file(r: CachedResult) -> str:
    """The report's data file of a run (``data/<run>.json``), which ``--from-sample`` reads."""
    return f"data/{r.name}.json"


def nominal_about(results) -> str:
    """The nominal system the studies' controllers are designed for: its preset and friction."""
    from ..params import preset

    names = sorted({r.summary.get("config", {}).get("preset", "paper") for r in results})
    return "; ".join(f"the {n} preset, μ = {preset(n).mu:g}" for n in names)


def slides_held_at_rest(summaries: Sequence[Mapping[str, Any]]) -> str | None:
    """The sentence on the slides where the object held at rest: per candidate and uncertainty
    model its margin at rest there (median, largest; ``slid_safe_rest_margin``), how many samples
    had more, and the median sample's margin; ``None`` where no candidate slid so (or the data
    predate those numbers)."""
    thin = [(s, c, res["slid_safe_rest_margin"]) for s in summaries
            for c, res in s["results"].items() if res.get("slid_safe_rest_margin")]
    if not thin:
        return None
    return ("Where the object holds at rest and slides during the task anyway, its margin at rest: "
            + "; ".join(f"`{c}` under {model_name(s)}: median {fmt(t['median_N'], 3, 'N')}, at most "
                        f"{fmt(t['max_N'], 3, 'N')}" + _more(t["samples_with_more"])
                        + (f", against {fmt(s['rest_margin_median_N'], 3, 'N')} for the median sample"
                           if s.get("rest_margin_median_N") is not None else "")
                        for s, c, t in thin) + ".")


def _more(n: int) -> str:
    """The samples with more margin at rest than any that slid (none of them slid)."""
    return {0: " (no sample had more)", 1: " (the one sample with more did not slide)"}.get(
        n, f" (none of the {n} samples with more slid)")


def plans_table(results: Sequence[CachedResult]) -> Table | None:
    """The robust plans each run played (``plans`` of its summary): the rope length each was
    planned on, its duration, the offset it is robust to and how many runs played it; ``None``
    if no run recorded a robust plan."""
    rows = [[model_name(r.summary), fmt(p["length_m"], 3, "m"),
             fmt(p["duration_s"], 3, "s") if p["accepted"] else f"not accepted: {p['reason']}",
             fmt(p.get("robust_offset_m"), 3, "m") if p["accepted"] else "–", str(p["runs"])]
            for r in results for p in r.summary.get("plans") or [] if p["kind"] == "fastest"]
    if not rows:
        return None
    return Table(["uncertainty", "rope length planned on", "duration", "robust to an offset of", "runs"], rows,
                 caption="The robust non-sliding plans the Monte Carlo played, each solved once before the samples: "
                         "the nominal rope length's, and one per centimetre of rope length a calibrated candidate "
                         "measured on the sampled trays")


def section(doc: Doc, results: Sequence[CachedResult]) -> None:
    """Figures and tables of the ``robustness`` study's ``results`` (one per uncertainty model,
    the default model's first) into ``doc``, side by side."""
    first = results[0].summary
    task = first.get("task", {})
    models = "; ".join(f"**{model_name(r.summary)}**: {model_ranges(r.summary)}"
                       + (f", {unc.ABOUT[model_name(r.summary)]}" if model_name(r.summary) in unc.ABOUT else "")
                       + f" ({r.summary['samples']} samples, seed {r.summary['seed']})" for r in results)
    doc.add(Para(f"The study runs under {len(results)} uncertainty model{'s' if len(results) > 1 else ''}: "
                 f"{models}. The sampled situations are the same for every candidate; each runs the scoreboard's "
                 f"transport task ({fmt(task.get('distance_m'), 3, 'm')}, hardware-like 25 Hz loop, "
                 f"{fmt(task.get('duration_s'), 3, 's')} simulated) on the full tray-object simulator. The "
                 f"controllers are designed for the nominal system ({nominal_about(results)}); every sampled value "
                 "is unknown to them. Intervals: Wilson 95 %. Sensitivity: Spearman rank correlation of s_min, and of the failure "
                 "indicator, with each parameter. More samples: `traydesign study robustness --uncertainty "
                 "design-point --samples 2000`, locally or on a Dask cluster (`--executor dask`)."))
    doc.figure(lambda: rates(results), "robustness_rates",
               "P(slide), P(unsettled) and P(fail) per candidate with Wilson 95 % intervals",
               "Fraction of the sampled situations in which the object slides (s_min < 0), the tray never settles "
               "by the scoreboard's rule, or the run fails the pass rule (either, or final error >= 1 cm); one "
               "panel per uncertainty model.")
    doc.figure(lambda: task_times(results), "robustness_task_times", "Task-time distributions",
               "Empirical CDF of the task time (settled from) over the samples; a curve ends at the fraction "
               "that settled; one panel per uncertainty model.")
    doc.figure(lambda: s_min_vs_parameter(results), "robustness_sensitivity",
               "s_min against the most influential parameter",
               "Each dot is one sample; the parameter is the one whose rank correlation with s_min is largest "
               "in magnitude for that candidate under that model (one column per model, one row per candidate).")
    rows = []
    for c in _all_cands(results):
        for r in results:
            s = r.summary
            if c not in s["results"]:
                continue
            res = s["results"][c]
            t = res["task_time_s"]
            rows.append([c, model_name(s), _interval(res, "p_slide"), _interval(res, "p_unsettled"),
                         _interval(res, "p_fail"), fmt(t["p50"], 3, "s"), fmt(t["p95"], 3, "s"),
                         fmt(1e3 * res["final_error_m"]["p95"], 3, "mm"), _influence(s, c)])
    doc.add(Table(["candidate", "uncertainty", "P(slide) [95 %]", "P(unsettled) [95 %]", "P(fail) [95 %]",
                   "task time p50", "task time p95", "final error p95", "drives s_min most; failing most"], rows,
                  caption="Monte Carlo robustness per candidate under each uncertainty model (a '–' percentile "
                          "falls on an unsettled sample)"))
    plans = plans_table(results)
    if plans is not None:
        doc.add(plans)
    unplanned = [f"`{c}` {res['no_plan']} of {r.summary['samples']} under {model_name(r.summary)}"
                 for r in results for c, res in r.summary["results"].items() if res.get("no_plan")]
    if unplanned:
        doc.add(Para("Samples without an accepted plan (nothing to run: counted as failures, neither slides nor "
                     "unsettled): " + "; ".join(unplanned) + "."))
    floor = [r for r in results if "p_slide_at_rest" in r.summary]
    if floor:
        doc.add(Para("Where no controller can help: the object slides at rest, before any move, on "
                     + "; ".join(f"{round(r.summary['p_slide_at_rest'] * r.summary['samples'])} of "
                                 f"{r.summary['samples']} samples under {model_name(r.summary)}"
                                 + (" (of each candidate's slides, " + ", ".join(
                                     f"{c}: {res['slid_at_rest']} there and {res['slid_safe_at_rest']} elsewhere"
                                     for c, res in r.summary["results"].items()) + ")"
                                    if r.summary["p_slide_at_rest"] > 0 else "")
                                 for r in floor)
                     + ". A P(slide) below that floor is out of every controller's reach."))
    held = slides_held_at_rest([r.summary for r in results])
    if held:
        doc.add(Para(held))
    worst = [[c, model_name(r.summary), ", ".join(f"{w['index']} ({fmt(w['s_min'], 3, 'N')})"
                                                 for w in r.summary["results"][c]["worst_samples"])]
             for c in _all_cands(results) for r in results if c in r.summary["results"]]
    doc.add(Table(["candidate", "uncertainty", "worst samples: index (s_min)"], worst,
                  caption="The samples with the lowest friction margin ('–': no contact solve succeeded)"))
    doc.add(Para("Any sample I runs again alone, with the same numbers as in the study: "
                 + "; ".join(f"`traydesign simulate --from-sample {data_file(r)} --sample I` ({model_name(r.summary)})"
                             for r in results) + "."))
    for r in results:
        tie = ties(r.summary, r.series)
        if tie:
            doc.add(Para(f"Under {model_name(r.summary)}: {tie}"))
    doc.add(Para("Numbers: " + ", ".join(f"`{data_file(r)}` ({model_name(r.summary)})" for r in results) + "."))
