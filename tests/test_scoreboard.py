"""The controllers scoreboard study: output contract, rule, bounds, hardware measurement."""

import numpy as np
import pytest

from traydesign.studies import controllers as study
from traydesign.controllers.base import Observation
from traydesign.controllers.candidates import CANDIDATES, ControllerModel, Task, build
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign.controllers.measurement import Estimator, Measured, choose_estimator
from traydesign.params import preset

METRICS = {"task_time", "ratio_to_bound", "peak_swing_deg", "s_min", "peak_accel", "final_pivot_error",
           "compute_us"}


@pytest.fixture(scope="module")
def quick():
    return study.run(study.config(quick=True), jobs=2, progress=False).summary


def test_summary_contract(quick):
    assert {"bounds", "candidates", "scenarios", "results", "winner", "rule"} <= set(quick)
    assert set(quick) - {"bounds", "candidates", "scenarios", "results", "winner", "rule"} == {"estimator"}
    est = quick["estimator"]
    assert est["rule"] and est["chosen"]["velocity_error"] <= est["families"]["current"]["velocity_error"]
    assert quick["winner"] in quick["candidates"] and quick["rule"]
    assert any(s.startswith("nominal") for s in quick["scenarios"])
    assert set(quick["bounds"]) == set(quick["scenarios"])
    for c in quick["candidates"]:
        for s in quick["scenarios"]:
            assert METRICS <= set(quick["results"][c][s])


def test_nothing_beats_the_bound_and_nominal_runs_are_clean(quick):
    for c in quick["candidates"]:
        for s in quick["scenarios"]:
            m = quick["results"][c][s]
            assert m["peak_accel"] <= 1.0 + 1e-9
            if m["task_time"] is not None:  # 0.1 s: the settle band (1 cm, 1 cm/s) of the metric
                assert m["task_time"] >= quick["bounds"][s] - 0.1
                assert m["ratio_to_bound"] == pytest.approx(m["task_time"] / quick["bounds"][s])
        nom = quick["results"][c]["nominal-1m"]
        assert nom["s_min"] > 0 and nom["final_pivot_error"] < 0.01 and nom["task_time"] is not None


def test_same_numbers_on_one_core(quick):
    one = study.run(study.config(quick=True), jobs=1, progress=False).summary
    strip = lambda r: {c: {s: {k: v for k, v in m.items() if k != "compute_us"} for s, m in d.items()}
                       for c, d in r.items()}
    assert strip(one["results"]) == strip(quick["results"]) and one["bounds"] == quick["bounds"]


def test_settle_time_definition():
    t = np.arange(0, 5, 0.01)
    speed = np.where(t < 2.0, 0.05, 0.001)
    err = np.where(t < 3.0, 0.02, 0.001)
    assert study.settle_time(t, speed, err) == pytest.approx(3.0)
    assert study.settle_time(t, speed, np.where(t < 4.5, 0.02, 0.0)) is None  # not held 1 s


def _m(ratio, s_min=0.1, err=0.001):
    return {"task_time": None if ratio is None else ratio, "ratio_to_bound": ratio, "s_min": s_min,
            "final_pivot_error": err}


def test_winner_rule():
    sc = ["nominal-1m", "hard-1m", "slippery-1m"]
    res = {"a": {"nominal-1m": _m(1.1), "hard-1m": _m(2.0), "slippery-1m": _m(1.5, s_min=-0.1)},
           "b": {"nominal-1m": _m(1.0), "hard-1m": _m(None), "slippery-1m": _m(1.2, s_min=-0.2)},
           "c": {"nominal-1m": _m(1.2), "hard-1m": _m(1.9), "slippery-1m": _m(1.3, s_min=-0.3)}}
    # slippery: nobody keeps s_min >= 0, so it is not held against anyone; b fails hard-1m
    assert study.infeasible_scenarios(res, sc) == ["slippery-1m"]
    assert study.pick_winner(res, sc) == "c"
    res["c"]["nominal-1m"] = _m(1.2, err=0.02)
    assert study.pick_winner(res, sc) == "a"


def test_every_candidate_builds_and_arrives_at_rest():
    task = Task(1.0)
    model = ControllerModel(preset("paper"))
    for name in CANDIDATES:
        ctrl, info = build(name, task, model)
        assert info["t_arrival"] > 2.0 and abs(info["period"] - 1.0965) < 1e-3
    with pytest.raises(ValueError, match="candidate"):
        build("pid", task, model)


