"""Bad input of every kind thrown at every command, and every output path that cannot be written.

The commands and their flags are read from each command's own argparse parser, so a command
added later is covered without touching this file.  Each run must exit 0 or 2, print no
traceback, print exactly one line on stderr when it exits 2, and stay within a memory limit.
Every example carries one value that no option accepts (so that the expensive commands stop
before their work), except on the cheap commands, which also run with values that all parse.
The input files (configs, uncertainty models, scenes, COCO annotations, plans) are fuzzed the
same way as files: mutations of a valid one, and whole files that are no such file.

Budget: ``make test`` runs a few dozen examples in this process (``traydesign.cli.main``, with
the address space limited around each call).  ``TRAYDESIGN_FUZZ_EXAMPLES=N`` runs N examples,
each in its own subprocess under the memory limit and without file-access privileges (so an
unreadable file is unreadable even when the tests run as root), and N / 5 mutated files of each
kind in this process, e.g.::

    TRAYDESIGN_FUZZ_EXAMPLES=500 .venv/bin/python -m pytest -q tests/test_cli_fuzz.py
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clirun import run_cli
from traydesign.cli import build_parser, iter_parsers

EXAMPLES = int(os.environ.get("TRAYDESIGN_FUZZ_EXAMPLES", "0") or 0)
SMALL_BUDGET = 60  #: examples in make test
MEMORY_HEADROOM = 3 << 30  #: bytes of address space a command may add to what the process has
SUBPROCESS_MEMORY = 6 << 30  #: address-space limit of a subprocess run (CasADi + numpy map ~1.5 GiB)
HANG_GUARD_S = 900  #: a subprocess run is killed after this long (a hang, not a timing assertion)

NUMBERS = ["0", "-0", "1", "-1", "0.5", "2", "3", "0.04", "0.001", "nan", "-nan", "inf", "-inf", "1e308",
           "-1e308", "1e-308", "1e9", str(10 ** 30), str(-(10 ** 30)), "", "1,5", "0x10"]
TEXTS = ["", " ", "x", "nope", "lqr", "mpc", "paper", "all", "list", "static", "--", "-1", "é", "a" * 300]
#: values that no option accepts, by kind of option (one of them is in every example)
BAD = {"number": ["nan", "inf", "-inf", "1e308", "-1e308", "", "x"],  # (a huge int can be a valid seed)
       "choice": ["", "bogus-choice"], "text": [""]}

FILES = {  # name -> content (None: a folder)
    "empty.toml": b"",
    "binary.toml": bytes(range(256)),
    "malformed.toml": b"length = = 3\n[tray\n",
    "wrong-types.toml": b'length = "long"\nmu = [1, 2]\n[object]\nshape = 5\n',
    "wrong-table.toml": b"tray = 5\n",
    "unknown-keys.toml": b"colour = 'red'\n[object]\nsmell = 1\n",
    "shape-keys.toml": b'[object]\nshape = "box"\nn_contacts = 9\n',
    "huge.toml": b"n_ropes = 1000000000000\nlength = 1e308\n",
    "valid.toml": b'mu = 0.2\n[object]\nshape = "cylinder"\nradius = 0.04\nn_contacts = 6\n',
    "unreadable.toml": b"mu = 0.2\n",
    "afile": b"not a folder",
    "folder.toml": None,
    "folder": None,
}


def _kind(action: argparse.Action) -> str:
    if action.choices is not None:
        return "choice"
    if action.type is not None:
        for probe in ("1", "0.5", "0.04", "2"):
            try:
                if isinstance(action.type(probe), (int, float)):
                    return "number"
            except (argparse.ArgumentTypeError, ValueError, TypeError):
                pass
    return "text"


def _accepted(action: argparse.Action, values: list[str]) -> list[str]:
    """The ``values`` that ``action``'s own type and choices accept (what gets past argparse)."""
    ok = []
    for v in values:
        try:
            x = action.type(v) if action.type is not None else v
        except (argparse.ArgumentTypeError, ValueError, TypeError):
            continue
        if action.choices is None or x in action.choices:
            ok.append(v)
    return ok


