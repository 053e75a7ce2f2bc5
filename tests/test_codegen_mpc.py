"""Code generation of the controllers study's winner, the MPC: the compiled step (CasADi C, the
QP module with persistent daqp workspaces, daqp bundled and linked statically) equals the Python
(CasADi) step, in isolation and in the closed loop; a solve from scratch equals LinearMPC.step
exactly; invalid inputs hold; a corrupt state re-initialises the workspace (QP_REINIT); a failed
QP sets QP_FAILED and uses the fallback gain on both paths; no heap use per step (valgrind); the
folder builds on its own (make, CMake)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from traydesign import params
from traydesign.cli import main
from traydesign.codegen import build_step, default_law_options, default_options, emit, verify
from traydesign.codegen.binding import CompiledStep, PythonStep
from traydesign.codegen.mpc_law import law_function, qp_module, scoreboard_mpc, step_inputs
from traydesign.codegen.qp_module import MODE_REINIT, MODE_SOLVE
from traydesign.codegen.step import (STATUS_BAD_DT, STATUS_BAD_MEASUREMENT, STATUS_BAD_STATE, STATUS_QP_FAILED,
                                     STATUS_QP_REINIT, STATUS_STARTUP, LawSpec)
from traydesign.controllers.mpc import CondensedQP
from traydesign.sim import Plant

HAVE_GCC = all(shutil.which(t) for t in ("gcc", "make", "ar", "objcopy", "nm"))
needs_gcc = pytest.mark.skipif(not HAVE_GCC, reason="gcc/make/binutils not installed")

SYSTEM = params.preset("paper")
OPTIONS = default_options("mpc", SYSTEM)
FROM_SCRATCH = MODE_SOLVE + MODE_REINIT  # set the workspace up with this state's data, then solve cold  # the CLI's defaults: the scoreboard's hardware estimator


SCHEDULE = default_law_options("mpc", SYSTEM, OPTIONS)  # the CLI's default mpc: the near-rest schedule too


@pytest.fixture(scope="module")
def spec():
    """The step the CLI's default ``--controller mpc`` builds."""
    return build_step("mpc", SYSTEM, OPTIONS, **SCHEDULE)


@pytest.fixture(scope="module")
def py_step(spec):
    return PythonStep(spec)


@pytest.fixture(scope="module")
def folder(codegen_cli):
    """The folder written by ``traydesign codegen --controller mpc --json`` (built once)."""
    if not HAVE_GCC:
        pytest.skip("gcc/make/binutils not installed")
    return codegen_cli("mpc", 300)


@pytest.fixture(scope="module")
def compiled(folder):
    return CompiledStep(folder[1]["library"])


# --- the law is the scoreboard's MPC -----------------------------------------------------------
def test_law_reproduces_linear_mpc_step(spec):
    """A solve from scratch of the law, continued on the same state while its iteration budget
    stops it, equals LinearMPC.step (CasADi's daqp conic, what the scoreboard ran before the
    persistent workspaces) on random states: bit for bit (1e-12) in one call, to 1e-7 when
    continued (another path to the same vertex, which daqp ends within its tolerances, 8e-9
    seen); a stopped call commands -K x.  The states swing far beyond the near-rest schedule's
    blend (its weight is 1: the primary QP alone)."""
    mpc = scoreboard_mpc(SYSTEM, **SCHEDULE)
    K = np.asarray(mpc.model["K"])
    rng = np.random.default_rng(5)
    n_active = n_continued = 0
    for _ in range(30):
        x = np.concatenate([rng.uniform(-1, 1, 2), rng.normal(0, 0.3, 2), rng.normal(0, 0.2, 2),
                            rng.normal(0, 0.5, 2), rng.normal(0, 1.0, 2)])
        assert mpc.blend_weight(x) == 1.0
        u, _, status = spec.law.function(x, ca.DM(0, 1), FROM_SCRATCH)
        assert int(float(status)) & STATUS_QP_REINIT  # asked to set up again: said so
        calls = 1
        while int(float(status)) & STATUS_QP_FAILED and calls < 50:
            np.testing.assert_allclose(np.array(u).ravel(), -K @ x, rtol=0, atol=1e-12)
            u, _, status = spec.law.function(x, ca.DM(0, 1), MODE_SOLVE)
            calls += 1
        assert int(float(status)) & STATUS_QP_FAILED == 0
        n_continued += calls > 1
        u_ref = np.array(mpc.step(*step_inputs(x))[0]).ravel()
        np.testing.assert_allclose(np.array(u).ravel(), u_ref, rtol=0, atol=1e-12 if calls == 1 else 1e-7)
        n_active += np.linalg.norm(u_ref) > 0.9 * mpc.cfg.a_max  # constrained cases were exercised
    assert n_active >= 5 and n_continued >= 3  # the budget stopped (and continued) some solves
    assert spec.law.parameters["qp_variables"] == mpc.qp.H.shape[0]
    assert spec.is_sx and spec.law.solver == "daqp"


