"""The studies and commands on the second engine, on tiny configurations."""

import contextlib
import io
import json

import numpy as np
import pytest

from traydesign.studies import hardware_slip, liquid_handling, mujoco_crosscheck
from traydesign.cli import main
from traydesign.controllers.base import Observation, VelocityCommandLoop
from traydesign.controllers.vibration import RealBase, vibration


def tiny_crosscheck():
    cfg = mujoco_crosscheck.config(quick=True)
    cfg["grid"] = {"accel": [1.0], "height": [], "length": []}
    cfg["variants"] = ["static", "hanging"]
    cfg["pv"].update(duration=7.0, static_duration=7.0)
    return cfg


def run_cli(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(argv)
    return rc, buf.getvalue()


def test_validate_mujoco_json(monkeypatch):
    cfg = tiny_crosscheck()
    monkeypatch.setattr(mujoco_crosscheck, "config", lambda quick=False: cfg)
    rc, text = run_cli(["validate", "mujoco", "--json", "--jobs", "1", "--no-progress"])
    assert rc == 0
    out = json.loads(text)
    pts = {p["variant"]: p for p in out["points"]}
    assert set(pts) == {"static", "hanging"}
    for p in out["points"]:
        assert {"case", "s_min", "regime", "slip_max_m", "slip_coulomb_m", "creep_bound_m"} <= set(p)
        assert "agree" not in p
    # a = 1 > mu g on the static tray: negative margin; the box slides tens of mm in MuJoCo, and the Coulomb
    # block driven by the rigid model's forces (exact for a static tray) slides as far within 25 %
    st = pts["static"]
    assert st["s_min"] < 0 and st["regime"] == "slides" and st["slip_max_m"] > 0.01
    assert st["slip_max_m"] == pytest.approx(st["slip_coulomb_m"], rel=0.25)
    # the hanging tray keeps it: positive margin, MuJoCo creep within the contact's elastic bound, no Coulomb slip
    hg = pts["hanging"]
    assert hg["s_min"] > 0 and hg["regime"] == "holds" and hg["slip_coulomb_m"] == 0.0
    assert hg["slip_max_m"] < hg["creep_bound_m"] < 1e-4
    assert hg["swing_deg_max_mujoco"] == pytest.approx(hg["swing_deg_max_traydesign"], abs=0.05)
    # the sliding point ran again at half the step: converged
    conv = out["convergence"]
    assert [r["case"] for r in conv["points"]] == [st["case"]]
    assert conv["half_timestep_s"] == conv["timestep_s"] / 2 and conv["converged"] is True
    assert conv["points"][0]["slip_m"] == st["slip_max_m"]
    assert [c["holds"] for c in out["claims"]] == [True, True, True]


def test_validate_mujoco_fails_when_the_slip_is_not_converged(monkeypatch, capsys):
    # the same tiny run with a tolerance no two step sizes meet: the check must fail the validation
    cfg = tiny_crosscheck()
    cfg["variants"] = ["static"]
    cfg["convergence"] = {"rel": 0.0, "abs_m": 0.0}
    monkeypatch.setattr(mujoco_crosscheck, "config", lambda quick=False: cfg)
    rc, text = run_cli(["validate", "mujoco", "--jobs", "1", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and "NOT CONVERGED" in text
    assert len(err) == 1 and "not converged" in err[0] and "static a=1" in err[0]


def test_coulomb_block_slides_as_the_closed_form():
    # a block of 0.2 kg held by friction 0.1 N pushed with 0.3 N for 0.5 s (then released): it slides with
    # (0.3 - 0.1) / 0.2 = 1 m/s^2 to 0.5 m/s, then friction stops it within v^2 / (2 * 0.5 m/s^2)
    m, f_push, f_fric, T, dt = 0.2, 0.3, 0.1, 0.5, 1e-3
    t = np.arange(0.0, 2.0, dt)
    f = np.zeros((len(t), 2, 3))
    f[:, :, 2] = m * 9.81 / 2  # two contacts share the weight
    f[t < T, 0, 0] = f_push  # along +x on one contact: the block slides toward -x
    mu = f_fric / (m * 9.81)
    x = mujoco_crosscheck.coulomb_slip(t, f, mu, m)
    a, v = (f_push - f_fric) / m, (f_push - f_fric) / m * T
    assert x == pytest.approx(a * T**2 / 2 + v**2 / (2 * f_fric / m), rel=5e-3)
    f[:, 0, 0] = 0.9 * f_fric  # below the friction limit: it never moves
    assert mujoco_crosscheck.coulomb_slip(t, f, mu, m) == 0.0


def test_margin_regimes():
    r = mujoco_crosscheck.regime
    assert r(0.05, 0.1) == "holds" and r(-0.05, 0.1) == "slides"
    assert r(1e-4, 0.1) == "marginal" and r(-1e-4, 0.1) == "marginal"  # inside the band


def test_hardware_slip_tiny():
    cfg = hardware_slip.config(quick=True)
    cfg.update(sigmas=[0.0], duration=5.0)
    out = hardware_slip.run(cfg, jobs=1, progress=False).summary
    cell = out["results"]["fast"]["cup"]
    assert out["sigmas"] == [0.0] and len(cell["static"]["slip_max_m"]) == 1
    # 1 m/s^2 < mu g on both trays (Table I): neither slides on the ideal or the lagging base
    for tray in ("static", "hanging"):
        assert cell[tray]["ideal_slip_m"] < 1e-4 and cell[tray]["slip_max_m"][0] < 1e-4
    assert out["sigma_match"] is None  # so nothing reproduces "static > 20 mm"
    assert [c["holds"] for c in out["claims"]][:2] == [False, True]


def test_sigma_match_is_the_smallest_reproducing_sigma():
    cell = lambda s, h: {"static": {"slip_max_m": s}, "hanging": {"slip_max_m": h}}  # noqa: E731
    res = {"fast": {"cup": cell([0.0, 0.03, 0.05], [0.0, 0.004, 0.002]),
                    "bottle": cell([0.0, 0.021, 0.03], [0.0, 0.001, 0.003])}}
    combos = [("fast", "cup"), ("fast", "bottle")]
    assert hardware_slip._match(res, [0.0, 1.0, 2.0], combos) == 2.0
    assert hardware_slip._match(res, [0.0, 1.0, 2.0], [("fast", "bottle")]) == 1.0


def test_vibration_rms_and_base_lag():
    n = vibration(1.5, 4.0, 0.005, seed=3)
    np.testing.assert_allclose(np.sqrt(np.mean(n**2, axis=0)), 1.5, rtol=1e-12)
    assert np.all(np.abs(n.mean(axis=0)) < 0.1)
    assert not np.allclose(n[:, 0], n[:, 1])

    class Step:  # a 1 m/s^2 push for one period: the loop commands 0.04 m/s
        def reset(self):
            pass

        def __call__(self, t, obs):
            return np.array([1.0, 0.0, 0.0]) if t < 0.04 - 1e-9 else np.zeros(3)

    dt, tau = 0.001, 0.02
    base = RealBase(VelocityCommandLoop(Step(), 0.04), dt=dt, duration=1.0, sigma=0.0, tau=tau)
    base.reset()
    v = 0.0
    for k in range(200):
        v += base(k * dt, Observation(k * dt, np.zeros(3), np.array([v, 0, 0]), np.zeros(3), np.zeros(3)))[0] * dt
    # first-order lag toward the 0.04 m/s step: 1 - e^-10 of it after 0.2 s
    assert v == pytest.approx(0.04 * (1 - np.exp(-0.2 / tau)), rel=1e-9)
    # with vibration, a base at rest at its command (no push at t = 0.5 s) gets exactly that step's noise
    loud = RealBase(VelocityCommandLoop(Step(), 0.04), dt=dt, duration=1.0, sigma=1.5, tau=tau, seed=3)
    loud.reset()
    rest = Observation(0.5, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(loud(0.5, rest), vibration(1.5, 1.0, dt, seed=3)[500], rtol=0, atol=1e-12)


def test_liquid_handling_tiny():
    cfg = liquid_handling.config(quick=True)
    cfg.update(accels=[1.0], duration=6.0)
    out = liquid_handling.run(cfg, jobs=1, progress=False)
    fast = out.summary["profiles"]["fast"]
    for tray in ("static", "hanging"):
        assert {"spilled_ml", "peak_height_m", "freeboard_m"} <= set(fast[tray])
    # the static cup's surface tilts by about a/g (quasi-static) and overshoots; the hanging one barely moves
    R = 0.04
    assert R * 1.0 / 9.81 < fast["static"]["peak_height_m"] < 3 * R * 1.0 / 9.81
    assert fast["hanging"]["peak_height_m"] < 0.25 * fast["static"]["peak_height_m"]
    assert len(out.summary["claims"]) == 3


def test_simulate_engine_mujoco_json():
    rc, text = run_cli(["simulate", "--engine", "mujoco", "--tray", "static", "--duration", "2", "--json"])
    out = json.loads(text)
    assert rc == 0 and out["engine"] == "mujoco"
    assert out["object_slip_max_m"] > 0.005 and out["swing_deg_max"] == 0.0  # a = 1 > mu g = 0.981
    rc, text = run_cli(["simulate", "--engine", "traydesign", "--duration", "2", "--json"])
    assert rc == 0 and json.loads(text)["swing_deg_max"] > 5
    assert run_cli(["simulate", "--engine", "mujoco", "--point-mass"])[0] == 2
    assert run_cli(["simulate", "--engine", "mujoco", "--solver", "cvxpy"])[0] == 2
    assert run_cli(["simulate", "--engine", "mujoco", "--dt", "0.0011"])[0] == 2  # not a multiple of the step
    assert run_cli(["validate", "mujoco", "--jobs", "0"])[0] == 2
