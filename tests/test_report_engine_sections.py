"""The report's sections of the MuJoCo studies (cross-check, object error, liquid) at the size of a
full build: readable labels with units, values outside the slosh model flagged, tables that fit
the column, no headings of their own, no internal identifiers, each linking its data file.

The summaries here have the shape the studies write (the quick build's grids are too small to show
a 98° slosh angle, an object leaving the tray or eleven vibration levels)."""

from __future__ import annotations

import re
import types

import numpy as np
import pytest

from traydesign.report import render
from traydesign.report import sections_mujoco as SM
from traydesign.report.document import Doc

from test_report import INTERNAL_WORDS, _visible_text

SIGMAS = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0]


def _point(var: str, a: float, s_min: float, regime: str, slip: float, left: bool = False) -> dict:
    return {"case": f"{var} a={a:g} h=0.1 l=0.3", "variant": var, "accel": a, "height": 0.1, "length": 0.3,
            "s_min": s_min, "regime": regime, "slip_max_m": slip, "slip_coulomb_m": 0.8 * slip,
            "creep_bound_m": 1.57e-5, "yaw_max_rad": 0.0, "t_moved": None, "left_tray": left,
            "swing_deg_max_traydesign": 49.2, "swing_deg_max_mujoco": 49.21, "swing_err_deg": 1.01}


def crosscheck() -> dict:
    pts = [_point("static", 3.0, -0.2524, "slides", 21.9, left=True),
           _point("hanging", 1.0, 0.0794, "holds", 2.79e-7),
           _point("hanging_lqr", 3.0, -0.0094, "slides", 2.42e-4),
           _point("hanging_lqr", 1.0, 0.0002, "marginal", 3.27e-5)]
    conv = {"timestep_s": 2.5e-4, "half_timestep_s": 1.25e-4, "rel": 0.2, "abs_m": 5e-5,
            "points": [{"case": p["case"], "slip_m": p["slip_max_m"], "slip_half_step_m": 0.9 * p["slip_max_m"],
                        "diff_m": 0.1 * p["slip_max_m"], "yaw_max_rad": 0.0, "yaw_half_step_rad": 0.0,
                        "tolerance_used": 0.5, "converged": True} for p in pts[2:]],
            "worst_tolerance_used": 0.5, "converged": True}
    claims = [{"claim": "MuJoCo keeps the object within the soft contact's elastic creep bound mu g tau^2 wherever "
                        "s_min is clearly positive (measured: largest slip at those points, m)",
               "paper": "stays put", "measured": 2.79e-7, "holds": True},
              {"claim": "both engines swing the same rigid pendulum before any slip (measured: largest swing-angle "
                        "difference over the largest swing angle; holds: < 5 %)", "paper": "close",
               "measured": 0.0239, "holds": True}]
    return {"points": pts, "n_points": len(pts), "n_holds": 1, "n_marginal": 1, "creep_exceeded": [pts[3]["case"]],
            "creep_max_m": 2.79e-7, "convergence": conv, "swing_err_deg_max": 1.01, "swing_err_rel_max": 0.0239,
            "creep_tolerance_m": 1e-3, "margin_band": 0.01, "claims": claims}


def hardware_slip() -> dict:
    rng = np.random.default_rng(0)
    res = {p: {o: {t: {"slip_max_m": sorted(10.0 ** rng.uniform(-8.5, -1.2, len(SIGMAS))),
                       "left_tray": [False] * (len(SIGMAS) - 1) + [t == "hanging" and o == "bottle"],
                       "swing_deg_max": [0.0] * len(SIGMAS), "ideal_slip_m": 3.9e-8}
                   for t in ("static", "hanging")} for o in ("cup", "bottle")} for p in ("slow", "fast")}
    return {"sigmas": SIGMAS, "results": res, "sigma_match": None,
            "sigma_match_by_combo": {"slow_cup": 4.0, "slow_bottle": 3.0, "fast_cup": 4.0, "fast_bottle": None},
            "static_min_m": 0.02, "hanging_max_m": 0.003, "base_model": {"tau_s": 0.02, "band_hz": [5.0, 30.0],
                                                                         "seed": 0},
            "claims": [{"claim": "hanging tray stays <= 3 mm (measured: largest hanging error, m)",
                        "paper": "<= 0.003", "measured": 2.53, "holds": False}]}


def _cell(angle: float, height: float, spilled: float) -> dict:
    return {"spilled_ml": spilled, "peak_height_m": height, "freeboard_m": 0.0402, "theta_max_deg": angle}


def liquid() -> tuple[dict, dict]:
    sweep = {"1.0": {"static": _cell(11.5, 0.00817, 0.0), "hanging": _cell(1.28, 0.000891, 0.0)},
             "5.0": {"static": _cell(53.5, 0.054, 2.08), "hanging": _cell(9.7, 0.00684, 0.0)}}
    vib = {"4.0": {"static": _cell(97.97, 11.4475, 200.0), "hanging": _cell(6.76, 0.00505, 0.0)}}
    t = np.linspace(0.0, 6.0, 61)
    series = {f"fast_{tray}_{k}": v for tray in ("static", "hanging")
              for k, v in (("t", t), ("height", 0.005 * np.sin(t)), ("freeboard", np.full_like(t, 0.0402)))}
    return ({"profiles": {"fast": sweep["1.0"]}, "sweep": sweep, "vibration": vib, "fill_ml": 200.0,
             "claims": [{"claim": "x (measured: accelerations where ..., m/s^2)", "paper": "all",
                         "measured": "['5.0'] / ['5.0']", "holds": True}]}, series)


