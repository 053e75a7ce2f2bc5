"""The report's first screen: what to deploy, and whether the paper holds.

Every number of the summary is a :class:`Fact`: its value, the ``data/<source>.json`` file the
sections read it from and the path of keys inside that file.  The report writes the facts to
``data/summary.json``, so a reader (and a test) can check each one against the section's JSON.

* the deployed controller is the scoreboard's winner, with the study's own rule; its nominal and
  worst ratio of task time to the minimum-time bound; its Monte Carlo P(slide) and P(fail) with
  their Wilson 95 % intervals under each uncertainty model the robustness study ran (``hardware``
  and ``design-point``); the runner-up (the study's rule applied without the winner) and
  what separates the two; the command that generates it as C and the measured step time;
* the paper verdict counts the claims of Sec. VI and VII-A together.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ..uncertainty import ABOUT, name_of
from .claims import PAPER_CLAIM_STUDIES, SECTION_OF
from .numbers import fmt, fmt_time


@dataclass(frozen=True)
class Fact:
    """One number of the summary and where the sections' JSON holds it.

    ``source`` names ``data/<source>.json``; ``path`` the keys (str) and list indices (int) from
    its top level to the value."""

    key: str
    value: Any
    source: str
    path: tuple[str | int, ...]


def lookup(data: Any, path: Sequence[str | int]) -> Any:
    """The value at ``path`` inside ``data`` (KeyError/IndexError when absent)."""
    for p in path:
        data = data[p]
    return data


def _fact(facts: list[Fact], key: str, data: Mapping[str, Any], source: str, *path: str | int) -> Any:
    try:
        v = lookup(data, path)
    except (KeyError, IndexError, TypeError):
        return None
    facts.append(Fact(key, v, source, tuple(path)))
    return v


def _interval(p: float | None, ci: Sequence[float] | None) -> str:
    if p is None:
        return "–"
    txt = fmt(p, 3)
    return txt + (f" (95 % interval {fmt(ci[0], 3)} to {fmt(ci[1], 3)})" if ci else "")


def runner_up(board_module: Any, summary: Mapping[str, Any]) -> tuple[str | None, str]:
    """The candidate the scoreboard's own rule picks when the winner is left out, and why it lost
    (``(None, "")`` when the study module exposes no rule)."""
    pick = getattr(board_module, "pick_winner", None)
    from ..scoreboard import qualifies
    infeasible = getattr(board_module, "infeasible_scenarios", None)
    res, scens, win = summary.get("results") or {}, list(summary.get("scenarios") or []), summary.get("winner")
    rest = {c: r for c, r in res.items() if c != win}
    if pick is None or not rest or win not in res:
        return None, ""
    second = pick(rest, scens)
    why = ""
    if qualifies is not None and infeasible is not None:
        unsafe = set(infeasible(res, scens))
        failed = [s for s in scens if not qualifies(res[second][s], s not in unsafe)]
        if failed:
            why = f"it fails {len(failed)} of {len(scens)} scenarios ({', '.join(failed)})"
        else:
            worst2 = max(res[second][s]["ratio_to_bound"] for s in scens)
            worst1 = max(res[win][s]["ratio_to_bound"] for s in scens)
            why = (f"it passes every scenario too, but its worst ratio to the bound is {fmt(worst2, 3)} "
                   f"against {fmt(worst1, 3)}")
    return second, why


#: the robustness study's data file; its runs under further uncertainty models are ``ROBUSTNESS.<model>``
ROBUSTNESS = "robustness"


def robustness_runs(data: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The data files of the robustness study's runs: the default one first, then the others by name."""
    return sorted((n for n in data if n == ROBUSTNESS or n.startswith(ROBUSTNESS + ".")),
                  key=lambda n: (n != ROBUSTNESS, n))


def _robustness(facts: list[Fact], data: Mapping[str, Mapping[str, Any]], runs: Sequence[str], win: str) -> str:
    """The winner's P(slide) and P(fail) under each uncertainty model the robustness study ran."""
    parts = []
    for n in runs:
        rob = data[n]
        if win not in (rob.get("results") or {}):
            continue
        model = name_of(dict(rob.get("uncertainty") or {})) or n
        got = {key: _fact(facts, f"{key}[{model}]", rob, n, "results", win, key)
               for key in ("p_slide", "p_slide_ci95", "p_fail", "p_fail_ci95")}
        samples = _fact(facts, f"samples[{model}]", rob, n, "samples")
        about = f": {ABOUT[model]}" if model in ABOUT else ""
        parts.append(f"P(slide) = {_interval(got['p_slide'], got['p_slide_ci95'])} and P(fail) = "
                     f"{_interval(got['p_fail'], got['p_fail_ci95'])} under the `{model}` uncertainty model "
                     f"({samples} sampled situations{about})")
    return (f"Under uncertainty (Monte Carlo), `{win}` has " + "; ".join(parts)
            + ". Fail: slid, never settled, or ended 1 cm or more from the target.")