def test_measurement_noise_is_seeded_and_sized():
    class Echo:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return np.asarray(obs.r_tray_world)

    z = np.zeros(3)
    m = Measured(Echo(), noise_std=1e-3, seed=3)
    a = np.array([m(0.04 * k, Observation(0.04 * k, z, z, z, z)) for k in range(2000)])
    m.reset()
    b = np.array([m(0.04 * k, Observation(0.04 * k, z, z, z, z)) for k in range(5)])
    np.testing.assert_array_equal(a[:5], b)
    assert np.std(a) == pytest.approx(1e-3, rel=0.05)
    m.reset()
    m.measure(Observation(0.0, z, z, z, z))
    v = m.measure(Observation(0.04, z, z, np.array([0.05, 0, 0]), z)).v_tray_world
    # 5 cm in one period: finite difference 1.25 m/s, weighted by the smoothing 0.3 (+ noise)
    assert v[0] == pytest.approx(0.3 * 0.05 / 0.04, abs=0.3 * 4 * np.sqrt(2) * 1e-3 / 0.04)


# --------------------------------------------------------------------------- estimators
P = 0.04


def test_ema_noise_matches_its_closed_form():
    """Lyapunov noise of the EMA of finite differences vs the closed form alpha sqrt(2 / (2 - alpha)) sigma / h
    (impulse response alpha, -alpha^2 (1 - alpha)^(k-1))."""
    for alpha in (1.0, 0.6, 0.3, 0.1):
        _, sv = Estimator("ema", alpha).noise_std(1e-3, P)
        assert sv == pytest.approx(alpha * math.sqrt(2 / (2 - alpha)) * 1e-3 / P, rel=1e-9)


@pytest.mark.parametrize("est", [Estimator("ema2", 0.35), Estimator("holt", 0.4, 0.35, "smoothed")])
def test_estimator_noise_and_response_match_the_time_domain(est):
    """The wrapper run on noise alone and on a clean sinusoid vs the analysis of its linear form."""

    class Echo:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return np.concatenate([obs.r_tray_world, obs.v_tray_world])

    z = np.zeros(3)
    m = Measured(Echo(), noise_std=1e-3, seed=1, estimator=est)
    out = np.array([m(P * k, Observation(P * k, z, z, z, z)) for k in range(20000)])[200:]
    sp, sv = est.noise_std(1e-3, P)
    assert np.std(out[:, 3]) == pytest.approx(sv, rel=0.05) and np.std(out[:, 0]) == pytest.approx(sp, rel=0.05)
    w = 2 * math.pi / 1.0965
    m = Measured(Echo(), noise_std=0.0, estimator=est)
    t = P * np.arange(3000)
    out = np.array([m(tk, Observation(tk, z, z, np.array([math.sin(w * tk) / w, 0, 0]), z)) for tk in t])
    keep = t > 20
    basis = np.column_stack([np.cos(w * t[keep]), np.sin(w * t[keep])])
    c = np.linalg.lstsq(basis, out[keep, 3], rcond=None)[0]
    gp, gv = est.response(w, P)
    assert complex(c[0], -c[1]) == pytest.approx(gv, abs=1e-6)  # v_hat = Re(G e^{jwt}), v = cos(wt)


@settings(max_examples=30, deadline=None)
@given(slope=st.floats(-2, 2), alpha=st.floats(0.05, 1.0), beta=st.floats(0.05, 1.0))
def test_holt_tracks_a_ramp_without_lag(slope, alpha, beta):
    est = Estimator("holt", alpha, beta, "smoothed")
    s = est.initial(np.zeros(1))
    for k in range(1, 600):
        s, p_hat, v_hat = est.update(s, np.array([slope * P * k]), P)
    assert v_hat[0] == pytest.approx(slope, abs=1e-6) and p_hat[0] == pytest.approx(slope * P * 599, abs=1e-6)