#: the section function of each study on the second engine
SECTION = {"mujoco-crosscheck": SM.sec_crosscheck, "hardware-slip": SM.sec_hardware_slip,
           "liquid-handling": SM.sec_liquid}


@pytest.fixture(scope="module")
def sections():
    """name -> (blocks, visible text, warnings) of each section, drawn once."""
    liq, liq_series = liquid()
    out = {}
    for name, summary, series in (("mujoco-crosscheck", crosscheck(), {}), ("hardware-slip", hardware_slip(), {}),
                                  ("liquid-handling", liq, liq_series)):
        doc = Doc()
        SECTION[name](doc, types.SimpleNamespace(summary=summary, series=series, name=name))
        out[name] = (doc.blocks, _visible_text(render.to_html("t", doc.blocks)), doc.warnings)
    return out


def test_no_headings_internal_words_or_raw_numbers(sections):
    for name, (blocks, text, warnings) in sections.items():
        assert not [b for b in blocks if isinstance(b, render.Heading)], name
        assert warnings == [], name
        hits = [(w, m.group(0)) for w, pat in INTERNAL_WORDS for m in re.finditer(pat, text)]
        assert hits == [], name
        assert not re.search(r"\d\.?\d*e[+-]?\d", text), (name, re.search(r"\d\.?\d*e[+-]?\d", text))
        assert not re.search(r"<=|>=|\bsigma\b|\bmu\b|\btau\b", text), name
        assert f"data/{name}.json" in text, name


def test_tables_fit_the_column(sections):
    for name, (blocks, _, _) in sections.items():
        for t in (b for b in blocks if isinstance(b, render.Table)):
            assert render.split_wide(t) == [t], (name, t.header)
            width = sum(render._col_px(h, c) for h, c in zip(t.header, zip(*t.rows)))
            assert width <= render.COLUMN_PX, (name, t.header, width)


def test_cross_check_labels_units_and_convergence(sections):
    blocks, text, _ = sections["mujoco-crosscheck"]
    assert "hanging tray + LQR, a = 3 m/s², h = 0.10 m, l = 0.30 m" in text
    assert "it exceeds that at hanging tray + LQR, a = 1 m/s², h = 0.10 m, l = 0.30 m" in text
    tables = [b for b in blocks if isinstance(b, render.Table)]
    main = next(t for t in tables if t.header[0] == "grid point")
    assert main.header[1:5] == ["s_min (N)", "margin regime", "MuJoCo slip (mm)", "Coulomb slip (mm)"]
    assert [r[2] for r in main.rows] == ["slides", "holds", "slides", "marginal"]
    assert main.rows[0][3] == "left the tray" and main.rows[2][3] == "0.242"  # 2.42e-4 m in mm
    assert main.rows[3][3] == "0.0327"
    conv = next(t for t in tables if t.header[0] == "sliding point")
    assert conv.header[1:3] == ["slip at the 0.25 ms step (mm)", "slip at 0.125 ms (mm)"]
    assert len(conv.rows) == 2 and conv.rows[0][1:3] == ["0.242", "0.218"]
    checks = next(t for t in tables if t.header[0] == "check")
    assert "μ g τ²" in checks.rows[0][0] and checks.rows[0][2] == "0.000279 mm"
    assert checks.rows[1][2] == "2.39 %"  # a ratio held against a percentage
    assert "agree" not in text.lower() and "Fig. 5" in text


def test_object_error_refers_to_the_papers_figure_and_has_no_claims_table(sections):
    blocks, text, _ = sections["hardware-slip"]
    assert "As the paper's Fig. 8 (maximum object error across" in text
    tables = [b for b in blocks if isinstance(b, render.Table)]
    assert len(tables) == 1 and tables[0].header[0] == "lagging base's vibration σ (m/s²)"
    assert [r[0] for r in tables[0].rows] == ["ideal base"] + [SM.fmt(x, 3) for x in SIGMAS]
    assert all(h.endswith("(mm)") for h in tables[0].header[1:])
    assert tables[0].rows[-1].count("left the tray") == 2  # slow and fast bottle on the hanging tray
    assert "slow profile, bottle: 3 m/s²" in text and "fast profile, bottle: none" in text


def test_liquid_flags_runs_outside_the_slosh_model(sections):
    blocks, text, _ = sections["liquid-handling"]
    assert "As the paper's Fig. 10 (liquid handling" in text
    tables = [b for b in blocks if isinstance(b, render.Table)]
    assert len(tables) == 1
    rows = {(r[0], r[1], r[2]): r for r in tables[0].rows}
    flagged = rows[("a = 1 m/s² (fast)", "lagging, vibrating, σ = 4 m/s²", "static tray")]
    assert flagged[3] == "98" and flagged[4:] == [SM.OUTSIDE_MODEL, SM.OUTSIDE_MODEL]
    assert rows[("a = 5 m/s²", "ideal", "static tray")][4] == SM.OUTSIDE_MODEL  # 53.5° > 30°
    assert rows[("a = 1 m/s² (fast)", "ideal", "static tray")][4:] == ["8.17", "0"]
    assert "11448" not in text.replace(",", "") and "1.14×10⁴" not in text
    assert "2 runs whose slosh angle exceeds 30 °" in text
