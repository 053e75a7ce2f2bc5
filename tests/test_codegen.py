"""Code generation of the controller step: the compiled C equals the Python (CasADi) step, in
isolation and in the closed loop; invalid inputs hold; no heap allocation; the emitted folder
builds and its example replays the recorded log."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from traydesign import params
from traydesign.cli import main
from traydesign.codegen import StepOptions, build_step, emit, verify
from traydesign.codegen.binding import CompiledStep, PythonStep
from traydesign.codegen.step import (STATE_FIELDS, STATUS_BAD_DT, STATUS_BAD_MEASUREMENT, STATUS_BAD_STATE, STATUS_STARTUP,
                                     default_options,
                                     LawSpec, reduced_state_function)
from traydesign.controllers.base import Hold, Observation, Schedule, Trapezoid
from traydesign.controllers.lqr import LQRController, design_lqr
from traydesign.engine import run
from traydesign.sim import Plant

HAVE_GCC = shutil.which("gcc") is not None and shutil.which("make") is not None
needs_gcc = pytest.mark.skipif(not HAVE_GCC, reason="gcc/make not installed")

SYSTEM = params.preset("paper")
OPTIONS = StepOptions()  # the CLI defaults: 25 Hz, a_max 1, v_max 1, tau 0.02 s, measured pivot velocity


@pytest.fixture(scope="module")
def spec():
    return build_step("lqr", SYSTEM, OPTIONS)


@pytest.fixture(scope="module")
def py_step(spec):
    return PythonStep(spec)


@pytest.fixture(scope="module")
def folder(codegen_cli):
    """The folder written by ``traydesign codegen --json`` (the real command), and its JSON."""
    if not HAVE_GCC:
        pytest.skip("gcc/make not installed")
    return codegen_cli("lqr", 500)


@pytest.fixture(scope="module")
def compiled(folder):
    out, res = folder
    return CompiledStep(res["library"])


# --- the emitted folder -----------------------------------------------------------------------
@needs_gcc
def test_cli_json_and_files(folder):
    out, res = folder
    for key in ("controller", "out", "files", "library", "verified_max_abs_err", "ns_per_call_c",
                "ns_per_call_python_binding"):
        assert key in res
    assert res["controller"] == "lqr" and res["verified"] is True
    assert res["verified_max_abs_err"] <= 1e-12
    assert res["ns_per_call_c"] is None  # --no-bench
    for name in res["files"]:
        assert (out / name).is_file(), name
    assert Path(res["library"]).is_file() and (out / "libtraydesign_ctrl.a").is_file()
    # the log holds the recorded dropout (0.2 s = 5 steps): the hold was exercised
    assert res["log"]["status_counts"][str(STATUS_BAD_MEASUREMENT)] == 5


@needs_gcc
def test_manifest_matches_sources(folder, spec):
    out, _ = folder
    man = json.loads((out / "controller.json").read_text())
    import hashlib

    for name in ("traydesign_gen.c", "traydesign_gen.h", "traydesign_ctrl.h", "traydesign_ctrl.c"):
        assert man["sha256"][name] == hashlib.sha256((out / name).read_bytes()).hexdigest()
    K = np.array(man["gains"]["K"])
    np.testing.assert_allclose(K, design_lqr(SYSTEM.length).K, rtol=0, atol=0)
    assert man["state"]["nx"] == spec.nx and man["dt_s"] == 0.04
    assert man["limits"]["a_max_mps2"] == 1.0 and man["limits"]["v_max_mps"] == 1.0
    assert man["package_version"] and man["heap_allocation"] == "none"
    header = (out / "traydesign_ctrl.h").read_text()
    for word in ("traydesign_ctrl_step", "traydesign_ctrl_init", "TRAYDESIGN_CTRL_NX 22", "NO LOCK",
                 "BAD_MEASUREMENT", "world frame", "m/s"):
        assert word in header, word


@needs_gcc
def test_generated_source_has_no_error_and_no_heap(folder):
    out, _ = folder
    gen = (out / "traydesign_gen.c").read_text()
    assert "#error" not in gen and "traydesign_gen_step(" in gen
    for name in ("traydesign_gen.c", "traydesign_ctrl.c"):
        text = (out / name).read_text()
        for fn in ("malloc(", "calloc(", "realloc(", "free("):
            assert fn not in text, (name, fn)


@needs_gcc
def test_work_sizes_and_int_width(compiled, spec):
    assert compiled.nx == spec.nx
    ws = compiled.work_sizes  # from the generated traydesign_gen_step_work
    sizes = emit.work_sizes(spec)  # the static arrays of traydesign_ctrl.c
    for k in ("sz_arg", "sz_res", "sz_iw", "sz_w"):
        assert ws[k] <= sizes[k]
    assert ws["sz_arg"] == 5 and ws["sz_res"] == 4


# --- compiled == Python -----------------------------------------------------------------------
@needs_gcc
def test_compiled_equals_python_on_10000_random_valid_inputs(compiled, spec):
    cases = verify.random_cases(spec, 10_000, seed=1)
    res = verify.compare(compiled, spec, cases)
    assert res["max_abs_err"] <= 1e-12, res
    assert res["status_mismatches"] == 0
    # every estimator phase was exercised: startup (status 1) and running (status 0)
    assert res["status_counts"].get(0, 0) > 1000 and res["status_counts"].get(STATUS_STARTUP, 0) > 1000


@needs_gcc
def test_raw_generated_entry_point_equals_api(compiled, spec):
    cases = verify.random_cases(spec, 500, seed=2)
    res = verify.compare(compiled, spec, cases, raw=True)
    assert res["max_abs_err"] <= 1e-12 and res["status_mismatches"] == 0


def test_law_is_the_lqr_controller_law():
    """The step's reduced state and law reproduce LQRController on random observations."""
    rng = np.random.default_rng(3)
    for integral in (True, False):
        spec = build_step("lqr" if integral else "lqr-noint", SYSTEM, OPTIONS)
        xfn = reduced_state_function()
        for _ in range(50):
            rp = rng.uniform(-2, 2, 3)
            rt = rp + 0.3 * np.array([*rng.normal(0, 0.2, 2), -1.0])
            vt, vp = rng.normal(0, 0.5, 3), rng.normal(0, 0.5, 3)
            target, gamma = rp[:2] + rng.normal(0, 0.1, 2), rng.uniform(-0.5, 0.5, 2)
            ctrl = LQRController(design_lqr(SYSTEM.length, integral=integral), a_max=1.0,
                                 target_world=[*target, 0.0])
            ctrl.gamma = gamma.copy() if integral else np.zeros(2)
            obs = Observation(1.0, rp, vp, rt, vt)
            x_ref = ctrl.state_vector(obs)  # first call: no integration step
            x = np.array(xfn(rt, rp, vt, vp, vp, ctrl.gamma, target)).ravel()
            np.testing.assert_allclose(x if integral else x[2:], x_ref, rtol=0, atol=1e-14)
            u = np.array(spec.law.function(x, ca.DM(0, 1))[0]).ravel()
            n = np.linalg.norm(u)
            u_sat = u * min(1.0, 1.0 / n)
            np.testing.assert_allclose([*u_sat, 0.0], ctrl(1.0, obs), rtol=0, atol=1e-12)