# --- the emitted folder ------------------------------------------------------------------------
@needs_gcc
def test_cli_json_files_and_bundled_daqp(folder):
    out, res = folder
    assert res["controller"] == "mpc" and res["verified"] is True
    assert res["verified_max_abs_err"] <= 1e-12
    for name in res["files"]:
        assert (out / name).is_file(), name
    for name in ("LICENSE.daqp", "daqp/api.h", "daqp/types.h", "daqp/obj/daqp.o", emit.DAQP_ALLOC):
        assert name in res["files"], name
    assert "MIT License" in (out / "LICENSE.daqp").read_text()
    # the recorded closed loop never needs the fallback; the random (synthetic, partly extreme)
    # states are unrelated to each other, so each solve starts from a distant working set and
    # many stop at the iteration budget (-K x commands) -- identically in C and Python
    # (status_mismatches == 0 is part of "verified"); the others verify the QP's answers
    assert res["solver"]["qp_failed_log"] == 0
    assert 0 < res["solver"]["qp_failed_random"] < 0.9 * res["random_cases"]["n"]
    ar = res["solver"]["arena"]
    assert ar["heap_fallbacks"] == 0 and 0 < ar["peak_bytes"] <= ar["bytes"]
    man = json.loads((out / "controller.json").read_text())
    assert man["status_codes"]["QP_FAILED"] == STATUS_QP_FAILED and man["solver"]["name"] == "daqp"
    import hashlib

    for name in ("traydesign_gen.c", "daqp/obj/api.o", "LICENSE.daqp"):
        assert man["sha256"][name] == hashlib.sha256((out / name).read_bytes()).hexdigest()
    header = (out / "traydesign_ctrl.h").read_text()
    for word in ("TRAYDESIGN_CTRL_QP_FAILED 16", "linear MPC", "daqp", "traydesign_ctrl_arena_peak", "NO LOCK"):
        assert word in header, word
    assert res["log"]["status_counts"][str(STATUS_BAD_MEASUREMENT)] == 5  # the recorded dropout


@needs_gcc
def test_generated_c_is_unpatched_and_self_contained(folder):
    out, _ = folder
    gen = (out / "traydesign_gen.c").read_text()
    # CasADi's code as generated: the QP is the module's external call, no conic left to patch
    assert "#error" not in gen and "daqp" not in gen and "traydesign:" not in gen
    assert "int traydesign_qp0(const casadi_real** arg" in gen
    mod = (out / "traydesign_qp.c").read_text()
    assert "update_ldp(UPDATE_v | UPDATE_d" in mod and "setup_daqp" in mod
    assert "#define BUDGETED0 1" in mod and "#define LIMIT0 40" in mod  # the scoreboard's iteration budget
    api = (out / "traydesign_ctrl.c").read_text()
    init = api[api.index("int traydesign_ctrl_init"):api.index("int traydesign_ctrl_step")]
    assert "traydesign_qp_setup_all()" in init  # set up once, at init
    # daqp's heap calls go to the arena; nothing references the wheel
    for obj in sorted((out / "daqp" / "obj").glob("*.o")):
        undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
        assert not {"malloc", "free", "calloc", "realloc"} & set(undefined), obj.name
    for name in ("Makefile", "CMakeLists.txt", "traydesign_ctrl.c", "traydesign_gen.c", "traydesign_qp.c"):
        assert "site-packages" not in (out / name).read_text()
    for binary in ("traydesign_ctrl_example", "libtraydesign_ctrl.so"):
        p = subprocess.run(["ldd", str(out / binary)], capture_output=True, text=True)
        assert "daqp" not in p.stdout and "casadi" not in p.stdout
    syms = subprocess.run(["nm", "-D", "--undefined-only", str(out / "libtraydesign_ctrl.so")],
                          capture_output=True, text=True, check=True).stdout
    assert "daqp" not in syms  # daqp is inside the library


