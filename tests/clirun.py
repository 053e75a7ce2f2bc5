"""Run ``traydesign.cli.main`` in this process and capture what it prints (for the CLI tests)."""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from dataclasses import dataclass

from traydesign.cli import main


@dataclass
class Run:
    rc: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines() if ln.strip()]


def run_cli(argv: list[str], cwd: str | os.PathLike | None = None) -> Run:
    """``main(argv)`` with stdout/stderr captured (and warnings shown there, as a user would see
    them); argparse's ``SystemExit`` becomes the return code."""
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("default")
            try:
                rc = main([str(a) for a in argv])
            except SystemExit as exc:
                rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        os.chdir(old)
    return Run(int(rc), out.getvalue(), err.getvalue())


def assert_one_line_error(r: Run, *needles: str) -> None:
    """Exit 2, exactly one line on stderr, no traceback, and each needle in that line."""
    assert r.rc == 2, (r.rc, r.out[-500:], r.err[-2000:])
    assert "Traceback" not in r.err, r.err
    assert len(r.err_lines) == 1, r.err
    for n in needles:
        assert n in r.err, (n, r.err)


def one_line_error(argv: list[str], *needles: str) -> str:
    """Run ``argv``, check it was refused as :func:`assert_one_line_error` says; the error line."""
    r = run_cli(argv)
    assert_one_line_error(r, *needles)
    return r.err_lines[0]