def test_calibrated_tray_rest_is_the_step_on_the_shifted_tray_position():
    """A step generated with the tray's rest offset equals the plain step fed the tray position
    minus that offset, call for call (outputs and states bit for bit), and refuses bad offsets."""
    from dataclasses import replace

    rest = (-0.027, 0.004)
    plain = PythonStep(build_step("lqr", SYSTEM, OPTIONS))
    tared = PythonStep(build_step("lqr", SYSTEM, replace(OPTIONS, tray_rest_xy=rest)))
    cases = verify.random_cases(plain.spec, 300, seed=21)
    shift = np.array([*rest, 0.0])
    a = plain.step_many(cases["r_tray"] - shift, cases["r_pivot"], cases["yaw"], cases["dt"], cases["state"])
    b = tared.step_many(cases["r_tray"], cases["r_pivot"], cases["yaw"], cases["dt"], cases["state"])
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    for bad in ((0.6, 0.0), (math.nan, 0.0), (0.1,)):
        with pytest.raises(ValueError, match="tray_rest_xy"):
            StepOptions(tray_rest_xy=bad)


# --- closed loop ------------------------------------------------------------------------------
@needs_gcc
def test_closed_loop_compiled_matches_python(compiled, spec):
    """Paper nominal scenario: trapezoid 6 s, wait 2 s, then the step at 25 Hz; 12 s."""
    plant = Plant(SYSTEM)
    res_py, c_py = verify.nominal_closed_loop(SYSTEM, PythonStep(spec), duration=12.0, plant=plant)
    res_c, c_c = verify.nominal_closed_loop(SYSTEM, compiled, duration=12.0, plant=plant)
    dev = max(np.max(np.abs(getattr(res_py, k) - getattr(res_c, k))) for k in ("r", "r_dot", "rotvec", "omega", "u"))
    assert dev < 1e-9
    assert [e["status"] for e in c_py.log] == [e["status"] for e in c_c.log]
    assert c_c.log[0]["status"] == STATUS_STARTUP and all(e["status"] == 0 for e in c_c.log[1:])
    assert len(c_c.log) == 100  # 4 s at 25 Hz
    # and it does attenuate the swing: relative tray speed at the end vs no stabilizer
    res_none = run(plant, Schedule([(0.0, Trapezoid(1.0, 2.0, 2.0)), (8.0, Hold())]), duration=12.0)
    assert res_c.relative_tray_speed()[-1] < 0.05 * res_none.relative_tray_speed()[-50:].max()
    v = np.array([e["v_world"] for e in c_c.log])
    assert np.all(np.linalg.norm(np.diff(v, axis=0), axis=1) <= 1.0 * 0.04 * (1 + 1e-9))


# --- invalid measurements ---------------------------------------------------------------------
def _running_state(ev, v_cmd=(0.5, 0.0)):
    """A state after two valid steps, with the command set to ``v_cmd``."""
    s = ev.init(None, v_cmd)
    rp, rt = np.zeros(3), np.array([0.01, 0.0, -0.3])
    for _ in range(2):
        _, _, s, st = ev.step(rt, rp, 0.0, 0.04, s)
    return s


def _evaluators(spec, request):
    evs = [PythonStep(spec)]
    if HAVE_GCC:
        evs.append(request.getfixturevalue("compiled"))
    return evs


NAN, INF = math.nan, math.inf
BAD_CASES = [  # (r_tray, r_pivot, yaw, dt, expected status bit, dt used for the decay)
    ([NAN, 0, -0.3], [0, 0, 0], 0.0, 0.04, STATUS_BAD_MEASUREMENT, 0.04),
    ([0.01, 0, -0.3], [0, INF, 0], 0.0, 0.04, STATUS_BAD_MEASUREMENT, 0.04),
    ([0.01, 0, -0.3], [0, 0, 0], NAN, 0.04, STATUS_BAD_MEASUREMENT, 0.04),
    ([0.0, 0, 0.0], [0, 0, 0], 0.0, 0.04, STATUS_BAD_MEASUREMENT, 0.04),  # tray at the pivot
    ([0.01, 0, -0.3], [0, 0, 0], 0.0, 0.0, STATUS_BAD_DT, 0.04),
    ([0.01, 0, -0.3], [0, 0, 0], 0.0, -0.04, STATUS_BAD_DT, 0.04),
    ([0.01, 0, -0.3], [0, 0, 0], 0.0, 1.5, STATUS_BAD_DT, 0.04),
    ([0.01, 0, -0.3], [0, 0, 0], 0.0, NAN, STATUS_BAD_DT, 0.04),
    ([0.02, 0, -0.3], [0, 0, 0], 0.0, 0.02, 0, None),  # control: a valid step is not a hold
]