@needs_gcc
def test_copied_folder_builds_alone(folder, tmp_path):
    out, _ = folder
    copy = tmp_path / "moved"
    shutil.copytree(out, copy)
    subprocess.run(["make", "-s", "-C", str(copy), "clean"], check=True, capture_output=True)
    p = subprocess.run(["make", "-s", "-C", str(copy), "all", "check"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


# --- compiled == Python ------------------------------------------------------------------------
@needs_gcc
def test_compiled_equals_python_on_random_valid_inputs(compiled, spec):
    # each random case a few calls in a row, so that solves stopped by the iteration budget finish
    assert verify.repeats_for(spec) > 1
    res = verify.compare(compiled, spec, verify.random_cases(spec, 2000, seed=11, repeats=verify.repeats_for(spec)))
    assert res["max_abs_err"] <= 1e-12, res  # same daqp code on both paths: measured 0
    assert res["status_mismatches"] == 0
    # measured 736 answered, 484 stopped, 780 start-up steps
    assert res["status_counts"].get(0, 0) > 600 and res["status_counts"].get(STATUS_STARTUP, 0) > 300
    raw = verify.compare(compiled, spec, verify.random_cases(spec, 200, seed=12), raw=True)
    assert raw["max_abs_err"] <= 1e-12 and raw["status_mismatches"] == 0
    ar = compiled.arena()
    assert ar["heap_fallbacks"] == 0 and ar["peak_bytes"] <= ar["bytes"]


@needs_gcc
def test_closed_loop_compiled_matches_python(compiled, spec):
    plant = Plant(SYSTEM)
    res_py, c_py = verify.nominal_closed_loop(SYSTEM, PythonStep(spec), duration=12.0, plant=plant)
    res_c, c_c = verify.nominal_closed_loop(SYSTEM, compiled, duration=12.0, plant=plant)
    dev = max(np.max(np.abs(getattr(res_py, k) - getattr(res_c, k))) for k in ("r", "r_dot", "rotvec", "omega", "u"))
    assert dev < 1e-9
    assert [e["status"] for e in c_py.log] == [e["status"] for e in c_c.log]
    assert c_c.log[0]["status"] == STATUS_STARTUP and all(e["status"] == 0 for e in c_c.log[1:])
    # 4 s after switch-on the MPC has the tray at rest (relative speed < 1 cm/s) and the pivot
    # returning to its target (measured 1.8 cm), within the limits
    assert res_c.relative_tray_speed()[-1] < 0.01 and res_c.pivot_error_final < 0.05
    v = np.array([e["v_world"] for e in c_c.log])
    assert np.all(np.linalg.norm(np.diff(v, axis=0), axis=1) <= 1.0 * 0.04 * (1 + 1e-9))
    assert np.all(np.linalg.norm(v, axis=1) <= 1.0 + 1e-12)


@needs_gcc
def test_example_reproduces_python_on_the_recorded_log(folder, spec):
    out, _ = folder
    log = emit.read_csv(out / emit.INPUT_LOG)
    p = subprocess.run([str(out / emit.EXAMPLE), str(out / emit.INPUT_LOG)], capture_output=True, text=True)
    assert p.returncode == 0
    printed = emit.read_csv_text(p.stdout)
    vw, vb, st_py, _ = verify.replay(PythonStep(spec), log)
    assert np.max(np.abs(printed[:, 1:4] - vw)) <= 1e-12 and np.max(np.abs(printed[:, 4:7] - vb)) <= 1e-12
    np.testing.assert_array_equal(printed[:, 7].astype(int), st_py)
    assert subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True).returncode == 0


# --- invalid inputs ----------------------------------------------------------------------------
NAN, INF = math.nan, math.inf


def _running_state(ev, v_cmd=(0.5, 0.0)):
    s = ev.init(None, v_cmd)
    for _ in range(2):
        _, _, s, _ = ev.step([0.01, 0.0, -0.3], np.zeros(3), 0.0, 0.04, s)
    return s


@needs_gcc
@pytest.mark.parametrize("rt, rp, yaw, dt, bit", [
    ([NAN, 0, -0.3], [0, 0, 0], 0.0, 0.04, STATUS_BAD_MEASUREMENT),
    ([0.01, 0, -0.3], [0, INF, 0], 0.0, 0.04, STATUS_BAD_MEASUREMENT),
    ([0.01, 0, -0.3], [0, 0, 0], 0.0, 0.0, STATUS_BAD_DT),
    ([0.01, 0, -0.3], [0, 0, 0], 0.0, NAN, STATUS_BAD_DT),
])
def test_invalid_measurement_holds(spec, py_step, compiled, rt, rp, yaw, dt, bit):
    outs = []
    for ev in (py_step, compiled):
        s = _running_state(ev)
        v_in = spec.field(s, "v_cmd").copy()
        vw, vb, s2, status = ev.step(rt, rp, yaw, dt, s)
        assert status & bit and not status & STATUS_QP_FAILED
        assert np.all(np.isfinite(vw)) and np.all(np.isfinite(vb)) and np.all(np.isfinite(s2))
        np.testing.assert_allclose(vw[:2], v_in * (1 - 1.0 * 0.04 / np.linalg.norm(v_in)), atol=1e-15)
        for name in ("v_tray_hat", "v_pivot_hat", "gamma"):
            np.testing.assert_array_equal(spec.field(s2, name), spec.field(s, name))
        outs.append((vw, vb, s2, status))
    for a, b in zip(outs[0][:3], outs[1][:3]):
        np.testing.assert_array_equal(a, b)


@needs_gcc
def test_corrupt_state_reinitialises_the_workspace_on_both_paths(spec, py_step, compiled):
    """A NaN in the state never reaches daqp: the step re-initialises the state and the QP
    workspace, says so (BAD_STATE + QP_REINIT), and the next step solves normally."""
    outs = []
    for ev in (py_step, compiled):
        s = _running_state(ev)
        _, _, s, st_ok = ev.step([0.012, 0.0, -0.3], np.zeros(3), 0.0, 0.04, s)
        assert st_ok == 0
        bad = s.copy()
        bad[spec.layout["gamma"][0]] = NAN
        vw, vb, s2, st = ev.step([0.012, 0.0, -0.3], np.zeros(3), 0.0, 0.04, bad)
        assert st & STATUS_BAD_STATE and st & STATUS_QP_REINIT and not st & STATUS_QP_FAILED
        assert np.all(np.isfinite(vw)) and np.all(np.isfinite(s2))
        seq = [(vw, s2, st)]
        for _ in range(3):
            vw, _, s2, st = ev.step([0.012, 0.0, -0.3], np.zeros(3), 0.0, 0.04, s2)
            seq.append((vw, s2, st))
        assert seq[-1][2] == 0  # running again, on the fresh workspace
        outs.append(seq)
    for (va, sa, ta), (vb_, sb, tb) in zip(*outs):
        np.testing.assert_array_equal(va, vb_)
        np.testing.assert_array_equal(sa, sb)
        assert ta == tb


def test_hot_started_law_equals_a_solve_from_scratch_along_the_closed_loop(spec):
    """Along a recorded closed loop (every other state: twice the jumps) the hot-started
    workspace (mode solve) gives the command of a solve from scratch (LinearMPC.step, CasADi's
    daqp conic) to 1e-9 (measured ~1e-13), but for the few steps whose solve the iteration
    budget stopped, which command -K x (away from rest, where the near-rest schedule's blend
    weight is 1; a stopped step nearer rest blends the two QPs' answers and fallbacks and is only
    counted)."""
    from conftest import recorded_mpc_states

    mpc = scoreboard_mpc(SYSTEM, **SCHEDULE)
    xs = recorded_mpc_states(mpc, SYSTEM)[::2]
    spec.law.qp_module.setup_all()
    law = spec.law.function
    K = np.asarray(mpc.model["K"])
    err, n_active, n_stopped = 0.0, 0, 0
    for x in xs:
        u, _, status = law(x, ca.DM(0, 1), MODE_SOLVE)
        stopped = float(status) == STATUS_QP_FAILED
        assert stopped or float(status) == 0
        n_stopped += stopped
        if stopped and mpc.blend_weight(x) < 1:
            continue
        u_ref = -K @ x if stopped else np.array(mpc.step(*step_inputs(x))[0]).ravel()
        err = max(err, float(np.max(np.abs(np.array(u).ravel() - u_ref))))
        n_active += np.linalg.norm(u_ref) > 0.9 * mpc.cfg.a_max
    assert err <= 1e-9 and len(xs) >= 100 and n_active > 3 and n_stopped <= 0.05 * len(xs)


_any = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=-2.0, max_value=2.0))


