"""Bad input found by trying the command line as a new user would: each case one line, exit 2,
before any work, with nothing written; and the results that used to look like success."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from clirun import assert_one_line_error, run_cli
from traydesign import limits, params
from traydesign.contact import SOLVER_ERROR


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _tree(path):
    """Every file below ``path`` with its bytes (what a refused command must leave alone)."""
    return {str(p.relative_to(path)): (p.read_bytes() if p.is_file() else None) for p in sorted(path.rglob("*"))}


# --------------------------------------------------------------------------- unbounded resources
@pytest.mark.parametrize("argv", [["--duration", "1e9"], ["--dt", "1e-9"], ["--pump", "--duration", "100000"]])
def test_simulate_steps_are_bounded_before_work(here, argv):
    r = run_cli(["simulate", *argv, "--save", "run.npz"])
    assert_one_line_error(r, "duration:", f"limit of {limits.SIM_STEPS.text()}", "MB")
    assert not (here / "run.npz").exists()


def test_simulate_api_refuses_too_many_steps_before_allocating():
    from traydesign.controllers import paper_schedule
    from traydesign.sim import simulate

    ctrl, target, _ = paper_schedule(params.preset("paper"), 1.0, "lqr")
    with pytest.raises(ValueError, match="limit of 200,000 steps"):
        simulate(params.preset("paper"), ctrl, duration=1e9, dt=0.01)


@pytest.mark.parametrize("argv, needle", [
    (["--controller", "mpc", "--horizon", "1000"], "prediction steps"),
    (["--verify", "100000000"], "limit of 200,000 inputs"),
    (["--controller", "mintime+lqr", "--distance", "1000"], "periods"),
    (["--period", "1e-9"], "period must be >="),
])
def test_codegen_sizes_are_bounded_before_anything_is_written(here, argv, needle):
    r = run_cli(["codegen", *argv, "--out", "gen", "--no-bench"])
    assert_one_line_error(r, needle)
    assert not (here / "gen").exists()


def test_mpc_horizon_bounded_in_the_api():
    from traydesign.controllers.mpc import MPCConfig

    with pytest.raises(ValueError, match="horizon: 1000 s .* 25,000 steps"):
        MPCConfig(length=0.3, dt=0.04, horizon=1000.0)


def test_bench_repeats_bounded_and_empty_sections_refused():
    assert_one_line_error(run_cli(["bench", "--repeats", "1000000000"]), "limit of 100 repeats")
    assert_one_line_error(run_cli(["bench", "--sections", ","]), "sections:", "choose from")
    from traydesign import bench

    with pytest.raises(ValueError, match="sections"):
        bench.run(sections=[])


def test_jobs_bounded():
    assert_one_line_error(run_cli(["study", "pump-failure", "--jobs", "100000"]), "jobs:", "worker processes")
    assert_one_line_error(run_cli(["report", "--jobs", "100000"]), "jobs:")


# --------------------------------------------------------------------------- tracebacks
def test_report_out_under_a_file_and_cache_dir_a_file(here):
    (here / "afile").write_text("keep")
    before = _tree(here)
    r = run_cli(["report", "--quick", "--out", "afile/sub"])
    assert_one_line_error(r, "afile is a file")
    r = run_cli(["report", "--quick", "--out", "rep", "--cache-dir", "afile"])
    assert_one_line_error(r, "cache-dir:", "is a file, expected a folder")
    assert _tree(here) == before


def test_report_failure_does_not_claim_a_previous_report(here, monkeypatch):
    import traydesign.report as rep

    def boom(*a, **k):
        raise RuntimeError("a study broke")

    monkeypatch.setattr(rep, "build_report", boom)
    r = run_cli(["report", "--out", "new"])
    assert r.rc == 1
    assert "nothing was written to new" in r.err_lines[-1] and "left as it was" not in r.err
    (here / "old").mkdir()
    (here / "old" / ".traydesign-report").write_text("")
    r = run_cli(["report", "--out", "old"])
    assert r.rc == 1 and "the previous report in old was left as it was" in r.err_lines[-1]


# --------------------------------------------------------------------------- silent or misleading success
def test_codegen_refuses_a_foreign_non_empty_folder(here):
    from traydesign.codegen.emit import check_out

    (here / "mine").mkdir()
    (here / "mine" / "notes.txt").write_text("mine")
    before = _tree(here)
    assert_one_line_error(run_cli(["codegen", "--out", "mine", "--no-bench"]), "not empty", "--force")
    assert _tree(here) == before
    assert check_out(here / "mine", force=True) == here / "mine"
    # an earlier codegen output is fine to write into again
    (here / "prev").mkdir()
    (here / "prev" / "controller.json").write_text(json.dumps({"controller": "lqr", "package_version": "0"}))
    (here / "prev" / "traydesign_ctrl.h").write_text("")
    assert check_out(here / "prev") == here / "prev"
    assert check_out(here / "fresh") == here / "fresh" and not (here / "fresh").exists()


@pytest.mark.parametrize("text, needle", [
    ('[object]\nshape = "box"\nn_contacts = 5\n', "object.n_contacts: only a cylinder"),
    ('[object]\nshape = "box"\nradius = 0.01\n', "object.radius: only a cylinder"),
    ('[object]\nshape = "cylinder"\nsize_x = 0.01\n', "object.size_x: only a box"),
    ("n_ropes = 1000000\n", "n_ropes: 1,000,000 is above the limit of 64 ropes"),
    ("mu = 1e9\n", "mu must be in [0, 10]"),
    ("mu = [1, 2]\n", "mu must be a number"),
    ("length = 1e-9\n", "length must be in"),
    ("[tray]\nmass = 1e308\n", "tray.mass must be in"),
])
def test_config_ranges_and_shape_keys_checked_at_load(here, text, needle):
    (here / "c.toml").write_text(text)
    with pytest.raises(ValueError) as exc:
        params.load(here / "c.toml")
    assert needle in str(exc.value) and "c.toml" in str(exc.value)
    assert_one_line_error(run_cli(["params", "show", "--config", "c.toml"]), needle)


def test_valid_shapes_still_load():
    s = params.loads_toml('[object]\nshape = "cylinder"\nradius = 0.04\nn_contacts = 8\n')
    assert s.n_contacts == 8
    assert params.loads_toml(params.dumps_toml(params.preset("cup"))).obj.shape == "cylinder"


@pytest.mark.parametrize("argv", [
    ["params", "show", "--config", ""], ["simulate", "--save", ""], ["study", "pump-failure", "--out", ""],
    ["codegen", "--out", ""], ["report", "--out", ""], ["report", "--cache-dir", ""], ["simulate", "--solver", ""],
    ["study", ""],
])
def test_empty_strings_are_refused_not_taken_as_absent(here, argv):
    r = run_cli(argv)
    assert_one_line_error(r, "empty")
    assert list(here.iterdir()) == []


def test_solver_errors_make_the_run_an_explicit_failure(monkeypatch):
    """A failed contact solve could hide a violation: the margin is reported as not established
    and the command exits 1, instead of "feasible throughout"."""
    import traydesign.sim as sim

    real = sim.make_solver

    def flaky(geom, solver="clarabel"):
        s = real(geom, solver)
        inner, count = s.solve_raw, [0]

        def solve_raw(w_obj, w_tot=None):
            count[0] += 1
            if count[0] % 7 == 0:
                return math.nan, None, SOLVER_ERROR, "clarabel: InsufficientProgress"
            return inner(w_obj, w_tot)

        s.solve_raw = solve_raw
        return s

    monkeypatch.setattr(sim, "make_solver", flaky)
    r = run_cli(["simulate", "--duration", "1"])
    assert r.rc == 1
    assert "NOT ESTABLISHED, 14 of 100 contact solves failed" in r.out and "feasible throughout" not in r.out
    assert len(r.err_lines) == 1 and "not established" in r.err
    r = run_cli(["simulate", "--duration", "1", "--json"])
    assert r.rc == 1 and json.loads(r.out)["margin_established"] is False


def test_dt_that_cannot_resolve_the_swing_is_refused():
    r = run_cli(["simulate", "--dt", "2"])
    assert_one_line_error(r, "dt: 2 s cannot resolve the swing", "1/20")
    assert run_cli(["simulate", "--dt", "2", "--tray", "static", "--duration", "16"]).rc == 0  # no swing
    from traydesign.sim import check_dt_resolves_swing

    check_dt_resolves_swing(params.preset("paper"), "hanging", 0.05)  # 22 steps per 1.1 s period
    with pytest.raises(ValueError, match="cannot resolve"):
        check_dt_resolves_swing(params.preset("paper"), "point-mass", 0.1)


def test_minus_infinite_margin_is_explained():
    r = run_cli(["simulate", "--accel", "30"])
    assert r.rc == 0
    assert "s_min = -inf N" in r.out and "no contact forces exist" in r.out


def test_point_mass_with_an_offset_is_refused():
    assert_one_line_error(run_cli(["simulate", "--point-mass", "--offset-x", "0.05"]), "offset:", "point-mass")
    from traydesign.sim import Plant

    with pytest.raises(ValueError, match="point-mass"):
        Plant(params.preset("paper").with_(offset_y=0.01), "point-mass")
    Plant(params.preset("paper").with_(offset_y=0.01), "hanging")


def test_study_list_json():
    r = run_cli(["study", "list", "--json"])
    assert r.rc == 0 and len(r.out.splitlines()) == 1
    rows = json.loads(r.out)
    assert {"name", "group", "title"} <= set(rows[0]) and "pump-failure" in [x["name"] for x in rows]


# --------------------------------------------------------------------------- wording
def test_wording_of_the_reported_cases(here):
    (here / "afile").write_text("")
    assert_one_line_error(run_cli(["study", "pump-failure", "--out", "afile"]), "afile is a file, expected a folder")
    r = run_cli(["simulate", "--accel", "1e308"])
    assert_one_line_error(r, "accel:", "limit")
    assert "target_world" not in r.err
    (here / "bin.toml").write_bytes(b"\x00\xff\xfe\x01")
    assert_one_line_error(run_cli(["params", "show", "--config", "bin.toml"]), "bin.toml", "UTF-8")
    assert_one_line_error(run_cli(["--bogus"]), "'--bogus'")
    assert_one_line_error(run_cli(["params", "--bogus"]), "'--bogus'")
    assert_one_line_error(run_cli(["params", "show", "--config", "afile/x.toml"]), "x.toml")


def test_failed_ipopt_solve_prints_no_casadi_warnings(capfd):
    """A solve whose iterates evaluate to NaN fails quietly (its failure is reported once)."""
    import casadi as ca

    from traydesign.planner import bounds as ocp

    opti = ca.Opti()
    x = opti.variable()
    opti.minimize((x + 1) ** 2 + ca.log(x))  # log of a negative iterate: NaN
    opti.set_initial(x, -0.5)
    capfd.readouterr()
    _, ok, _ = ocp._solve(opti, 20)
    assert not ok
    assert "WARNING" not in capfd.readouterr().err


def test_codegen_short_period_refused_without_runtime_warnings():
    r = run_cli(["codegen", "--period", "1e-9"])
    assert_one_line_error(r, "period")
    assert "RuntimeWarning" not in r.err


# --------------------------------------------------------------------------- --json
def test_json_is_one_line_and_indent_is_for_humans():
    r = run_cli(["params", "show", "--json"])
    assert r.rc == 0 and len(r.out.strip().splitlines()) == 1
    wide = run_cli(["params", "show", "--json", "--indent", "2"])
    assert len(wide.out.splitlines()) > 5 and json.loads(wide.out) == json.loads(r.out)
    assert_one_line_error(run_cli(["params", "show", "--indent", "2"]), "indent: only with --json")
    assert_one_line_error(run_cli(["params", "show", "--json", "--indent", "1000"]), "indent")


def test_every_json_command_has_indent():
    from traydesign.cli import build_parser, iter_parsers

    for path, p in iter_parsers(build_parser()):
        opts = {o for a in p._actions for o in a.option_strings}
        assert "--json" not in opts or "--indent" in opts, path


def test_limits_have_reasons():
    for name in dir(limits):
        val = getattr(limits, name)
        if isinstance(val, limits.Limit):
            assert val.value > 0 and len(val.why) > 10, name
    assert np.isfinite([v[1] for v in limits.PARAM_RANGES.values()]).all()


def test_failed_codegen_leaves_the_folder_as_it_was(here, monkeypatch):
    """Generation runs in a scratch folder: a build that fails leaves an earlier output as it was
    and creates nothing where there was nothing."""
    import traydesign.codegen.emit as emit

    def broken(out, targets=("all",)):
        raise ValueError(f"build: make failed in {out}: error: (made to fail)")

    monkeypatch.setattr(emit, "build", broken)
    (here / "prev").mkdir()
    (here / "prev" / "controller.json").write_text(json.dumps({"controller": "lqr", "package_version": "0"}))
    (here / "prev" / "traydesign_ctrl.h").write_text("/* earlier */")
    before = _tree(here)
    for out in ("prev", "new"):
        assert_one_line_error(run_cli(["codegen", "--out", out, "--verify", "10", "--no-bench"]), "made to fail")
    assert _tree(here) == before