@pytest.mark.parametrize("rt, rp, yaw, dt, bit, dt_decay", BAD_CASES)
def test_invalid_measurement_holds(spec, request, rt, rp, yaw, dt, bit, dt_decay):
    for ev in _evaluators(spec, request):
        s = _running_state(ev)
        v_in = spec.field(s, "v_cmd").copy()
        vw, vb, s2, status = ev.step(rt, rp, yaw, dt, s)
        assert np.all(np.isfinite(vw)) and np.all(np.isfinite(vb)) and np.all(np.isfinite(s2))
        if bit == 0:  # the estimator moved on
            assert status == 0 and not np.array_equal(spec.field(s2, "v_tray_hat"), spec.field(s, "v_tray_hat"))
            continue
        assert status & bit
        # zero-acceleration hold: the command decays toward zero at a_max over dt (or the period)
        np.testing.assert_allclose(vw[:2], v_in * (1 - 1.0 * dt_decay / np.linalg.norm(v_in)), atol=1e-15)
        assert vw[2] == 0.0
        # estimator and integral frozen
        for name in ("v_tray_hat", "v_pivot_hat", "gamma", "r_tray_prev", "r_pivot_prev", "target"):
            np.testing.assert_array_equal(spec.field(s2, name), spec.field(s, name))


def test_hold_decays_to_zero_then_recovers(spec):
    ev = PythonStep(spec)
    s = _running_state(ev, (0.1, 0.05))
    bad = np.array([NAN, NAN, NAN])
    speeds = []
    for _ in range(5):
        vw, _, s, st = ev.step(bad, np.zeros(3), 0.0, 0.04, s)
        speeds.append(np.linalg.norm(vw))
        assert st == STATUS_BAD_MEASUREMENT
    assert speeds[-1] == 0.0 and all(a >= b for a, b in zip(speeds, speeds[1:]))  # no overshoot past zero
    # measurement back within the gap limit: control resumes at once (no startup step)
    vw, _, s, st = ev.step([0.01, 0, -0.3], np.zeros(3), 0.0, 0.04, s)
    assert st == 0
    # a gap longer than DT_MAX restarts the estimator: one STARTUP step
    for _ in range(30):
        _, _, s, st = ev.step(bad, np.zeros(3), 0.0, 0.04, s)
    _, _, s, st = ev.step([0.01, 0, -0.3], np.zeros(3), 0.0, 0.04, s)
    assert st == STATUS_STARTUP


def test_corrupt_state_is_reinitialized(spec):
    ev = PythonStep(spec)
    s = _running_state(ev)
    s[spec.layout["v_tray_hat"][0]] = NAN
    vw, vb, s2, st = ev.step([0.01, 0, -0.3], np.zeros(3), 0.0, 0.04, s)
    assert st == STATUS_BAD_STATE | STATUS_STARTUP
    assert np.all(np.isfinite(s2)) and np.all(np.isfinite(vw))
    np.testing.assert_allclose(vw[:2], spec.field(s, "v_cmd"))  # the finite command is kept


def test_init_target_and_startup(spec):
    ev = PythonStep(spec)
    s = ev.init([1.0, 2.0], [0.3, -0.1])
    np.testing.assert_array_equal(spec.field(s, "target"), [1.0, 2.0])
    assert spec.field(s, "target_set")[0] == 1.0
    vw, vb, s, st = ev.step([1.0, 2.0, 0.7], [1.0, 2.0, 1.0], math.pi / 2, 0.04, s)
    assert st == STATUS_STARTUP
    np.testing.assert_array_equal(vw, [0.3, -0.1, 0.0])  # zero acceleration at startup
    # base frame: yaw = 90 deg, world +x is base -y (right), world -y is base -x
    np.testing.assert_allclose(vb, [-0.1, -0.3, 0.0], atol=1e-15)


# --- hypothesis: never non-finite, never above the limits ------------------------------------
_any = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                 st.floats(min_value=-2.0, max_value=2.0))


@needs_gcc
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rt=st.lists(_any, min_size=3, max_size=3), rp=st.lists(_any, min_size=3, max_size=3), yaw=_any,
       dt=st.one_of(_any, st.floats(min_value=1e-6, max_value=1.0)),
       state=st.lists(st.one_of(_any, st.sampled_from([0.0, 1.0, 2.0])), min_size=22, max_size=22))
def test_random_inputs_finite_and_within_limits(compiled, py_step, spec, rt, rp, yaw, dt, state):
    py = py_step
    out_c = compiled.step(rt, rp, yaw, dt, state)
    out_p = py.step(rt, rp, yaw, dt, state)
    for a, b in zip(out_c[:3], out_p[:3]):
        np.testing.assert_array_equal(a, b)  # same bits, NaN handling included
    assert out_c[3] == out_p[3] and out_c[3] >= 0
    vw, vb, s2, status = out_c
    assert np.all(np.isfinite(vw)) and np.all(np.isfinite(vb)) and np.all(np.isfinite(s2))
    o = spec.options
    assert np.linalg.norm(vw) <= o.v_max * (1 + 1e-12) and vw[2] == 0.0 and vb[2] == 0.0
    assert abs(np.linalg.norm(vb) - np.linalg.norm(vw)) <= 1e-12
    v_prev = np.asarray(state, float)[spec.layout["v_cmd"][0]:][:2]
    if np.all(np.abs(v_prev) <= 1e6):  # a finite command in the state: the step is acceleration limited
        v_prev = v_prev * (o.v_max / max(np.linalg.norm(v_prev), o.v_max))
        dt_eff = dt if 0 < dt <= 1.0 else o.period
        assert np.linalg.norm(vw[:2] - v_prev) <= o.a_max * dt_eff * (1 + 1e-9) + 1e-15