@needs_gcc
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rt=st.lists(_any, min_size=3, max_size=3), rp=st.lists(_any, min_size=3, max_size=3), yaw=_any,
       dt=st.one_of(_any, st.floats(min_value=1e-6, max_value=1.0)), data=st.data())
def test_random_inputs_finite_within_limits_and_equal(compiled, py_step, spec, rt, rp, yaw, dt, data):
    nx = sum(n for _, n in spec.layout.values())  # the state as the step lays it out (estimator fields included)
    assert nx == spec.nx == compiled.nx
    state = data.draw(st.lists(st.one_of(_any, st.sampled_from([0.0, 1.0, 2.0])), min_size=nx, max_size=nx))
    compiled.init(), py_step.init()  # the same (fresh) QP workspaces on both paths
    out_c = compiled.step(rt, rp, yaw, dt, state)
    out_p = py_step.step(rt, rp, yaw, dt, state)
    for a, b in zip(out_c[:3], out_p[:3]):
        np.testing.assert_array_equal(a, b)
    assert out_c[3] == out_p[3] and out_c[3] >= 0
    vw, vb, s2, _ = out_c
    assert np.all(np.isfinite(vw)) and np.all(np.isfinite(vb)) and np.all(np.isfinite(s2))
    assert np.linalg.norm(vw) <= spec.options.v_max * (1 + 1e-12) and vw[2] == 0.0