def _commands():
    """``(argv prefix, [(option or None for positional, kind, values that parse)])`` of every command."""
    out = []
    for path, p in iter_parsers(build_parser()):
        acts = []
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                continue
            kind = "flag" if a.nargs == 0 else _kind(a)
            parse = [] if kind == "flag" else _accepted(a, [*(a.choices or []), *NUMBERS, *TEXTS])
            acts.append((a.option_strings[0] if a.option_strings else None, kind, tuple(parse)))
        out.append((path, acts))
    return out


COMMANDS = _commands()


@pytest.fixture(scope="module")
def arena(tmp_path_factory):
    """A folder with the random files, readable by an unprivileged subprocess."""
    root = tmp_path_factory.mktemp("fuzz")
    for name, content in FILES.items():
        if content is None:
            (root / name).mkdir()
        else:
            (root / name).write_bytes(content)
    (root / "unreadable.toml").chmod(0)
    for p in [root, *root.parents]:
        if p == Path("/tmp") or p == Path("/"):
            break
        p.chmod(p.stat().st_mode | 0o055)
    return root


def _path_values(root: Path) -> list[str]:
    names = [*FILES, "missing.toml", "afile/sub", "folder/new", "folder/new/deeper"]
    return [str(root / n) for n in names]


@st.composite
def invocations(draw, root: Path):
    """One argv: a command, some of its options with random values, and one value no option accepts."""
    path, acts = draw(st.sampled_from(COMMANDS))
    paths = _path_values(root)
    value = {"number": st.sampled_from(NUMBERS), "choice": st.sampled_from(TEXTS),
             "text": st.sampled_from(TEXTS + paths)}
    argv = list(path)
    chosen = draw(st.lists(st.sampled_from(acts), max_size=6, unique=True)) if acts else []
    for opt, kind, _ in chosen:
        if kind == "flag":
            argv.append(opt)
        elif opt is None:
            argv.append(draw(value[kind]))
        else:
            argv += [opt, draw(value[kind])]
    valued = [(o, k) for o, k, _ in acts if k != "flag"]
    bad = draw(st.sampled_from(valued + [("--bogus-option", "unknown")]))
    if bad[1] == "unknown":
        argv.append("--bogus-option")
    else:
        token = draw(st.sampled_from(BAD[bad[1]]))
        argv += [token] if bad[0] is None else [bad[0], token]
    if bad[0] is None and bad[1] != "unknown":  # a positional: put it right after the command
        argv.insert(len(path), argv.pop())
    return argv


#: commands cheap enough to run for real with any values that parse (a few tenths of a second)
CHEAP = ("params", "model", "simulate")


@st.composite
def parsing_invocations(draw, root: Path):
    """One argv of a cheap command whose every value gets past argparse: the checks after parsing."""
    path, acts = draw(st.sampled_from([c for c in COMMANDS if c[0][0] in CHEAP]))
    paths = _path_values(root)
    argv = list(path)
    for opt, kind, parse in draw(st.lists(st.sampled_from(acts), max_size=5, unique=True)) if acts else []:
        if kind == "flag":
            argv.append(opt)
            continue
        val = draw(st.sampled_from([v for v in parse if v.strip()] + (paths if kind == "text" else [])))
        argv += [val] if opt is None else [opt, val]
    return argv


def _check(argv: list[str], rc: int, err: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, (argv, err)
    assert rc in (0, 2), (argv, rc, err[-2000:])
    if rc == 2:
        assert len(lines) == 1, (argv, err)


class _AddressSpace:
    """Lower the soft address-space limit to what the process maps now plus ``headroom``."""

    def __init__(self, headroom: int):
        self.headroom = headroom

    def __enter__(self):
        self.old = resource.getrlimit(resource.RLIMIT_AS)
        with open("/proc/self/status") as fh:
            vm = next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmSize:"))
        hard = self.old[1]
        soft = vm + self.headroom if hard == resource.RLIM_INFINITY else min(vm + self.headroom, hard)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))

    def __exit__(self, *exc):
        resource.setrlimit(resource.RLIMIT_AS, self.old)


