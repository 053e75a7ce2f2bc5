"""CLI of the foundation: params show, model linearize, and exit code 2 on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from traydesign.cli import main


def run_cli(*args):
    """Run the real console entry point in a subprocess (what a user types)."""
    p = subprocess.run([sys.executable, "-m", "traydesign.cli", *args], capture_output=True, text=True)
    return p.returncode, p.stdout, p.stderr


def test_params_show_json(capsys):
    assert main(["params", "show", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["combined_mass_kg"] == 1.0
    assert abs(d["length_to_combined_com_m"] - 0.27525) < 1e-12
    assert 1.0 < d["period_s"] < 1.2


def test_params_show_human(capsys):
    assert main(["params", "show", "--preset", "bottle"]) == 0
    out = capsys.readouterr().out
    assert "bottle" in out and "period" in out


def test_model_linearize_json(capsys):
    assert main(["model", "linearize", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    A, B = np.array(d["A"]), np.array(d["B"])
    assert A.shape == (10, 10) and B.shape == (10, 2)
    assert d["rank_reduced"] == 10 and d["rank_full"] < 15
    assert d["states"][0] == "gamma_x" and d["inputs"] == ["u_x", "u_y"]
    assert abs(A[8, 4] + 9.81 / 0.3) < 1e-12


def test_config_file_round_trip(tmp_path, capsys):
    from traydesign import params as P

    cfg = tmp_path / "long.toml"
    P.save(P.preset("paper").with_(length=0.6), cfg)
    assert main(["model", "linearize", "--config", str(cfg), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["length_m"] == 0.6


@pytest.mark.parametrize("args,needle", [
    (["params", "show", "--preset", "teapot"], "teapot"),
    (["params", "show", "--config", "/no/such/file.toml"], "no such file"),
    (["model", "linearize", "--preset", "nope"], "nope"),
    (["params", "show", "--bogus"], "--bogus"),
])
def test_bad_input_exits_2_with_one_line(args, needle):
    code, out, err = run_cli(*args)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("content,needle", [
    ("length = -1\n", "length"),
    ("[object]\nmass = 0\n", "object.mass"),
    ("[object]\noffset_x = 0.3\n", "object.offset"),
    ("mu = nan\n", "mu"),
    ("n_ropes = 2\n", "n_ropes"),
    ("[tray]\nwheels = 4\n", "tray.wheels"),
    ("length = [\n", "malformed"),
])
def test_bad_config_exits_2(tmp_path, content, needle):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(content)
    code, _, err = run_cli("params", "show", "--config", str(cfg))
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_help_lists_commands():
    code, out, _ = run_cli("--help")
    assert code == 0 and "params" in out and "model" in out


def test_file_system_errors_exit_2_with_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, _, err = run_cli("study", "pump-failure", "--quick", "--out", str(blocker / "sub"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    code, _, err = run_cli("simulate", "--save", str(tmp_path), "--duration", "0.1")
    assert code == 2 and "folder" in err


def test_simulate_rejects_dt_that_does_not_divide_the_profile():
    code, _, err = run_cli("simulate", "--dt", "0.03")
    assert code == 2 and "dt" in err


def test_atomic_writes_have_ordinary_permissions(tmp_path):
    import os
    import stat

    from traydesign.io import atomic_write_text

    path = tmp_path / "out.txt"
    atomic_write_text(path, "hello")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    with pytest.raises(ValueError, match="folder"):
        atomic_write_text(tmp_path, "x")


def test_help_loads_no_solver_or_engine():
    """Every command's parser is built without importing a solver or an engine, so `--help`
    and a refused option answer at once (each parser imports what it runs only when it runs)."""
    import subprocess
    import sys

    code = ("import sys\nfrom traydesign.cli import main\n"
            "try:\n    main(['waiter', 'label-coco', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('control', 'mujoco', 'casadi', 'cvxpy', 'scipy.signal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