# --- a failed QP: status bit and fallback, identical on both paths -----------------------------
def _toy_mpc():
    """A stand-in with LinearMPC's attributes whose QP is infeasible when x[2] < -2:
    ``min 0.5|w|^2  s.t.  w_0 + w_1 <= x[2],  -1 <= w <= 1``."""
    Bx = np.zeros((1, 10))
    Bx[0, 2] = 1.0
    qp = CondensedQP(H=np.eye(2), G=np.zeros((2, 10)), g0=np.zeros(2), A=np.array([[1.0, 1.0]]), b0=np.zeros(1),
                     Bx=Bx, lbx=-np.ones(2), ubx=np.ones(2), nx=10, n_u=2)
    solver = ca.conic("toy_qp", "daqp", {"h": ca.DM(qp.H).sparsity(), "a": ca.DM(qp.A).sparsity()},
                      {"error_on_fail": False})
    K = np.zeros((2, 10))
    K[0, 2], K[1, 3] = 0.5, 0.25
    return SimpleNamespace(qp=qp, solver=solver, model={"K": K}, cfg=SimpleNamespace(integral=True,
                                                                                     input_weight_ref=0.0,
                                                                                     iter_budget=None))


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    mpc = _toy_mpc()
    mod = qp_module(mpc)
    law = LawSpec("toyqp", law_function(mpc, module=mod), solver="daqp", qp_module=mod,
                  parameters={"qp_variables": 2, "qp_constraints": 1})
    spec = build_step("toyqp", SYSTEM, OPTIONS, law=law)
    out = None
    if HAVE_GCC:
        out = tmp_path_factory.mktemp("toyqp")
        emit.generate(spec, SYSTEM, out)
        emit.build(out)
    return mpc, spec, out