# --- heap, example, CMake ---------------------------------------------------------------------
@needs_gcc
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_no_heap_allocation_per_step_under_valgrind(folder, tmp_path):
    out, _ = folder
    log = emit.read_csv(out / emit.INPUT_LOG)
    counts = []
    for reps in (1, 10):
        path = tmp_path / f"log{reps}.csv"
        path.write_text(emit.log_csv(np.vstack([log] * reps)))
        p = subprocess.run(["valgrind", str(out / emit.EXAMPLE), str(path)], capture_output=True, text=True)
        assert p.returncode == 0
        line = [ln for ln in p.stderr.splitlines() if "total heap usage" in ln][0]
        counts.append(int(line.split("total heap usage:")[1].split("allocs")[0].replace(",", "")))
    assert counts[0] == counts[1]  # stdio buffers only: the count does not grow with the steps
    assert counts[0] <= 5


def example_matches_python(out, spec):
    """Run the emitted example on its recorded log: its commands equal the Python step's replay
    to 1e-12 and its status codes exactly; returns the log and the Python states."""
    log = emit.read_csv(out / emit.INPUT_LOG)
    p = subprocess.run([str(out / emit.EXAMPLE), str(out / emit.INPUT_LOG)], capture_output=True, text=True)
    assert p.returncode == 0
    printed = emit.read_csv_text(p.stdout)
    vw, vb, st, states = verify.replay(PythonStep(spec), log)
    assert printed.shape == (len(log), 8)
    assert np.max(np.abs(printed[:, 1:4] - vw)) <= 1e-12 and np.max(np.abs(printed[:, 4:7] - vb)) <= 1e-12
    np.testing.assert_array_equal(printed[:, 7].astype(int), st)
    return log, states


@needs_gcc
def test_example_reproduces_python_on_the_recorded_log(folder, spec):
    out, _ = folder
    log, _ = example_matches_python(out, spec)
    assert np.isnan(log[:, 1]).sum() == 5  # the recorded dropout
    # make check passes on the emitted files, and fails on a tampered expectation
    assert subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True).returncode == 0
    exp = (out / emit.EXPECTED).read_text().splitlines()
    cols = exp[40].split(",")
    cols[1] = repr(float(cols[1]) + 1e-9)
    exp[40] = ",".join(cols)
    bad = out.parent / "tampered.csv"
    bad.write_text("\n".join(exp) + "\n")
    p = subprocess.run([str(out / emit.EXAMPLE), str(out / emit.INPUT_LOG), str(bad)], capture_output=True, text=True)
    assert p.returncode == 1 and "max |error|" in p.stderr


@needs_gcc
@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test_cmake_build_and_ctest(folder, tmp_path):
    out, _ = folder
    build = tmp_path / "build"
    for cmd in (["cmake", "-S", str(out), "-B", str(build)], ["cmake", "--build", str(build)],
                ["ctest", "--test-dir", str(build), "--output-on-failure"]):
        p = subprocess.run(cmd, capture_output=True, text=True)
        assert p.returncode == 0, p.stdout + p.stderr
    assert (build / "libtraydesign_ctrl.a").is_file() and (build / "libtraydesign_ctrl.so").is_file()