def unprivileged_prefix() -> list[str]:
    """Command prefix that runs a child without file-access privileges (as root: all capabilities
    dropped, so permission bits bind it like any user); ``[]`` when not root."""
    if os.geteuid() != 0:
        return []
    sp = shutil.which("setpriv")
    if sp is None:
        pytest.skip("running as root without setpriv: cannot drop the file-access privileges of a child")
    return [sp, "--bounding-set=-all", "--inh-caps=-all", "--reuid=0",
            "--securebits=+noroot,+noroot_locked,+no_setuid_fixup,+no_setuid_fixup_locked", "--"]


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (SUBPROCESS_MEMORY, SUBPROCESS_MEMORY))


def run_unprivileged(args: list[str], cwd: Path, stdin: str | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLCONFIGDIR": str(cwd / ".mpl"), "HOME": str(cwd)}
    return subprocess.run(unprivileged_prefix() + [sys.executable, *args], cwd=cwd, input=stdin, text=True,
                          capture_output=True, preexec_fn=_limit_memory, timeout=HANG_GUARD_S, env=env)


@pytest.mark.skipif(EXAMPLES > 0, reason="TRAYDESIGN_FUZZ_EXAMPLES given: the subprocess fuzz runs instead")
@settings(max_examples=SMALL_BUDGET, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_fuzz_every_command_in_process(arena, tmp_path_factory, data):
    argv = data.draw(invocations(arena))
    cwd = tmp_path_factory.mktemp("cwd")
    with _AddressSpace(MEMORY_HEADROOM):
        r = run_cli(argv, cwd=cwd)
    _check(argv, r.rc, r.err)


@pytest.mark.skipif(EXAMPLES > 0, reason="TRAYDESIGN_FUZZ_EXAMPLES given: the subprocess fuzz runs instead")
@settings(max_examples=SMALL_BUDGET // 4, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_fuzz_values_that_parse_in_process(arena, tmp_path_factory, data):
    argv = data.draw(parsing_invocations(arena))
    cwd = tmp_path_factory.mktemp("cwd")
    with _AddressSpace(MEMORY_HEADROOM):
        r = run_cli(argv, cwd=cwd)
    _check(argv, r.rc, r.err)


@pytest.mark.skipif(EXAMPLES == 0, reason="set TRAYDESIGN_FUZZ_EXAMPLES=N for the larger subprocess fuzz")
@settings(max_examples=max(EXAMPLES, 1), deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_fuzz_every_command_in_subprocesses(arena, tmp_path_factory, data):
    argv = data.draw(st.one_of(invocations(arena), parsing_invocations(arena)))
    cwd = tmp_path_factory.mktemp("cwd")
    cwd.chmod(0o777)
    p = run_unprivileged(["-m", "traydesign.cli", *argv], cwd)
    assert p.returncode >= 0, (argv, f"killed by signal {-p.returncode}", p.stderr[-2000:])
    _check(argv, p.returncode, p.stderr)


def test_every_command_is_fuzzed():
    names = {path[0] for path, _ in COMMANDS}
    assert {"params", "model", "simulate", "study", "bench", "codegen", "report"} <= names
    kinds = {(path, opt): k for path, acts in COMMANDS for opt, k, _ in acts}
    assert kinds[(("simulate",), "--dt")] == "number" and kinds[(("codegen",), "--verify")] == "number"
    assert kinds[(("simulate",), "--save")] == "text" and kinds[(("codegen",), "--estimator")] == "choice"


# --------------------------------------------------------------------------- output paths
OUTPUT_OPTIONS = ("--out", "--save", "--cache-dir", "--output", "--animate")
#: file name an output option expects (its suffix is checked too)
FILE_NAMES = {"--animate": "x.gif"}
#: what a command needs besides the output option to get to writing (positional and required arguments)
BASELINE = {("study",): ["pump-failure"], ("waiter", "label-coco"): ["--annotations", "{root}/afile"]}

DRIVER = textwrap.dedent("""
    import contextlib, io, json, os, sys
    probe = sys.argv[1]
    try:  # the privileges really are gone: a read-only folder refuses this process
        open(os.path.join(probe, "probe"), "w").close()
        print(json.dumps({"privileged": True}))
        sys.exit(0)
    except OSError:
        pass
    from traydesign.cli import main
    out = []
    for argv in json.load(sys.stdin):
        so, se = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
            try:
                rc = main(argv)
            except SystemExit as exc:
                rc = exc.code if isinstance(exc.code, int) else 2
            except BaseException as exc:
                rc, _ = 99, se.write(f"Traceback: {type(exc).__name__}: {exc}")
        out.append({"argv": argv, "rc": rc, "err": se.getvalue()})
    print(json.dumps(out))
""")


def _output_cases(root: Path):
    """``(argv, label)`` for every output option of every command and every unwritable path."""
    cases = []
    for path, p in iter_parsers(build_parser()):
        for a in p._actions:
            opt = next((o for o in a.option_strings if o in OUTPUT_OPTIONS), None)
            if opt is None:
                continue
            folder = (a.metavar or "DIR") != "FILE"
            positional = [next(iter(x.choices)) for x in p._actions if not x.option_strings and x.choices
                          and not isinstance(x, argparse._SubParsersAction)]
            base = list(path) + ([b.format(root=root) for b in BASELINE[path]] if path in BASELINE else positional)
            name = FILE_NAMES.get(opt, "x.npz")
            opts = {o for b in p._actions for o in b.option_strings}
            base += ["--quick"] if "--quick" in opts else []
            bad = {"empty": "", "read-only folder's child" if not folder else "read-only folder":
                   str(root / "ro" / (name if not folder else "")).rstrip("/"),
                   "under a read-only parent": str(root / "ro" / "new" / (name if not folder else "sub"))}
            bad["a file" if folder else "a folder"] = str(root / ("afile" if folder else "folder"))
            if not folder:
                bad["a read-only file"] = str(root / "rw" / f"ro-file{Path(name).suffix}")
            for label, value in bad.items():
                cases.append((base + [opt, value], f"{' '.join(path)} {opt}: {label}", opt.lstrip("-")))
    return cases


def test_unwritable_output_paths_give_one_line_and_leave_everything(tmp_path):
    root = Path(tmp_path)
    for p in [root, *root.parents]:
        if p in (Path("/tmp"), Path("/")):
            break
        p.chmod(p.stat().st_mode | 0o055)
    (root / "ro").mkdir()
    (root / "folder").mkdir()
    (root / "folder" / "kept.txt").write_text("kept")
    (root / "afile").write_text("a file")
    (root / "rw").mkdir()
    for suffix in {Path(n).suffix for n in [*FILE_NAMES.values(), "x.npz"]}:
        (root / "rw" / f"ro-file{suffix}").write_text("read-only")
        (root / "rw" / f"ro-file{suffix}").chmod(0o444)
    (root / "ro").chmod(0o555)
    (root / "cwd").mkdir(mode=0o777)
    cases = _output_cases(root)
    assert len(cases) >= 12, cases  # simulate --save, study/codegen/report --out, report --cache-dir
    before = {str(p): (p.stat().st_mode, p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))
              if "cwd" not in p.parts}
    p = run_unprivileged(["-c", DRIVER, str(root / "ro")], root / "cwd", json.dumps([c[0] for c in cases]))
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout)
    assert res != {"privileged": True}, "the child could still write into a read-only folder"
    for (argv, label, opt), r in zip(cases, res):
        lines = [ln for ln in r["err"].splitlines() if ln.strip()]
        assert r["rc"] == 2 and len(lines) == 1 and "Traceback" not in r["err"], (label, r)
        assert f"{opt}:" in lines[0], (label, lines[0])  # refused for the path, not something else
    (root / "ro").chmod(0o755)
    after = {str(p): (p.stat().st_mode, p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))
             if "cwd" not in p.parts}
    after[str(root / "ro")] = before[str(root / "ro")]
    assert after == before
    assert not any((root / "cwd").glob("[!.]*")), list((root / "cwd").iterdir())


# --------------------------------------------------------------------------- input files
# Every kind of file the CLI reads, mutated from a valid one: a leaf replaced by a value of the
# wrong type, a huge or non-finite number, a NaN string or a deep nesting; a key deleted or
# added; then the text truncated, or binary bytes put into it; or the whole file replaced by
# something that is no such file at all.  The property is the flags' one: exit 0 or 2, never a
# traceback, and an exit-2 error is one line (naming the option the file came from, or the file,
# when the whole file is wrong).

INPUT_EXAMPLES = 12  #: examples per kind of file in make test (each a few hundredths of a second, a run ~1 s)
DEEP = 600  #: nesting levels of the deep cases (beyond what a recursive parser's stack holds)
LEAVES = [True, False, "", "nan", "NaN", "inf", "1e308", "x" * 300, "\x00", "é", 0, -1, 3.0, 1e308, -1e308, 1e-300,
          -1e-300, 10 ** 30, -(10 ** 30), float("nan"), float("inf"), float("-inf"), [], {}, [1, 2], [[1, 2], [3]],
          {"a": 1}, {"unknown": [1, {"b": "c"}]}]


#: whole files that are no file of any kind
NO_SUCH_FILE = [b"", bytes(range(256)), b"\xff\xfe" + b"\x00" * 64, b"[" * DEEP * 10,
                b"a = " + b"[" * DEEP + b"]" * DEEP, b"1" * 5000, b"a = " + b"1" * 5000, b"{" * 100_000,
                b"\n" * 10_000, b"nan", b"[]", b"{}", b"null", b"true"]


def _deep(n: int, leaf=0):
    for _ in range(n):
        leaf = [leaf]
    return leaf


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string accepts JSON's escapes
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(v)


def dumps_toml(doc: dict) -> str:
    """TOML of ``doc``: top-level values, then one ``[table]`` per dict (arrays of tables inline)."""
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict) and v is not None]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{json.dumps(k)}]"] + [f"{json.dumps(a)} = {_toml_value(b)}" for a, b in v.items()
                                                  if b is not None]
    return "\n".join(lines) + "\n"