def test_failed_qp_sets_status_and_falls_back(toy):
    mpc, spec, _ = toy
    law = spec.law.function
    x_ok = np.zeros(10)
    x_ok[2] = -1.0  # feasible: w = (-0.5, -0.5)
    u, _, status = law(x_ok, ca.DM(0, 1), FROM_SCRATCH)
    assert float(status) == STATUS_QP_REINIT
    np.testing.assert_allclose(np.array(u).ravel(), [-0.5, -0.5], atol=1e-9)
    x_bad = np.zeros(10)
    x_bad[2], x_bad[3] = -3.0, 0.4  # infeasible: daqp fails
    sol = mpc.solver(h=mpc.qp.H, g=np.zeros(2), a=mpc.qp.A, lba=-np.inf, uba=-3.0, lbx=-1, ubx=1)
    assert not mpc.solver.stats()["success"]
    u, _, status = law(x_bad, ca.DM(0, 1), FROM_SCRATCH)
    assert float(status) == STATUS_QP_FAILED + STATUS_QP_REINIT
    np.testing.assert_array_equal(np.array(u).ravel(), -mpc.model["K"] @ x_bad)
    # the solver's own point violates the bounds: the certificate is what caught it
    assert np.max(np.abs(np.array(sol["x"]))) > 1 + 1e-4 or not np.all(np.isfinite(np.array(sol["x"])))


@needs_gcc
def test_failed_qp_same_on_compiled_and_python(toy):
    _, spec, out = toy
    compiled, py = CompiledStep(out / emit.LIBRARY), PythonStep(spec)
    outs = []
    for ev in (py, compiled):
        s = ev.init([3.0, 0.0], None)  # target 3 m ahead: x[2] = r_x - r_d = -3 -> infeasible QP
        _, _, s, st0 = ev.step([0.0, 0.0, -0.3], np.zeros(3), 0.0, 0.04, s)
        vw, vb, s, st1 = ev.step([0.0, 0.0, -0.3], np.zeros(3), 0.0, 0.04, s)
        assert st0 == STATUS_STARTUP and st1 == STATUS_QP_FAILED
        assert np.all(np.isfinite(vw)) and np.linalg.norm(vw) > 0  # the fallback acted
        outs.append((vw, vb, s))
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a, b)
    res = verify.compare(compiled, spec, verify.random_cases(spec, 300, seed=3))
    assert res["max_abs_err"] == 0.0 and res["status_mismatches"] == 0
    # the random targets are within ~0.6 m: feasible except where the fallback must act
    assert all(not k & STATUS_QP_FAILED for k in res["status_counts"])


# --- heap, CMake, bench ------------------------------------------------------------------------
@needs_gcc
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_no_heap_allocation_per_step_under_valgrind(folder, tmp_path):
    out, _ = folder
    log = emit.read_csv(out / emit.INPUT_LOG)
    counts = []
    for reps in (1, 3):
        path = tmp_path / f"log{reps}.csv"
        path.write_text(emit.log_csv(np.vstack([log] * reps)))
        p = subprocess.run(["valgrind", "--error-exitcode=3", str(out / emit.EXAMPLE), str(path)],
                           capture_output=True, text=True)
        assert p.returncode == 0, p.stderr[-2000:]
        line = [ln for ln in p.stderr.splitlines() if "total heap usage" in ln][0]
        counts.append(int(line.split("total heap usage:")[1].split("allocs")[0].replace(",", "")))
    assert counts[0] == counts[1] and counts[0] <= 5  # stdio only: daqp works in the static arena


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
    syms = subprocess.run(["nm", str(build / "libtraydesign_ctrl.a")], capture_output=True, text=True).stdout
    assert " T setup_daqp" in syms  # daqp is inside the static library