def test_smoothing_positions_first_gives_the_same_ema_velocity():
    rng = np.random.default_rng(4)
    p = np.cumsum(rng.normal(0, 0.01, 300))
    est = Estimator("ema", 0.3)
    s, v = est.initial(p[:1]), []
    for pk in p[1:]:
        s, _, vk = est.update(s, np.array([pk]), P)
        v.append(vk[0])
    ps = [p[0]]  # EMA of the positions (started at the first), then the finite difference
    for pk in p[1:]:
        ps.append(ps[-1] + 0.3 * (pk - ps[-1]))
    np.testing.assert_allclose(v, np.diff(ps) / P, atol=1e-12)


def test_estimator_choice_beats_the_previous_smoothing():
    w = 2 * math.pi / 1.0965
    best, table = choose_estimator(1e-3, P, w, 0.01)
    err = best.tracking_error(1e-3, P, w, 0.01)[1]
    assert err <= min(v["velocity_error"] for v in table.values()) + 1e-15
    assert err < 0.8 * table["current"]["velocity_error"]
    with pytest.raises(ValueError, match="sigma"):
        choose_estimator(-1.0, P, w, 0.01)
    with pytest.raises(ValueError, match="beta"):
        Estimator("holt", 0.4)
    with pytest.raises(ValueError, match="kind"):
        Estimator("kalman", 0.4)


def test_offset_scenario_starts_at_rest_and_the_stabilizers_take_that_rest():
    """The 5 cm offset scenario starts at the true tray's hanging equilibrium: with the pivot
    held still the tray stays at rest and the object does not slide.  The candidates' model
    carries the tray centre's measured rest offset; an LQR stabilizer with it commands nothing
    there, without it it pushes against the tilt it reads as a swing."""
    from traydesign.controllers import make_stabilizer
    from traydesign.controllers.base import Hold
    from traydesign.controllers.measurement import RestOffset
    from traydesign.sim import simulate

    cfg = study.config()
    sc = study._scenario(cfg, "offset-5cm", 1.0)
    assert sc["rotvec"] is not None and math.degrees(np.linalg.norm(sc["rotvec"])) == pytest.approx(5.19, abs=0.01)
    res = simulate(sc["system"], Hold(), duration=2.0, dt=0.01, initial_rotvec=sc["rotvec"])
    assert res.s_min > 0 and np.max(res.relative_tray_speed()) < 1e-3
    rest = np.array(sc["model"].tray_rest_xy)
    assert rest[0] == pytest.approx(-0.0272, abs=1e-4) and rest[1] == 0.0
    assert study._scenario(cfg, "nominal", 1.0)["model"].tray_rest_xy == (0.0, 0.0)
    # at the rest: the pivot at the target, the tray centre beside it, nothing moving
    obs = Observation(0.0, res.r[0], np.zeros(3), res.r_tray[0], np.zeros(3))
    lqr = make_stabilizer("lqr", sc["system"], a_max=1.0, target_world=res.r[0])
    assert np.linalg.norm(lqr(0.0, obs)) > 0.05
    lqr.reset()
    assert np.linalg.norm(RestOffset(lqr, rest)(0.0, obs)) < 1e-9
    with pytest.raises(ValueError, match="offset_xy"):
        RestOffset(lqr, (0.1,))


def test_opt_in_candidates_join_the_field_only_when_asked():
    """The default field has no opt-in candidate; asking adds exactly the named ones (also to the
    quick field) and an unknown name is a one-line error before anything runs."""
    from clirun import assert_one_line_error, run_cli

    assert not set(study.OPT_IN) & set(study.config()["candidates"])
    assert "fastest+mpc" in study.OPT_IN and "mpc-nl" in study.OPT_IN
    full = study.config(opt_in=("fastest+mpc",))["candidates"]
    assert full == study.config()["candidates"] + ["fastest+mpc"]
    assert study.config(True, opt_in=["mpc-nl"])["candidates"] == study.config(True)["candidates"] + ["mpc-nl"]
    with pytest.raises(ValueError, match="opt_in: 'lqr' is not an opt-in candidate"):
        study.config(opt_in=("lqr",))
    with pytest.raises(ValueError, match="opt_in: expected a list"):
        study.config(opt_in="mpc-nl")
    assert_one_line_error(run_cli(["study", "controllers", "--opt-in", "mpc,bogus", "--quick"]), "opt_in", "bogus")
    assert_one_line_error(run_cli(["study", "robustness", "--opt-in", "mpc-nl"]), "--opt-in", "robustness")
