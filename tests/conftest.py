"""Shared test helpers."""

import contextlib
import io
import json

import pytest


@pytest.fixture(scope="session")
def codegen_cli(tmp_path_factory):
    """Run the real ``traydesign codegen --json`` into a fresh folder; returns ``(folder, result)``."""
    from traydesign.cli import main

    def run(controller: str, verify: int):
        out = tmp_path_factory.mktemp("codegen") / controller
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(["codegen", "--controller", controller, "--preset", "paper", "--out", str(out), "--json",
                       "--verify", str(verify), "--no-bench"])
        assert rc == 0
        return out, json.loads(buf.getvalue())

    return run