@needs_gcc
def test_bench_codegen_mpc_reports_all_paths():
    from traydesign.codegen import bench_codegen

    b = bench_codegen("mpc", calls_c=20, calls_python=5)
    for k in ("ns_per_call_c", "ns_per_call_c_generated", "ns_per_call_python_binding", "ns_per_call_python_casadi",
              "ns_max_single_call_c", "ns_worst_input_c", "ns_per_call_best_of_3_c"):
        assert b[k] > 0
    assert b["ns_per_call_best_of_3_c"] <= b["ns_worst_input_c"]  # a mean of the per-input minima
    assert b["goal_ns_per_call_c"] == 2_000_000.0 and b["solver"] == "daqp"


@needs_gcc
def test_bench_mpc_paths_times_both_steps_on_the_same_inputs():
    from traydesign.codegen.bench import bench_mpc_paths

    b = bench_mpc_paths(n=250, passes=1)
    assert b["calls"] == 250 and b["episodes"] == 1 and b["random_calls"] == 62
    for pre in ("us", "setup_every_call_us", "cpu_us", "random_us", "random_setup_every_call_us"):
        assert 0 < b[f"{pre}_p50"] <= b[f"{pre}_p99"] <= b[f"{pre}_max"], pre
    assert b["speedup"] == b["setup_every_call_us_p50"] / b["us_p50"]
    assert b["qp_variables"] == 38 and b["qp_constraints"] == 576  # the scoreboard's rows at block ends
    assert b["iter_budget"] == 40 and b["state_steps"] == "blocks"
    assert 0 < b["worst_call_best_pass_us"] <= b["us_max"] and 0 <= b["fallback_steps"] < 25