def _runner_up_robustness(facts: list[Fact], data: Mapping[str, Mapping[str, Any]], runs: Sequence[str], win: str,
                          second: str) -> str:
    """Where the Monte Carlo separates the runner-up from the winner: their P(slide) and P(fail)
    under each uncertainty model that ran both and where either differs ("" if none)."""
    parts = []
    for n in runs:
        res = data[n].get("results") or {}
        if win not in res or second not in res:
            continue
        a, b = res[win], res[second]
        keys = [k for k in ("p_slide", "p_fail") if a.get(k) != b.get(k)]
        if not keys:
            continue
        model = name_of(dict(data[n].get("uncertainty") or {})) or n
        for k in keys:
            _fact(facts, f"runner_up_{k}[{model}]", data[n], n, "results", second, k)
        parts.append(f"under `{model}` " + " and ".join(
            f"{'P(slide)' if k == 'p_slide' else 'P(fail)'} {fmt(b[k], 3)} against the winner's {fmt(a[k], 3)}"
            for k in keys))
    return (" In the Monte Carlo it has " + "; ".join(parts) + ".") if parts else ""


@dataclass(frozen=True)
class Summary:
    """The summary's paragraphs (Markdown subset of :mod:`.render`) and its facts."""

    deploy: list[str]
    verdict: list[str]
    facts: list[Fact]


def verdict_counts(claims: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, int]]:
    """Claims that hold / do not / cannot be checked, over the paper and per section."""
    out: dict[str, dict[str, int]] = {}
    for c in claims:
        if c.get("study") not in PAPER_CLAIM_STUDIES:
            continue
        sec = SECTION_OF[c["study"]]
        for k in ("paper", "Sec. " + ("VI" if sec.startswith("VI-") else sec)):
            d = out.setdefault(k, {"claims": 0, "hold": 0, "not_hold": 0})
            d["claims"] += 1
            d["hold"] += c.get("holds") is True
            d["not_hold"] += c.get("holds") is False
    return out


def build_summary(data: Mapping[str, Mapping[str, Any]], build: Mapping[str, Any], claims: Sequence[Mapping],
                  board_module: Any = None, codegen: Mapping[str, Any] | None = None) -> Summary:
    """The summary from the sections' JSON: ``data`` maps a data file's name (``controllers``,
    ``robustness``, ``codegen``) to its content, ``build`` is ``data/build.json``'s content."""
    facts: list[Fact] = []
    deploy: list[str] = []
    board = data.get("controllers")
    if board and board.get("winner"):
        win = _fact(facts, "winner", board, "controllers", "winner")
        scens = list(board.get("scenarios") or [])
        nominal = [s for s in scens if s.startswith("nominal")]
        nom = [(s, _fact(facts, f"nominal_ratio[{s}]", board, "controllers", "results", win, s, "ratio_to_bound"))
               for s in nominal]
        ratios = [((board["results"][win].get(s) or {}).get("ratio_to_bound"), s) for s in scens]
        fin = [(r, s) for r, s in ratios if r is not None]
        txt = f"**Deploy `{win}`**, the controller scoreboard's winner."
        if nom:
            txt += (" Its task time is " + " and ".join(f"{fmt(r, 3)} × the minimum-time bound on `{s}`"
                                                      for s, r in nom if r is not None))
        if fin:
            worst, ws = max(fin)
            _fact(facts, "worst_ratio", board, "controllers", "results", win, ws, "ratio_to_bound")
            txt += (f"; its worst over the {len(scens)} scenarios is {fmt(worst, 3)} (`{ws}`)"
                    + ("" if len(fin) == len(ratios) else f", {len(ratios) - len(fin)} scenarios never settled"))
        deploy.append(txt + ".")
        rob = robustness_runs(data)
        if any(win in (data[n].get("results") or {}) for n in rob):
            deploy.append(_robustness(facts, data, rob, win))
        elif rob:
            deploy.append(f"The Monte Carlo robustness study does not include `{win}`.")
        second, why = runner_up(board_module, board)
        if second is not None:
            deploy.append(f"Runner-up: `{second}`" + (f"; {why}." if why else ".")
                          + _runner_up_robustness(facts, data, rob, win, second))
        deploy.append("Rule: " + str(_fact(facts, "rule", board, "controllers", "rule")))
        cg = data.get("codegen")
        if cg is not None:
            ctrl = _fact(facts, "codegen_controller", cg, "codegen", "controller")
            cmd = f"`traydesign codegen --controller {ctrl} --out DIR`"
            try:
                t = lookup(build, ("timings", "measured", "codegen", "ns_per_call_c"))
            except (KeyError, TypeError):
                t = None
            if t is not None:
                facts.append(Fact("step_ns", t, "build", ("timings", "measured", "codegen", "ns_per_call_c")))
            ok = cg.get("verified")
            deploy.append(f"Generate it as C: {cmd} ("
                          + ("verified against the Python step" if ok else "NOT verified against the Python step")
                          + ("; one step takes " + fmt_time(1e-9 * t, "µs") + " on the machine that built this report,"
                             " see the timings" if t is not None else "; step time not measured (quick build)")
                          + ").")
    else:
        deploy.append("The controller scoreboard is not part of this report, so no controller is recommended.")
    counts = verdict_counts(claims)
    verdict = []
    p = counts.get("paper")
    if p:
        parts = [f"{k}: {v['hold']} of {v['claims']}" for k, v in sorted(counts.items()) if k != "paper"]
        facts.append(Fact("claims_hold", p["hold"], "build", ("claims",)))
        facts.append(Fact("claims_total", p["claims"], "build", ("claims",)))
        verdict.append(f"**The paper: {p['hold']} of {p['claims']} checked claims hold** ({'; '.join(parts)}), "
                       f"{p['not_hold']} do not, {p['claims'] - p['hold'] - p['not_hold']} cannot be checked on "
                       "the grids used. Each claim that does not hold is explained under the claims table.")
    else:
        verdict.append("No study with the paper's claims is part of this report.")
    return Summary(deploy, verdict, facts)