# --- extension points -------------------------------------------------------------------------
class _NumpyLaw(ca.Callback):
    """A law CasADi cannot generate (a Python callback)."""

    def __init__(self):
        ca.Callback.__init__(self)
        self.K = design_lqr(SYSTEM.length).K
        self.construct("numpy_law", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(10, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(2, 1)

    def eval(self, arg):
        return [ca.DM(-self.K @ np.array(arg[0]).ravel())]


def test_unsupported_law_is_refused_at_generation():
    cb = _NumpyLaw()
    x, z = ca.MX.sym("x", 10), ca.MX.sym("z", 0)
    law = LawSpec("numpy", ca.Function("numpy_law_fn", [x, z], [cb(x), z], ["x", "z"], ["u", "z_next"]))
    spec = build_step("numpy", SYSTEM, OPTIONS, law=law)
    # the Python path still runs (same numbers as the LQR step) ...
    ref = PythonStep(build_step("lqr", SYSTEM, OPTIONS))
    s = _running_state(PythonStep(spec))
    np.testing.assert_allclose(PythonStep(spec).step([0.02, 0, -0.3], np.zeros(3), 0.0, 0.04, s)[0],
                               ref.step([0.02, 0, -0.3], np.zeros(3), 0.0, 0.04, s)[0], atol=1e-14)
    # ... but the generated C would hold "#error": refused
    with pytest.raises(ValueError, match="#error"):
        emit.generate_sources(spec)


def test_unknown_controller_is_one_line_error(capsys):
    assert main(["codegen", "--controller", "nosuch", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert "unknown controller 'nosuch'" in err and len(err.strip().splitlines()) == 1


@needs_gcc
def test_bench_codegen_reports_all_paths():
    from traydesign.codegen import bench_codegen

    b = bench_codegen(calls_c=2000, calls_python=20)
    for k in ("ns_per_call_c", "ns_per_call_c_generated", "ns_per_call_python_binding", "ns_per_call_python_casadi"):
        assert b[k] > 0
    assert b["ratio_casadi_over_c"] == pytest.approx(b["ns_per_call_python_casadi"] / b["ns_per_call_c"])
    assert b["goal_ns_per_call_c"] == 1000.0 and b["sx"] is True


def _qp_codegen_law(system, a_max, period, bound=0.7):
    """A solver-based law (as an MPC would give): the LQR input projected onto a box by CasADi's
    ``qrqp`` QP solver; returned as a dict, the way a controller module provides it."""
    K = design_lqr(system.length).K
    u, p = ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    qp = ca.qpsol("box_qp", "qrqp", {"x": u, "p": p, "f": 0.5 * ca.sumsqr(u - p), "g": u},
                  {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False})
    x, z = ca.MX.sym("x", 10), ca.MX.sym("z", 0)
    sol = qp(p=-ca.DM(K) @ x, lbg=-bound * a_max, ubg=bound * a_max, x0=ca.DM.zeros(2))
    return {"function": ca.Function("box_law", [x, z], [sol["x"], z], ["x", "z"], ["u", "z_next"]),
            "heap": "none", "reentrant": False, "parameters": {"bound": bound}}


@needs_gcc
def test_plugin_controller_with_a_qp_solver_generates_and_matches(monkeypatch, tmp_path):
    import sys
    import types

    mod = types.ModuleType("traydesign.controllers.boxlaw")
    mod.codegen_law = _qp_codegen_law
    monkeypatch.setitem(sys.modules, "traydesign.controllers.boxlaw", mod)
    spec = build_step("boxlaw", SYSTEM, OPTIONS)
    assert spec.law.name == "boxlaw" and spec.law.parameters == {"bound": 0.7}
    # the law is the box projection of the LQR input
    x = np.linspace(-0.3, 0.4, 10)
    u = np.array(spec.law.function(x, ca.DM(0, 1))[0]).ravel()
    np.testing.assert_allclose(u, np.clip(-design_lqr(SYSTEM.length).K @ x, -0.7, 0.7), atol=1e-9)
    emit.generate(spec, SYSTEM, tmp_path)
    lib = emit.build(tmp_path)
    assert "malloc(" not in (tmp_path / "traydesign_gen.c").read_text()
    res = verify.compare(CompiledStep(lib), spec, verify.random_cases(spec, 1000, seed=4))
    assert res["max_abs_err"] <= 1e-12 and res["status_mismatches"] == 0


# --- the holt tray estimator -------------------------------------------------------------------
HOLT = StepOptions(estimator="holt", alpha=0.4, beta=0.35)


def _delta_law():
    """A law whose input is u = c * delta_xy (x[4:6]), small enough never to saturate: the
    command's change reveals the tray direction the step used."""
    x, z = ca.SX.sym("x", 10), ca.SX.sym("z", 0)
    return LawSpec("delta", ca.Function("delta_law", [x, z], [1e-3 * x[4:6], z], ["x", "z"], ["u", "z_next"]))


def test_holt_step_estimator_equals_measurement_estimator_update():
    """The step's holt recursion (state r_tray_prev = level, v_tray_hat = trend) is
    Estimator.update on a random position sequence with random h, to 1e-12; the level is the
    tray position the law sees."""
    from traydesign.controllers.measurement import Estimator

    est = HOLT.tray_estimator()
    assert est == Estimator("holt", 0.4, 0.35, "smoothed")
    spec = build_step("delta", SYSTEM, HOLT, law=_delta_law())
    py = PythonStep(spec)
    rng = np.random.default_rng(21)
    state, s = py.init(None, None), None
    rp = np.array([0.1, -0.05, 0.0])
    err_l = err_b = err_d = 0.0
    for k in range(400):
        p = rp + np.array([0.03, -0.02, -0.6]) + rng.normal(0.0, 0.01, 3)
        h = rng.uniform(0.005, 0.9)
        v_prev = spec.field(state, "v_cmd").copy()
        vw, _, state, status = py.step(p, rp, 0.0, h, state)
        if s is None:
            s, p_hat = est.initial(p), p
            assert status == STATUS_STARTUP
        else:
            s, p_hat, _ = est.update(s, p, h)
            assert status == 0
            d = (p_hat - rp) / np.linalg.norm(p_hat - rp)
            err_d = max(err_d, float(np.abs((vw[:2] - v_prev) / (1e-3 * h) - d[:2]).max()))
        err_l = max(err_l, float(np.abs(spec.field(state, "r_tray_prev") - s[0]).max()))
        err_b = max(err_b, float(np.abs(spec.field(state, "v_tray_hat") - s[1]).max()))
    assert err_l <= 1e-12 and err_b <= 1e-12
    assert err_d <= 1e-9  # (v - v_prev) / (c h) loses ~1e-13 / 1e-5 of precision
    # the raw position would be a different direction: the check can tell level from raw
    assert np.abs(s[0] - p).max() > 1e-3


def run_then_bad_dt(options, p, steps):
    """The LQR step with ``options``: ``steps`` valid steps of a tray moving 1 cm a step from
    ``p`` below a pivot at the origin, then one bad dt; returns ``(py, state after the valid
    steps, state after the bad dt)``."""
    py = PythonStep(build_step("lqr", SYSTEM, options))
    state = py.init(None, None)
    for k in range(steps):
        _, _, state, _ = py.step(p + 0.01 * k, np.zeros(3), 0.0, 0.04, state)
    moved = state
    _, _, state, status = py.step(p, np.zeros(3), 0.0, -1.0, state)
    assert status & STATUS_BAD_DT
    return py, moved, state


def test_holt_restart_stores_zero_trend():
    """After a bad dt the holt estimator restarts like Estimator.initial: l = p, b = 0."""
    p = np.array([0.02, 0.0, -0.6])
    py, moved, state = run_then_bad_dt(HOLT, p, 5)
    spec = py.spec
    assert np.abs(spec.field(moved, "v_tray_hat")).max() > 0.05
    _, _, state, status = py.step(p + 0.3, np.zeros(3), 0.0, 0.04, state)
    assert status == STATUS_STARTUP
    np.testing.assert_array_equal(spec.field(state, "v_tray_hat"), np.zeros(3))
    np.testing.assert_array_equal(spec.field(state, "r_tray_prev"), p + 0.3)


@needs_gcc
def test_holt_compiled_equals_python(tmp_path):
    spec = build_step("lqr", SYSTEM, HOLT)
    emit.generate(spec, SYSTEM, tmp_path)
    lib = emit.build(tmp_path)
    res = verify.compare(CompiledStep(lib), spec, verify.random_cases(spec, 2000, seed=5))
    assert res["max_abs_err"] <= 1e-12 and res["status_mismatches"] == 0
    man = json.loads((tmp_path / "controller.json").read_text())
    assert man["parameters"]["estimator"]["kind"] == "holt" and man["parameters"]["estimator"]["alpha"] == 0.4
    header = (tmp_path / "traydesign_ctrl.h").read_text()
    assert "Holt level + trend" in header and "alpha = 0.4, beta = 0.35" in header


def test_estimator_options_are_validated():
    with pytest.raises(ValueError, match="alpha must be in"):
        StepOptions(estimator="holt", beta=0.3)
    with pytest.raises(ValueError, match="beta must be in"):
        StepOptions(estimator="holt", alpha=0.3, beta=1.5)
    with pytest.raises(ValueError, match="alpha: only the holt estimator"):
        StepOptions(alpha=0.3)
    with pytest.raises(ValueError, match="estimator: unknown"):
        StepOptions(estimator="particle")
    with pytest.raises(ValueError, match="kalman: the kalman estimator needs"):
        StepOptions(estimator="kalman")
    with pytest.raises(ValueError, match="kalman: designed for a period of 0.04 s"):
        StepOptions(estimator="kalman", kalman=KALMAN.kalman, period=0.02)
    with pytest.raises(ValueError, match="kalman: only the kalman estimator"):
        StepOptions(kalman=KALMAN.kalman)


def test_estimator_cli_errors_are_one_line(capsys):
    for argv in (["--estimator", "holt", "--alpha", "0.4"], ["--alpha", "0.4"],
                 ["--estimator", "holt", "--alpha", "0.4", "--beta", "2"]):
        assert main(["codegen", *argv, "--out", "/nonexistent/x"]) == 2
        err = capsys.readouterr().err
        assert ("alpha" in err or "beta" in err) and len(err.strip().splitlines()) == 1


def test_lqr_default_estimator_is_ema_and_mpc_default_is_the_scoreboards():
    from traydesign.codegen.step import default_options
    from traydesign.scoreboard import hardware_estimator

    lqr = default_options("lqr", SYSTEM)
    assert (lqr.estimator, lqr.tau, lqr.alpha, lqr.beta) == ("ema", 0.02, None, None)
    assert lqr == StepOptions(estimator_source=lqr.estimator_source)  # every other field the CLI default
    est = hardware_estimator()
    mpc = default_options("mpc", SYSTEM)
    assert mpc.estimator == est.kind
    assert mpc.tray_estimator() == est  # the estimator rule's choice (a holt level or the Kalman filter)
    assert default_options("mpc", SYSTEM, estimator="ema").estimator == "ema"


def test_the_estimator_is_designed_for_the_noise_asked_for():
    """``noise_std`` designs the mpc's default estimator (and a kalman one) for that noise: the
    robustness study's loops (designed for the top of a declared band, 2 mm) and a generated step
    asked for 2 mm carry the same filter; other estimators refuse it; bad values name the option."""
    from traydesign.codegen.step import default_options
    from traydesign.scoreboard import NOISE_STD, hardware_estimator
    from traydesign.studies import robustness

    cfg = robustness.config()
    study_est = hardware_estimator(cfg["noise_std"], cfg["control_period"], cfg["preset"])
    band_top = default_options("fastest+mpc", SYSTEM, noise_std=cfg["noise_std"])
    assert cfg["noise_std"] != NOISE_STD and band_top.tray_estimator() == study_est
    assert band_top.tray_estimator() != default_options("fastest+mpc", SYSTEM).tray_estimator()
    assert f"noise_std={cfg['noise_std']:g}" in band_top.estimator_source
    kal = default_options("lqr", SYSTEM, estimator="kalman", noise_std=0.002).kalman
    assert kal.sigma == 0.002 and kal != default_options("lqr", SYSTEM, estimator="kalman").kalman
    with pytest.raises(ValueError, match="noise_std: only for"):
        default_options("lqr", SYSTEM, noise_std=0.002)
    with pytest.raises(ValueError, match="noise_std: a given kalman"):
        default_options("lqr", SYSTEM, estimator="kalman", kalman=kal, noise_std=0.002)
    for bad in (0.0, -1e-3, 1.0, True, "0.002"):
        with pytest.raises(ValueError, match="noise_std must be in"):
            default_options("mpc", SYSTEM, noise_std=bad)


def test_the_noise_option_errors_are_one_line(capsys):
    for argv in (["--noise-std", "0"], ["--noise-std", "1"], ["--noise-std", "0.002", "--estimator", "ema"]):
        assert main(["codegen", *argv, "--out", "/nonexistent/x"]) == 2
        err = capsys.readouterr().err
        assert "noise" in err and len(err.strip().splitlines()) == 1
    assert main(["codegen", "--controller", "lqr", "--noise-std", "0.002", "--out", "/nonexistent/x"]) == 2
    assert "error: noise-std: only for" in capsys.readouterr().err  # the option's name, not the API's


@needs_gcc
def test_manifest_records_the_ema_estimator(folder):
    out, res = folder
    man = json.loads((out / "controller.json").read_text())
    assert man["parameters"]["estimator"]["kind"] == "ema" and man["parameters"]["estimator"]["tau_s"] == 0.02
    assert res["estimator"]["kind"] == "ema"


# --- the Kalman tray estimator -----------------------------------------------------------------
KALMAN = default_options("lqr", SYSTEM, estimator="kalman")
#: the same filter for a tray measurement two periods late
KALMAN_LATE = StepOptions(estimator="kalman", kalman=replace(KALMAN.kalman, latency=2))


def test_kalman_default_is_the_rules_kalman_filter_for_the_system():
    from traydesign.controllers.measurement import KalmanEstimator

    kf = KALMAN.kalman
    assert isinstance(kf, KalmanEstimator) and kf.period == KALMAN.period
    assert kf.omega == pytest.approx(2 * math.pi / SYSTEM.swing_period(), rel=0.02)
    assert KALMAN.tray_estimator() is kf
    rec = KALMAN.estimator_dict()
    assert rec["kind"] == "kalman" and rec["gain"] == kf.gain.tolist()


def _kalman_run(law, seed, options=KALMAN):
    """The Kalman step with ``law`` on random tray and moving-pivot positions and random h, next
    to KalmanEstimator.update fed the step's commanded acceleration (v_cmd - v_ref) / h: max
    errors of the filter state and of the law's tray direction ((v - v_prev) / (1e-3 h) for the
    delta law), the rate the law sees, and the accelerations fed."""
    est = options.kalman
    spec = build_step("delta", SYSTEM, options, law=law)
    py = PythonStep(spec)
    rng = np.random.default_rng(seed)
    state, s = py.init(None, None), None
    rp = np.array([0.1, -0.05, 0.0])
    err = {"state": 0.0, "direction": 0.0, "rate": 0.0}
    accels = []
    for k in range(400):
        rp = rp + rng.normal(0.0, 0.01, 3) * [1, 1, 0]
        p = rp + np.array([0.03, -0.02, -0.3]) + rng.normal(0.0, 0.01, 3)
        h = rng.uniform(0.005, 0.9)
        v_in, v_ref = spec.field(state, "v_cmd").copy(), spec.field(state, "v_ref").copy()
        vw, _, state, status = py.step(p, rp, 0.0, h, state)
        if s is None:
            s = est.initial(p[:2], rp[:2])
            assert status == STATUS_STARTUP
        else:
            a = (v_in - v_ref) / h
            accels.append(a)
            s, p_hat, rate_hat = est.update(s, p[:2], h, rp[:2], 0.0, a)
            assert status == 0
            d = np.array([*(p_hat - rp[:2]), p[2] - rp[2]])
            d /= np.linalg.norm(d)
            err["direction"] = max(err["direction"], float(np.abs((vw[:2] - v_in) / (1e-3 * h) - d[:2]).max()))
            rate = spec.field(state, "v_tray_hat")[:2] - spec.field(state, "v_pivot_hat")[:2]
            err["rate"] = max(err["rate"], float(np.abs(rate - rate_hat).max()))
        err["state"] = max(err["state"], float(np.abs(spec.field(state, "kalman") - s.ravel()).max()))
    return err, np.array(accels), s


@pytest.mark.parametrize("options", [KALMAN, KALMAN_LATE], ids=["latency0", "latency2"])
def test_kalman_step_estimator_equals_kalman_estimator_update(options):
    """The step's Kalman recursion (state field kalman = KalmanEstimator's state, input the
    commanded acceleration) is KalmanEstimator.update to 1e-12, with the delta law (the law sees
    r_pivot + e + b as the tray position, the pivot's velocity plus e_dot as the tray's) and
    with a law damping the measured pivot velocity (the command moves: a known input of
    m/s^2); without latency and for a measurement two periods late (pivot and acceleration
    history in the state)."""
    err, _, s = _kalman_run(_delta_law(), 22, options)
    assert err["state"] <= 1e-12 and err["rate"] <= 1e-12
    assert err["direction"] <= 1e-9  # (v - v_prev) / (c h) loses ~1e-13 / 1e-5 of precision
    assert np.abs(s[2]).max() > 1e-3  # the rest offset was learned (the tray hangs off the pivot)
    x, z = ca.SX.sym("x", 10), ca.SX.sym("z", 0)
    damping = LawSpec("damping", ca.Function("damping_law", [x, z], [-0.8 * x[6:8], z], ["x", "z"], ["u", "z_next"]))
    err, accels, _ = _kalman_run(damping, 23, options)
    assert err["state"] <= 1e-12 and err["rate"] <= 1e-12
    assert np.abs(accels).max() > 0.05  # the known input was exercised


def test_kalman_restart_stores_the_measured_offset():
    """After a bad dt the Kalman estimator restarts like KalmanEstimator.initial: e = r_tray -
    r_pivot, e_dot = b = 0, and the command in effect as v_ref."""
    p = np.array([0.02, 0.0, -0.3])
    py, moved, state = run_then_bad_dt(KALMAN, p, 8)
    spec = py.spec
    assert np.abs(spec.field(moved, "kalman")[2:4]).max() > 0.01
    _, _, state, status = py.step(p + 0.3, np.full(3, 0.1), 0.0, 0.04, state)
    assert status == STATUS_STARTUP
    np.testing.assert_allclose(spec.field(state, "kalman"), [*(p + 0.3 - 0.1)[:2], 0, 0, 0, 0], atol=1e-15)
    np.testing.assert_array_equal(spec.field(state, "v_ref"), spec.field(state, "v_cmd"))


@needs_gcc
def test_kalman_compiled_equals_python_on_random_inputs_and_the_recorded_log(tmp_path):
    """The whole pipeline with the Kalman estimator: C equals the Python step to 1e-12 on random
    states and on the recorded closed-loop log (with its dropout), and the example replays it."""
    from traydesign.codegen import codegen

    out = tmp_path / "kalman"
    res = codegen("lqr", SYSTEM, out, KALMAN, n_verify=2000, bench=False)
    assert res["verified"] and res["random_cases"]["max_abs_err"] <= 1e-12
    assert res["log"]["max_abs_err"] <= 1e-12 and res["log"]["status_match"]
    assert res["estimator"]["kind"] == "kalman"
    spec = build_step("lqr", SYSTEM, KALMAN)
    log, states = example_matches_python(out, spec)
    # the log exercised the filter: a swinging tray (rates of cm/s) and the dropout's restart
    assert np.abs(spec.field(states, "kalman")[:, 2:4]).max() > 0.02
    assert np.isnan(log[:, 1]).sum() == 5
    man = json.loads((out / "controller.json").read_text())
    assert man["parameters"]["estimator"]["gain"] == KALMAN.kalman.gain.tolist()
    assert "kalman" in man["state"]["layout"] and "v_ref" in man["state"]["layout"]


@needs_gcc
def test_kalman_with_latency_compiled_equals_python(tmp_path):
    spec = build_step("lqr", SYSTEM, KALMAN_LATE)
    assert spec.layout["kalman"][1] == 6 + 4 * 2
    emit.generate(spec, SYSTEM, tmp_path)
    res = verify.compare(CompiledStep(emit.build(tmp_path)), spec, verify.random_cases(spec, 2000, seed=6))
    assert res["max_abs_err"] <= 1e-12 and res["status_mismatches"] == 0
    assert res["status_counts"].get(0, 0) > 100  # the filter ran (not only startups and holds)


def test_kalman_cli_choice_takes_no_holt_weights(capsys):
    assert main(["codegen", "--estimator", "kalman", "--alpha", "0.4", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert "alpha" in err and len(err.strip().splitlines()) == 1


# --- the folder's templates, the one state layout, the three stages ------------------------------
def test_every_template_placeholder_gets_a_value_and_a_missing_one_is_an_error(spec):
    from traydesign.codegen import templates

    vals = emit.template_values(spec, SYSTEM)
    assert {n + templates.SUFFIX for n in emit.HAND_WRITTEN} <= set(templates.names())
    for name in emit.HAND_WRITTEN:
        assert templates.placeholders(name + templates.SUFFIX) <= set(vals), name
    header = templates.render("traydesign_ctrl.h.in", vals)
    assert f"#define TRAYDESIGN_CTRL_NX {spec.nx} " in header and "$" not in header
    assert "$(CC)" in templates.render("Makefile.in", vals)  # $$ is the Makefile's literal $
    with pytest.raises(ValueError, match=r"traydesign_ctrl\.h\.in needs a value for \$nx$"):
        templates.render("traydesign_ctrl.h.in", {k: v for k, v in vals.items() if k != "nx"})
    with pytest.raises(ValueError, match=r"needs a value for \$alloc \(and \$arena_bytes, \$objects, \$qp_constraints, "):
        templates.render("README.daqp.md.in", {"casadi_version": "x"})
    with pytest.raises(ValueError, match="no template"):
        templates.render("Makefile", vals)
    for name in templates.names():  # every shipped template parses (no stray $)
        templates.template(name)


def test_the_templates_are_package_data():
    """Every template file matches a package-data pattern of pyproject.toml, so a wheel (a
    non-editable install) ships it next to the module that reads it."""
    import fnmatch
    import tomllib

    from traydesign.codegen import templates

    patterns = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())[
        "tool"]["setuptools"]["package-data"]["*"]
    folder = Path(templates.__file__).parent
    files = sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix != ".py")
    assert files and list(templates.names()) == files  # nothing in the folder is not a template
    assert [f for f in files if not any(fnmatch.fnmatch(f, pat) for pat in patterns)] == []


@pytest.mark.parametrize("options", [OPTIONS, KALMAN_LATE], ids=["ema", "kalman-latency-2"])
def test_init_and_step_write_the_state_in_its_layout(options):
    """The state vector of init and of the step is in the layout's order (field by field: what
    each field must hold after init, and after the first valid step)."""
    sp = build_step("lqr", SYSTEM, options)
    assert list(sp.layout) == [fd.name for fd in STATE_FIELDS] + (["kalman", "v_ref"] if options.kalman else []) + ["z"]
    offsets = [o for o, _ in sp.layout.values()]
    assert offsets == sorted(offsets) and sum(n for _, n in sp.layout.values()) == sp.nx
    py = PythonStep(sp)
    s0 = py.init([0.3, -0.2], [0.1, 0.05])
    expect = {"target_set": [1.0], "target": [0.3, -0.2], "v_cmd": [0.1, 0.05]}
    for name, (o, n) in sp.layout.items():
        np.testing.assert_array_equal(sp.field(s0, name), expect.get(name, np.zeros(n)), err_msg=name)
    r_t, r_p = np.array([0.01, 0.02, 0.7]), np.array([0.0, 0.0, 1.0])
    _, _, s1, status = py.step(r_t, r_p, 0.25, 0.04, s0)
    assert status == STATUS_STARTUP
    expect = {"phase": [1.0], "target_set": [1.0], "target": [0.3, -0.2], "r_tray_prev": r_t, "r_pivot_prev": r_p,
              "v_cmd": [0.1, 0.05], "yaw_prev": [0.25]}
    if options.kalman:  # a (re)start stores the measured offset, e_dot = b = 0, the command in effect
        expect |= {"kalman": [0.01, 0.02, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], "v_ref": [0.1, 0.05]}
    for name, (o, n) in sp.layout.items():
        np.testing.assert_allclose(sp.field(s1, name), expect.get(name, np.zeros(n)), atol=0, err_msg=name)


@needs_gcc
def test_generate_build_load_one_stage_at_a_time(tmp_path, spec):
    """generate writes the folder without compiling, build makes the library, load binds it; the
    bound step is the Python one; a library of another layout is refused."""
    from traydesign.codegen import build, generate, load

    gen = generate(spec, SYSTEM, tmp_path)
    assert gen.folder == tmp_path and list(gen.files) == sorted(p.name for p in tmp_path.iterdir())
    assert emit.LIBRARY not in gen.files and not list(tmp_path.glob("*.o"))
    assert gen.manifest == json.loads((tmp_path / "controller.json").read_text())
    lib = build(tmp_path, (emit.LIBRARY,))
    assert lib == tmp_path / emit.LIBRARY and lib.is_file()
    compiled, py = load(tmp_path, spec), PythonStep(spec)
    assert load(lib).nx == spec.nx
    s_c, s_p = compiled.init(), py.init()
    for _ in range(3):
        *out_c, s_c, st_c = compiled.step([0.02, 0.0, 0.7], [0.0, 0.0, 1.0], 0.1, 0.04, s_c)
        *out_p, s_p, st_p = py.step([0.02, 0.0, 0.7], [0.0, 0.0, 1.0], 0.1, 0.04, s_p)
        assert st_c == st_p
        np.testing.assert_array_equal(np.concatenate([*out_c, s_c]), np.concatenate([*out_p, s_p]))
    with pytest.raises(RuntimeError, match="compiled state size"):
        load(lib, build_step("lqr", SYSTEM, KALMAN_LATE))