@pytest.mark.parametrize("flag,value", [("--horizon", "1.5"), ("--state-steps", "blocks"), ("--iter-budget", "20")])
def test_mpc_options_are_mpc_only(capsys, flag, value):
    assert main(["codegen", "--controller", "lqr", flag, value, "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert flag[2:] in err and len(err.strip().splitlines()) == 1


def test_unsupported_mpc_options_are_one_line_errors():
    with pytest.raises(ValueError, match="warp: not an MPC option"):
        build_step("mpc", SYSTEM, OPTIONS, warp=1.0)
    with pytest.raises(ValueError, match="plugin 'osqp' is not supported"):
        build_step("mpc", SYSTEM, OPTIONS, plugin="osqp")


def test_scheduled_mpc_law_reproduces_linear_mpc_step():
    """If the MPC runs in its scheduled mode (two QPs blended), the law follows it exactly."""
    from traydesign.controllers.mpc import MPCConfig

    if "quiet_q_diag" not in MPCConfig.__dataclass_fields__:
        pytest.skip("this MPC has no scheduled mode")
    opts = {"quiet_q_diag": (1.0, 10.0, 1.0, 1.0, 1.0), "blend": (0.01, 0.05), "horizon": 1.0}
    spec = build_step("mpc", SYSTEM, OPTIONS, **opts)
    mpc = scoreboard_mpc(SYSTEM, **opts)
    assert spec.law.parameters["scheduled"] and spec.law.parameters["qp_count"] == 2
    rng = np.random.default_rng(8)
    weights = []
    for _ in range(20):
        x = np.concatenate([rng.uniform(-0.2, 0.2, 2), rng.normal(0, 0.05, 2), rng.normal(0, 0.03, 2),
                            rng.normal(0, 0.1, 2), rng.normal(0, 0.1, 2)])
        u, _, status = spec.law.function(x, ca.DM(0, 1), FROM_SCRATCH)
        assert float(status) == STATUS_QP_REINIT
        np.testing.assert_allclose(np.array(u).ravel(), np.array(mpc.step(*step_inputs(x))[0]).ravel(),
                                   rtol=0, atol=1e-12)
        weights.append(mpc.blend_weight(x))
    assert min(weights) < 0.5 < max(weights)  # both QPs mattered


def test_external_includes_are_checked():
    assert emit.external_libraries("#include <math.h>\n#include <daqp/api.h>\n#include <stdarg.h>\n") == {"daqp"}
    with pytest.raises(ValueError, match="osqp.h"):
        emit.external_libraries("#include <math.h>\n#include <osqp.h>\n")


# --- estimator and weights in the manifest -----------------------------------------------------
@needs_gcc
def test_manifest_records_the_scoreboards_estimator(folder):
    """The default MPC folder carries the estimator the rule picks for the scoreboard's hardware
    loop (whichever family that is), in the manifest and the header, and its state fields."""
    from traydesign.scoreboard import hardware_estimator
    from traydesign.controllers.measurement import estimator_from

    out, res = folder
    est = hardware_estimator()  # ESTIMATOR_RULE, as the scoreboard's hardware loop applies it
    assert OPTIONS.tray_estimator() == est
    man = json.loads((out / "controller.json").read_text())
    rec = man["parameters"]["estimator"]
    assert rec["kind"] == est.kind and "hardware_estimator" in rec["source"] and res["estimator"] == rec
    recorded = {k: rec[k] for k in est.as_dict() if k != "position"}  # the manifest spells the position out
    assert estimator_from({**est.as_dict(), **recorded}) == est
    text = (out / "traydesign_ctrl.h").read_text()
    header = " ".join(ln.strip().lstrip("*").strip() for ln in text.splitlines())
    layout, fields = man["state"]["layout"], man["state"]["fields"]
    assert sum(f["size"] for f in layout.values()) == man["state"]["nx"] and set(fields) == set(layout) - {"z"}
    if est.kind == "kalman":
        expect = ["steady-state Kalman filter", f"omega = {est.omega:.6g} rad/s",
                  "K = ({:.6g}, {:.6g}, {:.6g})".format(*est.gain)]
        assert rec["gain"] == est.gain.tolist() and "Kalman state" in fields["kalman"]
        assert layout["kalman"]["size"] == 6 + 4 * est.latency and layout["v_ref"]["size"] == 2
    elif est.kind == "holt":
        expect = ["Holt level + trend", f"alpha = {est.alpha:g}, beta = {est.beta:g}"]
        assert "kalman" not in layout
    else:
        pytest.fail(f"the codegen MPC cannot carry the rule's {est.label()}")
    assert all(e in header for e in expect) and "the same exponential smoothing" not in header, expect


def test_manifest_weights_are_the_ones_the_qp_was_built_with(spec):
    """Rebuilding the MPC model from the reported weights gives the generated fallback gain;
    the ignored scalar q is not reported."""
    import dataclasses

    from traydesign.controllers.mpc import FAST_WEIGHTS, build_qp, state_weights

    p = spec.law.parameters
    assert "q" not in p["mpc_config"] and p["q_diag"] == list(FAST_WEIGHTS)
    assert p["Q_diag"] == np.repeat(FAST_WEIGHTS, 2).tolist() and p["R_diag"] == [0.1, 0.1]
    cfg = scoreboard_mpc(SYSTEM).cfg
    rebuilt = dataclasses.replace(cfg, q_diag=tuple(p["q_diag"]), r=p["R_diag"][0])
    np.testing.assert_array_equal(state_weights(rebuilt), p["Q_diag"])
    _, model = build_qp(rebuilt)
    np.testing.assert_allclose(model["K"], spec.law.gains["K_fallback"], rtol=0, atol=1e-12)
    _, wrong = build_qp(dataclasses.replace(cfg, q_diag=None, q=1.0))
    assert np.abs(np.asarray(wrong["K"]) - spec.law.gains["K_fallback"]).max() > 1e-3  # q = 1 would differ


def test_a_q_option_cannot_silently_disagree():
    with pytest.raises(ValueError, match="q: the MPC uses per-pair state weights"):
        build_step("mpc", SYSTEM, OPTIONS, q=5.0, horizon=0.4)
    # r is used: the reported and the generated R agree
    spec = build_step("mpc", SYSTEM, OPTIONS, r=0.3, horizon=0.4)
    assert spec.law.parameters["R_diag"] == [0.3, 0.3] and spec.law.parameters["mpc_config"]["r"] == 0.3
    # q with q_diag=None is the scalar weight, reported as such
    spec = build_step("mpc", SYSTEM, OPTIONS, q=5.0, q_diag=None, horizon=0.4)
    assert spec.law.parameters["q_diag"] == [5.0] * 5 and spec.law.parameters["mpc_config"]["q"] == 5.0