def _paths(doc, prefix=()):
    """Every path (tuple of keys and indices) below ``doc``."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        yield prefix + (k,)
        if len(prefix) < 4:
            yield from _paths(v, prefix + (k,))


def _set(doc, path, value=None, delete=False):
    import copy

    doc = copy.deepcopy(doc)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


@st.composite
def mutated_file(draw, doc: dict, fmt: str) -> tuple[bytes, bool]:
    """Bytes of a file derived from the valid document ``doc`` (``fmt``: ``"toml"`` or ``"json"``),
    and whether they replace the file as a whole (no field of it is left to name)."""
    if draw(st.integers(0, 9)) == 0:  # something that is no such file at all
        return draw(st.sampled_from(NO_SUCH_FILE)), True
    paths = list(_paths(doc))
    op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "deep"]))
    path = draw(st.sampled_from(paths))
    if op == "replace":
        doc = _set(doc, path, draw(st.sampled_from(LEAVES)))
    elif op == "delete":
        doc = _set(doc, path, delete=True)
    elif op == "deep":
        doc = _set(doc, path, _deep(draw(st.sampled_from([3, 40, DEEP]))))
    else:
        parents = [p for p in [()] + paths if isinstance(_get(doc, p), dict)]
        parent = draw(st.sampled_from(parents))
        doc = _set(doc, parent + (draw(st.sampled_from(["colour", "x" * 100, ""])),), draw(st.sampled_from(LEAVES)))
    try:
        text = (dumps_toml(doc) if fmt == "toml" else json.dumps(doc)).encode()
    except RecursionError:  # too deep for the test's own writer: the deep case as a whole file
        text = b"[" * DEEP * 10
    tail = draw(st.integers(0, 5))
    if tail == 0 and text:  # truncated
        text = text[:draw(st.integers(0, len(text) - 1))]
    elif tail == 1:  # binary bytes put in
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(min_size=1, max_size=16)) + text[at:]
    return text, False


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def _valid_coco() -> dict:
    kp = [0.0] * 51
    kp[0:3], kp[30:33] = [50, 40, 2], [70, 20, 2]  # nose, right wrist above it: hand up
    return {"images": [{"id": 1, "file_name": "img1.jpg", "width": 200, "height": 100}],
            "annotations": [{"image_id": 1, "iscrowd": 0, "segmentation": [[10, 10, 110, 10, 110, 60, 10, 60]],
                             "keypoints": kp}]}


@pytest.fixture(scope="module")
def valid_plan(tmp_path_factory) -> dict:
    """A short plan of the real ``plan fastest --save`` (10 cm on the static tray)."""
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    r = run_cli(["plan", "fastest", "--tray", "static", "--distance", "0.1", "--save", str(path)])
    assert r.rc == 0, r.err
    return json.loads(path.read_text())


def _input_kinds(plan: dict):
    """kind -> (valid document, format, argv with {file} and {out})."""
    import tomllib

    from traydesign import uncertainty
    from traydesign.waiter import scene

    return {
        "config": (tomllib.loads(FILES["valid.toml"].decode()), "toml",
                   ["simulate", "--config", "{file}", "--duration", "0.5"]),
        "uncertainty": (tomllib.loads(uncertainty.DEFAULT_TOML), "toml",
                        ["study", "robustness", "--uncertainty", "{file}", "--samples", "1", "--candidates", "lqr",
                         "--duration", "1", "--jobs", "1", "--no-progress", "--out", "{out}"]),
        "scene": (tomllib.loads(scene.DEFAULT_SCENE_TOML), "toml",
                  ["demo", "waiter", "--scene", "{file}", "--duration", "0.1", "--law", "python"]),
        "annotations": (_valid_coco(), "json", ["waiter", "label-coco", "--annotations", "{file}", "--out", "{out}"]),
        "plan": (plan, "json", ["simulate", "--plan", "{file}", "--duration", "1"]),
    }


INPUT_KINDS = ("config", "uncertainty", "scene", "annotations", "plan")


@pytest.mark.parametrize("kind", INPUT_KINDS)
@settings(max_examples=max(EXAMPLES // 5, INPUT_EXAMPLES), deadline=None, derandomize=EXAMPLES == 0, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_input_files(valid_plan, tmp_path_factory, kind, data):
    doc, fmt, argv = _input_kinds(valid_plan)[kind]
    content, whole = data.draw(mutated_file(doc, fmt), label="file")
    cwd = tmp_path_factory.mktemp("cwd")
    f = cwd / f"input.{fmt}"
    f.write_bytes(content)
    argv = [a.format(file=f, out=cwd / "out") for a in argv]
    with _AddressSpace(MEMORY_HEADROOM):
        r = run_cli(argv, cwd=cwd)
    _check(argv, r.rc, r.err)
    if r.rc == 2 and whole:  # no field to name: the one line names the option the file came from, or the file
        assert kind in r.err or "input." in r.err, (content[:300], r.err)


@pytest.mark.parametrize("kind", INPUT_KINDS)
def test_no_such_file_of_any_kind_is_one_line_naming_it(valid_plan, tmp_path, kind):
    """Every whole-file replacement of :data:`NO_SUCH_FILE` on every kind, deterministically."""
    _, fmt, argv = _input_kinds(valid_plan)[kind]
    f = tmp_path / f"input.{fmt}"
    for i, content in enumerate(NO_SUCH_FILE):
        f.write_bytes(content)
        args = [a.format(file=f, out=tmp_path / f"out{i}") for a in argv]
        with _AddressSpace(MEMORY_HEADROOM):
            r = run_cli(args, cwd=tmp_path)
        _check(args, r.rc, r.err)
        if r.rc == 2:  # (an empty TOML file is a valid one: every key has its default)
            assert kind in r.err or "input." in r.err, (content[:60], r.err)
            assert not (tmp_path / f"out{i}").exists()


def test_input_file_mutations_reach_the_checks_and_the_work(valid_plan):
    """The valid documents really are valid (so mutations start from files the commands accept),
    and the TOML writer of the fuzz writes what ``tomllib`` reads back."""
    import tomllib

    for kind, (doc, fmt, _) in _input_kinds(valid_plan).items():
        if fmt == "toml":
            assert tomllib.loads(dumps_toml(doc)) == doc, kind
    tree = {"a": [1.5, float("inf")], "t": {"k": [{"x": "y\x00"}], "b": True}}
    back = tomllib.loads(dumps_toml(tree))
    assert back["t"] == tree["t"] and back["a"][0] == 1.5 and math.isinf(back["a"][1])
