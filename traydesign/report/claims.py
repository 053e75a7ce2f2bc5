"""The paper's quantitative claims (Sec. VI, plus Sec. VII-A's damping) checked against a build.

One claim is a dict ``{"claim", "paper", "measured", "holds", "study", "source"}``: ``measured`` is text that
always carries the number(s) of this build, ``holds`` is ``True``/``False``, or ``None`` when the
build's grid does not contain the point the claim is about.

Where claims come from: a study that puts a ``"claims"`` list in its summary is the authority for
its own claims (``source = "study"``); for a study without one they are derived here from its summary
(the study JSON of issue 4), with the rule used stated in the claim text (``source = "report"``).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

Claim = dict[str, Any]

#: tolerance when a claim names a grid point (keys are str(float))
_KEY_TOL = 1e-9
#: the pumping failure time counts as reproduced within this many seconds (5 steps of 10 ms)
T_FAIL_TOL = 0.05
#: "the LQR changes the margin little": largest change at most this fraction of the largest |s_min|
LQR_EFFECT_FRACTION = 0.10
#: "vanishes": the final pivot error with gamma below this (m), the issue's goal
VANISH_M = 0.01
#: "within a few seconds" of the stabilizer start (Sec. VII-A), s
FEW_SECONDS = 5.0


def _num(x: Any) -> float | None:
    if x is None:
        return None
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _n(x: float | None, unit: str = "", digits: int = 4) -> str:
    """A number with a unit, signed for margins; 'none' when absent."""
    if x is None:
        return "none"
    return f"{x:+.{digits}g} {unit}".strip() if unit == "N" else f"{x:.{digits}g} {unit}".strip()


def _grid(summary: Mapping[str, Any], key: str) -> list[tuple[float, Mapping[str, Any]]]:
    block = summary.get(key) or {}
    return sorted(((float(k), v) for k, v in block.items()), key=lambda kv: kv[0])


def _at(grid, x: float):
    for gx, row in grid:
        if abs(gx - x) <= _KEY_TOL:
            return row
    return None


def _claim(claim: str, paper: str, measured: str, holds: bool | None, study: str) -> Claim:
    return {"claim": claim, "paper": paper, "measured": measured, "holds": holds, "study": study}


# --------------------------------------------------------------------------- param-variation
def param_variation(summary: Mapping[str, Any], mu_g: float) -> list[Claim]:
    """Static threshold, hanging first violation, h = 0.3, height trend, l trend, LQR effect."""
    st = "param-variation"
    out: list[Claim] = []
    acc = _grid(summary, "accel")
    hgt = _grid(summary, "height")
    lng = _grid(summary, "length")

    # static tray: violates for every a > mu|g|, feasible below
    above = [(a, _num(r.get("static"))) for a, r in acc if a > mu_g + _KEY_TOL]
    below = [(a, _num(r.get("static"))) for a, r in acc if a < mu_g - _KEY_TOL]
    if above:
        worst_above = max(s for _, s in above if s is not None)
        parts = [f"largest s_min for a > μ|g| ({', '.join(f'{a:g}' for a, _ in above)} m/s²): "
                 f"{_n(worst_above, 'N')}"]
        parts += [f"s_min(a = {a:g}) = {_n(s, 'N')}" for a, s in below]
        holds = all(s is not None and s < 0 for _, s in above) and all(s is not None and s >= 0 for _, s in below)
        out.append(_claim(f"Static tray: violation (s_min < 0) exactly for a > μ|g| = {mu_g:.3f} m/s²",
                          "violates for any a > μ|g| = 0.981 m/s²", "; ".join(parts), holds, st))
    else:
        out.append(_claim(f"Static tray: violation for a > μ|g| = {mu_g:.3f} m/s²",
                          "violates for any a > μ|g| = 0.981 m/s²", "no a > μ|g| in this grid", None, st))

    # hanging tray (with LQR) first violates at a = 3
    series = [(a, _num(r.get("hanging_lqr"))) for a, r in acc]
    first = next((a for a, s in series if s is not None and s < 0), None)
    free = [(a, s) for a, s in series if first is None or a < first]
    last_ok = free[-1] if free else None
    no_stab = next((a for a, r in acc if (_num(r.get("hanging")) or 0.0) < 0), None)
    if first is not None:
        s_first = dict(series)[first]
        measured = f"first violating a = {first:g} m/s² (s_min = {_n(s_first, 'N')})"
    else:
        measured = f"no violation up to a = {acc[-1][0]:g} m/s²" if acc else "no accel grid"
    if last_ok is not None:
        measured += f"; s_min(a = {last_ok[0]:g}) = {_n(last_ok[1], 'N')}"
    measured += f"; without stabilizer: first violation at {'a = %g' % no_stab if no_stab is not None else 'none'}"
    has3 = _at(acc, 3.0) is not None and _at(acc, 2.5) is not None
    holds = (first is not None and abs(first - 3.0) <= _KEY_TOL) if has3 else None
    out.append(_claim("Hanging tray + LQR: feasible through a = 2.5, first violation at a = 3 m/s²",
                      "only starts to violate the constraints at a = 3 m/s²", measured, holds, st))

    # positive margin at h = 0.30 (a = 1)
    row = _at(hgt, 0.30)
    if row is not None:
        s_l, s_h = _num(row.get("hanging_lqr")), _num(row.get("hanging"))
        holds = s_l is not None and s_l > 0 and (s_h is None or s_h > 0)
        out.append(_claim("Hanging tray at h = 0.30 m, a = 1 m/s²: margin still positive",
                          "still positive at h = 30 cm", f"s_min = {_n(s_l, 'N')} (LQR), {_n(s_h, 'N')} "
                          "(no stabilizer)", holds, st))
    elif hgt:
        h_max, r_max = hgt[-1]
        out.append(_claim("Hanging tray at h = 0.30 m, a = 1 m/s²: margin still positive",
                          "still positive at h = 30 cm",
                          f"h = 0.30 not in grid; s_min(h = {h_max:g}) = {_n(_num(r_max.get('hanging_lqr')), 'N')}",
                          None, st))

    # height: hanging margin decreases with h; static independent of h and violated at a = 1
    if len(hgt) >= 2:
        ys = [_num(r.get("hanging_lqr")) for _, r in hgt]
        ok = all(a is not None and b is not None and b <= a + 1e-9 for a, b in zip(ys, ys[1:]))
        out.append(_claim("Hanging tray: margin decreases as the object height h increases",
                          "the constraint margin decreases as height increases",
                          f"s_min from {_n(ys[0], 'N')} (h = {hgt[0][0]:g} m) to {_n(ys[-1], 'N')} "
                          f"(h = {hgt[-1][0]:g} m), {'monotone' if ok else 'not monotone'}", ok, st))
        ss = [_num(r.get("static")) for _, r in hgt]
        if all(s is not None for s in ss):
            spread = max(ss) - min(ss)
            ok = all(s < 0 for s in ss) and spread <= 1e-6 + 0.01 * max(abs(s) for s in ss)
            out.append(_claim("Static tray at a = 1 m/s²: violated for every h, independent of h",
                              "independent of object height, violated even at a = 1 m/s²",
                              f"s_min = {_n(min(ss), 'N')} … {_n(max(ss), 'N')} over h (spread {spread:.2g} N)",
                              ok, st))

    # length: a longer pendulum typically raises the margin
    if len(lng) >= 2:
        ys = [_num(r.get("hanging_lqr")) for _, r in lng]
        steps = [(a, b) for a, b in zip(ys, ys[1:]) if a is not None and b is not None]
        up = sum(b > a for a, b in steps)
        ok = bool(steps) and 2 * up >= len(steps) and ys[-1] is not None and ys[0] is not None and ys[-1] > ys[0]
        out.append(_claim("Longer pendulum typically raises the margin (rule: s_min rises in at least half "
                          "of the steps in l and at the longest l exceeds the shortest)",
                          "increasing l typically increases the constraint margin",
                          f"s_min rises in {up} of {len(steps)} steps; {_n(ys[0], 'N')} at l = {lng[0][0]:g} m, "
                          f"{_n(ys[-1], 'N')} at l = {lng[-1][0]:g} m", ok, st))

    # LQR effect on the margin
    diffs, mags = [], []
    for key in ("accel", "height", "length"):
        for x, r in _grid(summary, key):
            a, b = _num(r.get("hanging_lqr")), _num(r.get("hanging"))
            if a is not None and b is not None:
                diffs.append((abs(a - b), key, x))
                mags.append(abs(b))
    if diffs:
        d, key, x = max(diffs)
        ref = max(mags)
        frac = d / ref if ref > 0 else math.inf
        out.append(_claim(f"Swing attenuation changes the margin little (rule: max |Δs_min| ≤ "
                          f"{LQR_EFFECT_FRACTION:.0%} of the largest |s_min|)",
                          "swing attenuation has a minimal impact on the margin",
                          f"max |s_min(LQR) − s_min(none)| = {d:.3g} N at {key} = {x:g} "
                          f"({frac:.1%} of {ref:.3g} N) over {len(diffs)} grid points",
                          frac <= LQR_EFFECT_FRACTION, st))

    # point-mass limit: no shear, so the margin does not depend on a
    pm = [_num(r.get("point_mass")) for _, r in acc]
    if len(pm) >= 2 and all(p is not None for p in pm):
        spread = max(pm) - min(pm)
        out.append(_claim("Point-mass limit: no shear, margin independent of a",
                          "no shear forces no matter the pivot acceleration",
                          f"s_min = {_n(min(pm), 'N')} … {_n(max(pm), 'N')} over a (spread {spread:.2g} N)",
                          spread <= 1e-6 + 1e-3 * max(abs(p) for p in pm), st))
    return out


# --------------------------------------------------------------------------- integral-term
def integral_term(summary: Mapping[str, Any]) -> list[Claim]:
    st = "integral-term"
    offs = [float(o) for o in summary.get("offsets", [])]
    w = [_num(v) for v in summary.get("error_with_integral", [])]
    wo = [_num(v) for v in summary.get("error_without_integral", [])]
    out: list[Claim] = []
    i5 = next((i for i, o in enumerate(offs) if abs(o - 0.05) <= _KEY_TOL), None)
    if i5 is not None:
        e = wo[i5]
        out.append(_claim("5 cm object offset, LQR without γ: steady-state pivot error > 25 cm",
                          "over 25 cm", f"{100 * e:.3g} cm" if e is not None else "none",
                          e is not None and e > 0.25, st))
        e = w[i5]
        finite = [v for v in w if v is not None]
        worst = max(finite) if finite else None
        out.append(_claim(f"5 cm object offset, LQR with γ: the error vanishes (< {100 * VANISH_M:g} cm)",
                          "~0 (steady-state error removed)",
                          f"{100 * e:.3g} cm at 5 cm" + (f"; largest over offsets {100 * worst:.3g} cm"
                                                         if worst is not None else "")
                          if e is not None else "none",
                          e is not None and worst is not None and worst < VANISH_M, st))
    else:
        out.append(_claim("5 cm object offset: > 25 cm without γ, ~0 with it", "over 25 cm vs ~0",
                          f"0.05 m not among offsets {offs}", None, st))
    i0 = next((i for i, o in enumerate(offs) if abs(o) <= _KEY_TOL), None)
    if i0 is not None and w[i0] is not None and wo[i0] is not None:
        d = abs(w[i0] - wo[i0])
        out.append(_claim(f"No offset: γ makes little difference (|Δ| < {100 * VANISH_M:g} cm)",
                          "including γ makes little difference",
                          f"{100 * w[i0]:.3g} cm with γ, {100 * wo[i0]:.3g} cm without", d < VANISH_M, st))
    return out


# --------------------------------------------------------------------------- pump-failure
def pump_failure(summary: Mapping[str, Any]) -> list[Claim]:
    st = "pump-failure"
    paper = _num(summary.get("paper_t_fail")) or 4.69
    t = _num(summary.get("t_fail"))
    out = [_claim(f"Energy pumping (eq. 11, a = 0.5 m/s², μ = 0.1) makes the hanging tray fail at "
                  f"t = {paper:g} s (within {T_FAIL_TOL:g} s)", f"t = {paper:g} s",
                  f"t = {t:.3g} s (Δ = {t - paper:+.3f} s)" if t is not None else "no violation (t_fail none)",
                  t is not None and abs(t - paper) <= T_FAIL_TOL, st)]
    s = _num(summary.get("static_s_min"))
    if "static_s_min" in summary:
        out.append(_claim("Same acceleration magnitude on the static tray: no sliding (s_min ≥ 0)",
                          "too low for any sliding with a static tray", f"s_min = {_n(s, 'N')}",
                          s is not None and s >= 0, st))
    return out


# --------------------------------------------------------------------------- swing-attenuation
def swing_attenuation(summary: Mapping[str, Any]) -> list[Claim]:
    st = "swing-attenuation"
    speed = summary.get("tray_speed_final") or {}
    settle = summary.get("settling_time") or {}
    v_l, v_n = _num(speed.get("lqr")), _num(speed.get("none"))
    t_l = _num(settle.get("lqr"))
    t_stab = _num(summary.get("t_stabilize"))
    after = t_l - t_stab if (t_l is not None and t_stab is not None and t_l >= t_stab) else t_l
    measured = (f"final tray speed {_n(v_l, 'm/s', 3)} with LQR vs {_n(v_n, 'm/s', 3)} without; "
                f"settles below 1 cm/s {'%.3g s after the LQR starts' % after if after is not None else 'never'}")
    holds = (v_l is not None and v_n is not None and t_l is not None and v_n > 10 * v_l)
    return [_claim("LQR damps the swing quickly; without it the tray keeps swinging "
                   "(rule: settles, final speed ≥ 10× lower)", "quickly damps out the tray's velocity",
                   measured, holds, st)]


# --------------------------------------------------------------------------- hardware-profiles
def hardware_profiles(summary: Mapping[str, Any]) -> list[Claim]:
    st = "hardware-profiles"
    settle = summary.get("settling_time") or {}
    t_stab = summary.get("t_stabilize") or {}
    if not settle:
        return []
    delays, never = [], []
    for k, v in sorted(settle.items()):
        prof = k.split("_")[0]
        t0 = _num(t_stab.get(prof))
        v = _num(v)
        if v is None:
            never.append(k)
        else:
            delays.append((v - t0 if (t0 is not None and v >= t0) else v, k))
    measured = (f"slowest: {max(delays)[0]:.3g} s after the LQR starts ({max(delays)[1]})" if delays else "")
    if never:
        measured += ("; " if measured else "") + f"never settles: {', '.join(never)} ({len(never)} of {len(settle)} runs)"
    holds = not never and bool(delays) and max(delays)[0] <= FEW_SECONDS
    return [_claim(f"Hardware-like runs (Sec. VII-A): the LQR damps the tray within a few seconds "
                   f"(rule: ≤ {FEW_SECONDS:g} s, every hanging run)", "damping out the tray's velocity "
                   "within a few seconds", measured, holds, st)]


DERIVE = {
    "param-variation": param_variation,
    "swing-attenuation": swing_attenuation,
    "integral-term": integral_term,
    "pump-failure": pump_failure,
    "hardware-profiles": hardware_profiles,
}
#: the claims table lists studies in the paper's order
ORDER = ("param-variation", "swing-attenuation", "integral-term", "pump-failure", "hardware-profiles")


def collect(summaries: Mapping[str, Mapping[str, Any]], mu_g: float) -> list[Claim]:
    """All claims of the studies in ``summaries`` (name -> summary), in the paper's order.

    A study's own ``summary["claims"]`` wins; otherwise the claims are derived here.
    """
    out: list[Claim] = []
    for name in ORDER:
        if name not in summaries:
            continue
        s = summaries[name]
        own = s.get("claims")
        if isinstance(own, list) and own:
            out += [{"study": name, **{k: c.get(k) for k in ("claim", "paper", "measured", "holds")},
                     "source": "study"} for c in own]
        else:
            derived = param_variation(s, mu_g) if name == "param-variation" else DERIVE[name](s)
            out += [{**c, "source": "report"} for c in derived]
    return out
