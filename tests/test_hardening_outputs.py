"""Output paths and output folders: only regular files are ever replaced, a path written as a
folder is not a file name, unwritable targets are refused before any work (naming the option and
the path, never a temporary file), folders a command owns are replaced as a whole, the COCO
loader checks everything (with bounded memory) before it writes, and the waiter demo checks both
of its pictures before it starts."""

from __future__ import annotations

import json
import os
import shutil
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clirun import assert_one_line_error, run_cli
from traydesign import io as tio
from traydesign.waiter import coco


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _tree(path):
    """Every entry below ``path``: its type and, for a file, its bytes."""
    out = {}
    for p in sorted(path.rglob("*")):
        mode = p.lstat().st_mode
        out[str(p.relative_to(path))] = (stat.S_IFMT(mode), p.read_bytes() if stat.S_ISREG(mode) else None)
    return out


@pytest.fixture
def specials(here):
    """A FIFO, a socket, a folder and links to them, in a temporary folder (never /dev)."""
    os.mkfifo(here / "fifo")
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(here / "sock"))
    (here / "folder").mkdir()
    (here / "folder" / "kept.txt").write_text("kept")
    for name in ("fifo", "sock", "folder"):
        (here / f"link-{name}").symlink_to(here / name)
    yield here
    sock.close()


SPECIAL = {"fifo": "FIFO", "sock": "socket", "folder": "folder", "link-fifo": "symbolic link to a FIFO",
           "link-sock": "symbolic link to a socket", "link-folder": "symbolic link to a folder"}


# --------------------------------------------------------------------------- files: only regular ones are replaced
@pytest.mark.parametrize("name", sorted(SPECIAL))
def test_an_output_file_that_is_not_a_regular_file_is_refused_and_left(specials, name):
    before = _tree(specials)
    with pytest.raises(ValueError, match=f"save: {name} is a {SPECIAL[name]}"):
        tio.check_writable("save", name, folder=False)
    with pytest.raises(ValueError, match=SPECIAL[name]):
        tio.atomic_write_text(specials / name, "x")
    assert _tree(specials) == before  # no temporary file left, nothing renamed over


@pytest.mark.parametrize("argv", [["simulate", "--duration", "1"], ["plan", "fastest", "--tray", "static"]])
@pytest.mark.parametrize("name", ["fifo", "sock", "link-fifo"])
def test_save_onto_a_fifo_or_socket_is_refused_before_work(specials, argv, name):
    before = _tree(specials)
    r = run_cli([*argv, "--save", name])
    assert_one_line_error(r, "save:", name, SPECIAL[name])
    assert r.out == "" and _tree(specials) == before


def test_the_rename_rechecks_the_target_right_before_it(here):
    """Something that appears at the target while the file is written is not renamed over."""
    target = here / "out.json"

    def write(fh):
        fh.write(b"{}")
        os.mkfifo(target)  # e.g. another process, after the first check

    with pytest.raises(ValueError, match="FIFO, not a regular file; not replaced"):
        tio._atomic(target, write)
    assert stat.S_ISFIFO(target.lstat().st_mode) and [p.name for p in here.iterdir()] == ["out.json"]


def test_a_regular_file_or_a_link_to_one_is_still_replaced(here):
    (here / "old.json").write_text("old")
    (here / "link.json").symlink_to(here / "elsewhere.json")  # dangling: the rename replaces the link
    for name in ("old.json", "link.json", "new.json"):
        assert tio.check_writable("save", name, folder=False) == Path(name)
        tio.atomic_write_text(here / name, "new")
        assert (here / name).read_text() == "new" and not (here / name).is_symlink()


@pytest.mark.parametrize("text", ["newdir/", "a/b/", ".", "..", "x/.", "x/.."])
def test_a_path_written_as_a_folder_is_not_a_file_name(here, text):
    with pytest.raises(ValueError, match="written as a folder, expected a file name"):
        tio.check_writable("save", text, folder=False)
    tio.check_writable("out", text, folder=True)  # as a folder it is fine
    assert list(here.iterdir()) == []


def test_save_newdir_slash_does_not_create_a_file(here):
    r = run_cli(["plan", "fastest", "--tray", "static", "--save", "newdir/"])
    assert_one_line_error(r, "save:", "newdir/", "written as a folder")
    assert list(here.iterdir()) == []


def test_a_long_file_name_is_written_and_a_too_long_one_refused_before_work(here):
    """A 250-byte name is valid: its temporary name must not be longer than the file system
    takes.  A 300-byte one is refused before the simulation, naming the option."""
    name = "b" * 245 + ".json"
    tio.atomic_write_text(here / name, "{}")
    assert (here / name).read_text() == "{}" and [p.name for p in here.iterdir()] == [name]
    r = run_cli(["simulate", "--duration", "1", "--save", "c" * 300 + ".npz"])
    assert_one_line_error(r, "save:", "304 bytes long", "255 bytes")
    assert r.out == "" and [p.name for p in here.iterdir()] == [name]


def test_a_nul_in_an_output_path_is_named(here):
    assert_one_line_error(run_cli(["simulate", "--duration", "1", "--save", "a\x00b.npz"]), "save:", "NUL")
    with pytest.raises(ValueError, match="out: the path 'a'... holds a NUL byte"):
        tio.check_writable("out", "a\x00b", folder=True)


def test_an_output_under_a_regular_file_is_refused(here):
    (here / "afile").write_text("keep")
    for folder in (False, True):
        with pytest.raises(ValueError, match="afile is a file"):
            tio.check_writable("save", "afile/x.json", folder=folder)
    assert (here / "afile").read_text() == "keep"


#: runs the cases with the tests' own runner (clirun.run_cli) in the child, then lists the mounts
FULL_DRIVER = ("import json, os, sys; sys.path.insert(0, sys.argv[1]); from clirun import run_cli; "
               "runs = [vars(run_cli(a)) for a in json.load(sys.stdin)]; "
               "print(json.dumps({'runs': runs, 'left': [os.listdir(d) for d in sys.argv[2:]]}))")


def test_a_target_the_file_system_refuses_is_named_not_its_temporary_file(tmp_path):
    """What permission bits do not show (as root they show nothing; /proc is the case reported):
    a file system with no free inode refuses every new file although the folder is writable by
    its bits, and one with no free space fails while the file is written.  Both on private
    tmpfs mounts in a mount namespace of a child (never /proc or /dev)."""
    unshare = shutil.which("unshare")
    if os.geteuid() != 0 or unshare is None or shutil.which("mount") is None:
        pytest.skip("needs root, unshare and mount for a private tmpfs")
    noinodes, small = tmp_path / "noinodes", tmp_path / "small"
    noinodes.mkdir()
    small.mkdir()
    cases = [["simulate", "--duration", "1", "--save", f"{noinodes}/x.npz"],
             ["waiter", "label-coco", "--annotations", f"{tmp_path}/missing.json", "--out", f"{noinodes}/ds"],
             ["simulate", "--duration", "1", "--save", f"{small}/x.npz"]]
    script = (f"mount -t tmpfs -o size=64k,nr_inodes=1 none {noinodes} && "
              f"mount -t tmpfs -o size=8k none {small} && exec \"$0\" -c \"$@\"")
    p = subprocess.run([unshare, "-m", "--propagation", "private", "sh", "-c", script, sys.executable, FULL_DRIVER,
                        str(Path(__file__).parent), str(noinodes), str(small)],
                       input=json.dumps(cases), capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MPLCONFIGDIR": str(tmp_path / ".mpl")})
    if p.returncode != 0 and "mount" in p.stderr:
        pytest.skip(f"cannot mount a private tmpfs here: {p.stderr.strip()[:200]}")
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout)
    full, coco_out, nospace = res["runs"]
    for r, needles in ((full, ("save:", "x.npz", "No space left")), (coco_out, ("out:", "ds")),
                       (nospace, ("x.npz", "No space left"))):
        lines = [ln for ln in r["err"].splitlines() if ln.strip()]
        assert r["rc"] == 2 and len(lines) == 1 and ".tmp" not in r["err"], r
        assert all(n in lines[0] for n in needles), (needles, lines)
    assert full["out"] == "" and coco_out["out"] == ""  # refused before the simulation ran
    assert res["left"] == [[], []]  # no temporary file left on either file system


# --------------------------------------------------------------------------- folders replaced as a whole
def _ours(p: Path) -> bool:
    return (p / "MARK").is_file()


def _fill(folder: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_replace_folder_leaves_only_the_new_contents(here, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(tio, "_exchange", lambda a, b: False)
    out = here / "out"
    _fill(out, {"MARK": "", "stale.txt": "old", "sub/stale.c": "old"})
    out.chmod(0o750)
    with tio.replace_folder("out", out, _ours, "no MARK") as new:
        assert new.parent == here and new.name.startswith(".out.new-")
        _fill(new, {"MARK": "", "fresh.txt": "new"})
    assert _tree(out) == {"MARK": (stat.S_IFREG, b""), "fresh.txt": (stat.S_IFREG, b"new")}
    assert stat.S_IMODE(out.stat().st_mode) == 0o750  # the folder keeps its mode
    assert [p.name for p in here.iterdir()] == ["out"]  # no scratch or old folder left


def test_replace_folder_failure_leaves_the_old_folder_and_creates_nothing(here):
    out = here / "out"
    _fill(out, {"MARK": "", "old.txt": "old"})
    before = _tree(here)
    with pytest.raises(RuntimeError, match="broke"):
        with tio.replace_folder("out", out, _ours, "no MARK") as new:
            _fill(new, {"half.txt": "half"})
            raise RuntimeError("broke")
    assert _tree(here) == before
    with pytest.raises(RuntimeError):
        with tio.replace_folder("out", here / "a" / "b" / "c", _ours, "no MARK") as new:
            raise RuntimeError("broke")
    assert _tree(here) == before  # the parents it made are removed again


def test_replace_folder_refuses_a_foreign_folder_before_and_after_the_work(here):
    out = here / "mine"
    _fill(out, {"thesis.tex": "years of work"})
    before = _tree(here)
    with pytest.raises(ValueError, match="out: .*mine is not empty and was not written by this command"):
        tio.check_owned_folder("out", out, _ours, "no MARK")
    with pytest.raises(ValueError, match="not written by this command"):
        with tio.replace_folder("out", out, _ours, "no MARK"):
            pass
    assert _tree(here) == before
    (here / "ours").mkdir()
    (here / "ours" / "MARK").write_text("")
    with pytest.raises(ValueError, match="not written by this command"):  # became foreign during the work
        with tio.replace_folder("out", here / "ours", _ours, "no MARK") as new:
            (here / "ours" / "MARK").unlink()
            (here / "ours" / "thesis.tex").write_text("started meanwhile")
            _fill(new, {"MARK": ""})
    assert (here / "ours" / "thesis.tex").read_text() == "started meanwhile"
    assert sorted(p.name for p in here.iterdir()) == ["mine", "ours"]


def test_replace_folder_through_a_link_replaces_the_folder_it_leads_to(here):
    _fill(here / "real", {"MARK": "", "old": ""})
    (here / "link").symlink_to("real")
    with tio.replace_folder("out", here / "link", _ours, "no MARK") as new:
        _fill(new, {"MARK": "", "new": ""})
    assert (here / "link").is_symlink() and sorted(p.name for p in (here / "real").iterdir()) == ["MARK", "new"]


def test_a_swap_killed_between_its_renames_is_cleaned_up_by_the_next(here, monkeypatch):
    monkeypatch.setattr(tio, "_exchange", lambda a, b: False)
    _fill(here / ".out.old-0123abcd", {"MARK": ""})  # what a run killed mid-swap leaves
    _fill(here / ".out.old-notmine", {"x": ""})  # not the pattern: left alone
    with tio.replace_folder("out", here / "out", _ours, "no MARK") as new:
        _fill(new, {"MARK": ""})
    assert sorted(p.name for p in here.iterdir()) == [".out.old-notmine", "out"]


# --------------------------------------------------------------------------- codegen --out
def _codegen_work(folder: Path, files=("a.c",)) -> Path:
    _fill(folder, {"controller.json": json.dumps({"package_version": "0"}), "traydesign_ctrl.h": "",
                   **{f: "new" for f in files}})
    return folder


def test_codegen_install_replaces_an_earlier_output_as_a_whole(tmp_path):
    from traydesign.codegen import emit

    out = _codegen_work(tmp_path / "out", ("traydesign_qp.c", "daqp/obj/x.o", "notes.txt"))
    emit.install(_codegen_work(tmp_path / "work"), out)
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == ["a.c", "controller.json", "traydesign_ctrl.h"]


def test_codegen_force_keeps_foreign_files_and_that_folder_is_never_swapped_later(tmp_path):
    from traydesign.codegen import emit

    out = tmp_path / "project"
    _fill(out, {"main.c": "mine", "a.c": "old"})
    assert emit.check_out(out, force=True) == out
    emit.install(_codegen_work(tmp_path / "work"), out, force=True)
    assert (out / "main.c").read_text() == "mine" and (out / "a.c").read_text() == "new"
    assert json.loads((out / "controller.json").read_text())[emit.SHARED_KEY] is True
    assert not emit.is_codegen_output(out)
    with pytest.raises(ValueError, match="not empty .* --force"):  # a run without --force would delete main.c
        emit.check_out(out)


@pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None, reason="gcc/make not installed")
def test_codegen_lqr_into_an_earlier_mpc_folder_leaves_no_mpc_file(here):
    """The reported case: ``codegen --controller lqr --out codegen/mpc`` kept 6 MPC files."""
    prev = _codegen_work(here / "codegen" / "mpc", ("traydesign_qp.c", "traydesign_daqp_alloc.c", "LICENSE.daqp",
                                                     "daqp/api.h", "daqp/obj/daqp.o", "stale_notes.md"))
    r = run_cli(["codegen", "--controller", "lqr", "--out", "codegen/mpc", "--verify", "10", "--no-bench", "--json"])
    assert r.rc == 0, r.err
    res = json.loads(r.out)
    have = {str(p.relative_to(prev)) for p in prev.rglob("*") if p.is_file()}
    assert set(res["files"]) <= have
    built = have - set(res["files"])  # what make left: objects, libraries, programs
    assert all(n.endswith((".o", ".so", ".a")) or n.startswith("traydesign_ctrl_") for n in built), built
    assert not have & {"traydesign_qp.c", "traydesign_daqp_alloc.c", "LICENSE.daqp", "stale_notes.md"}
    assert not (prev / "daqp").exists() and sorted(p.name for p in (here / "codegen").iterdir()) == ["mpc"]


def test_codegen_help_states_the_folder_rule():
    r = run_cli(["codegen", "--help"])
    text = " ".join(r.out.split())
    assert "replaced as a whole" in text and "--force" in text and "controller.json" in text


# --------------------------------------------------------------------------- label-coco: read with bounded memory
def _json_depth(v) -> int:
    """Reference: nesting depth of a parsed JSON value (arrays and objects count one each)."""
    if isinstance(v, list):
        return 1 + max((_json_depth(x) for x in v), default=0)
    if isinstance(v, dict):
        return 1 + max((_json_depth(x) for x in v.values()), default=0)
    return 0


TRICKY = st.text(alphabet='[]{}"\\ab\u00e9\u2028', max_size=8)
JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers() | TRICKY,
                           lambda kids: st.lists(kids, max_size=4) | st.dictionaries(TRICKY, kids, max_size=4),
                           max_leaves=30)


@settings(max_examples=300, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(value=JSON_VALUES, ascii_only=st.booleans(), chunk=st.sampled_from([1, 2, 3, 7, 1 << 22]))
def test_nesting_depth_of_the_bytes_equals_the_parsed_depth(value, ascii_only, chunk):
    """Two independent paths: the byte scan (brackets and escapes inside strings, chunk seams)
    and the depth of what json.loads returns."""
    data = json.dumps(value, ensure_ascii=ascii_only).encode()
    depth, at = coco.nesting_depth(data, chunk=chunk)
    assert depth == _json_depth(value) and at is None
    if depth >= 1:
        deepest, at = coco.nesting_depth(data, depth - 1, chunk=chunk)
        assert at is not None and data[at:at + 1] in (b"[", b"{")
        assert coco.nesting_depth(data[:at])[0] == depth - 1  # the first bracket that goes too deep


@pytest.mark.parametrize("content", [b"[" * 100_000, b'{"a":' * 50_000, b'{"images": [], "annotations": ' + b"[" * 40])
def test_deeply_nested_coco_is_a_one_line_error(here, content):
    (here / "deep.json").write_bytes(content)
    r = run_cli(["waiter", "label-coco", "--annotations", "deep.json", "--out", "ds"])
    assert_one_line_error(r, "annotations:", "deep.json", "nests deeper than the limit of 32 levels")
    assert not (here / "ds").exists()


def test_an_annotation_file_above_the_size_cap_is_refused_without_reading_it(here):
    with open(here / "huge.json", "wb") as fh:  # sparse: no disk or memory used
        fh.truncate(coco.MAX_FILE_BYTES + 1)
    r = run_cli(["waiter", "label-coco", "--annotations", "huge.json", "--out", "ds"])
    assert_one_line_error(r, "annotations:", "huge.json", "above the limit of 268,435,456 bytes", "238 MB")
    assert coco.MAX_FILE_BYTES <= 256 * 2 ** 20 and not (here / "ds").exists()


def test_annotations_must_be_a_regular_file(specials):
    for name in ("fifo", "link-fifo", "sock", "folder"):  # a FIFO without a writer would block a plain open
        r = run_cli(["waiter", "label-coco", "--annotations", name, "--out", "ds"])
        assert_one_line_error(r, "annotations:", name, "not a regular file")
    assert not (specials / "ds").exists()


def test_the_help_states_the_limits_the_loader_applies():
    r = run_cli(["waiter", "label-coco", "--help"])
    text = " ".join(r.out.split())
    assert f"at most {coco.MAX_FILE.value / 2 ** 20:g} MiB" in text
    assert f"nested at most {coco.MAX_DEPTH.text()} deep" in text
    assert "replaced as a whole" in text and "first line" in text


# --------------------------------------------------------------------------- label-coco: check all, then write
KP = [0.0] * 51
KP[1], KP[2], KP[28], KP[29] = 40.0, 2.0, 20.0, 2.0  # nose at y 40, left wrist at y 20: hand-up
POLY = [[10, 10, 60, 10, 60, 60]]


def _ann(image_id=1, **kw):
    return {"image_id": image_id, "iscrowd": 0, "segmentation": POLY, "keypoints": KP, **kw}


def _images(*names):
    return [{"id": i + 1, "file_name": n, "width": 100, "height": 100} for i, n in enumerate(names)]


def _write_coco(path: Path, images, anns) -> Path:
    path.write_text(json.dumps({"images": images, "annotations": anns}))
    return path


@pytest.mark.parametrize("images, anns, field", [
    (_images("a.jpg", "x" * 300 + ".jpg"), [_ann()], "images[1].file_name: the name"),
    (_images("a.jpg", "x" * 252 + ".j"), [_ann()], "images[1].file_name: its label file"),
    (_images("a\x00b.jpg"), [], "images[0].file_name: holds a NUL byte"),
    (_images("\ud800.jpg"), [], "images[0].file_name: not valid Unicode"),
    (_images("/etc/passwd.jpg"), [], "images[0].file_name: must be a file name or a relative path"),
    (_images("../../up.jpg"), [], "images[0].file_name: must be a file name or a relative path"),
    (_images("a//b.jpg"), [], "images[0].file_name"),
    ([{"id": 1, "file_name": 7, "width": 1, "height": 1}], [], "images[0].file_name: must be a string"),
    (_images("a.jpg"), [_ann(iscrowd=0.5)], "annotations[0].iscrowd"),
    (_images("a.jpg"), [_ann(segmentation=5, iscrowd=1)], "annotations[0].segmentation"),
    (_images("a.jpg"), [_ann(iscrowd=1, keypoints=[1, 2])], "annotations[0].keypoints"),
    (_images("a.jpg"), [_ann(keypoints=[*KP[:2], 3, *KP[3:]])], "annotations[0].keypoints[2]: a visibility flag"),
    (_images("a.jpg"), [_ann(), _ann(segmentation=[[0, 0, 1, 0, 1, "y"]])], "annotations[1].segmentation[0][5]"),
    (_images("a.jpg"), [_ann(), "not an object"], "annotations[1]: must be an object"),
])
def test_every_field_is_checked_before_anything_is_written(here, images, anns, field):
    """A bad field anywhere (the 300-byte name of a later image, a NUL) is named with its index
    and nothing is written: no label file, no empty labels/ folder."""
    f = _write_coco(here / "ann.json", images, anns)
    r = run_cli(["waiter", "label-coco", "--annotations", f, "--out", "ds"])
    assert_one_line_error(r, field)
    assert not (here / "ds").exists() and sorted(p.name for p in here.iterdir()) == ["ann.json"]


def test_a_rerun_replaces_the_labels_as_a_whole_and_keeps_the_images(here):
    big = _write_coco(here / "big.json", _images(*(f"im{i}.jpg" for i in range(30))), [_ann()])
    assert run_cli(["waiter", "label-coco", "--annotations", big, "--out", "ds"]).rc == 0
    assert len(list((here / "ds" / "labels").iterdir())) == 30
    _fill(here / "ds", {"images/im0.jpg": "pixels", "notes.txt": "mine"})
    small = _write_coco(here / "small.json", _images("new.jpg", "sub/other.jpg"), [_ann()])
    r = run_cli(["waiter", "label-coco", "--annotations", small, "--out", "ds", "--json"])
    assert r.rc == 0 and json.loads(r.out)["files"] == 2
    assert sorted(p.name for p in (here / "ds" / "labels").iterdir()) == ["new.txt", "other.txt"]
    assert (here / "ds" / "images" / "im0.jpg").read_text() == "pixels" and (here / "ds" / "notes.txt").exists()
    assert sorted(p.name for p in (here / "ds").iterdir()) == [coco.YAML_NAME, "images", "labels", "notes.txt"]
    # a failing run leaves the earlier labels as they were
    before = _tree(here / "ds")
    bad = _write_coco(here / "bad.json", _images("a.jpg", "b\x00.jpg"), [])
    assert_one_line_error(run_cli(["waiter", "label-coco", "--annotations", bad, "--out", "ds"]), "images[1]")
    assert _tree(here / "ds") == before


def test_labels_or_a_yaml_label_coco_did_not_write_are_refused(here):
    f = _write_coco(here / "ann.json", _images("a.jpg"), [_ann()])
    _fill(here / "theirs", {"labels/cat.txt": "0 0.1 0.1 0.2 0.2 0.3 0.1"})
    _fill(here / "yaml", {coco.YAML_NAME: "path: /data\nnames:\n  0: cat\n"})
    before = _tree(here)
    r = run_cli(["waiter", "label-coco", "--annotations", f, "--out", "theirs"])
    assert_one_line_error(r, "out:", "labels is not empty and was not written by this command", coco.YAML_NAME)
    r = run_cli(["waiter", "label-coco", "--annotations", f, "--out", "yaml"])
    assert_one_line_error(r, "out:", f"{coco.YAML_NAME} was not written by label-coco")
    assert _tree(here) == before
    # an empty labels/ folder (or one label-coco wrote) is fine
    (here / "empty" / "labels").mkdir(parents=True)
    assert run_cli(["waiter", "label-coco", "--annotations", f, "--out", "empty"]).rc == 0
    assert (here / "empty" / coco.YAML_NAME).read_text().splitlines()[0] == coco.HEADER


def test_label_coco_output_folder_checks(specials):
    f = _write_coco(specials / "ann.json", _images("a.jpg"), [_ann()])
    (specials / "ds").mkdir()
    os.mkfifo(specials / "ds" / coco.YAML_NAME)
    (specials / "ds2").mkdir()
    (specials / "ds2" / "labels").write_text("a file")
    before = _tree(specials)
    assert_one_line_error(run_cli(["waiter", "label-coco", "--annotations", f, "--out", "ds"]), "out:", "FIFO")
    assert_one_line_error(run_cli(["waiter", "label-coco", "--annotations", f, "--out", "ds2"]), "out:",
                          "labels is a file, expected a folder")
    assert_one_line_error(run_cli(["waiter", "label-coco", "--annotations", f, "--out", "fifo"]), "out:", "fifo")
    assert _tree(specials) == before


# --------------------------------------------------------------------------- demo waiter --animate
@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_animate_checks_the_camera_still_before_any_work(here, kind):
    (here / "x-camera.png").mkdir() if kind == "folder" else os.mkfifo(here / "x-camera.png")
    before = _tree(here)
    r = run_cli(["demo", "waiter", "--animate", "x.gif", "--duration", "1", "--no-progress"])
    assert_one_line_error(r, "animate:", "x-camera.png")
    assert r.out == "" and _tree(here) == before  # no x.gif


def test_write_pictures_writes_neither_when_one_is_refused_after_rendering(here, monkeypatch):
    from traydesign.waiter import animate

    monkeypatch.setattr(animate, "animation_bytes", lambda res, suffix: b"GIF89a")

    def still(res):  # the still's place is taken while the pictures are rendered
        os.mkfifo(here / "x-camera.png")
        return b"\x89PNG"

    monkeypatch.setattr(animate, "camera_still_bytes", still)
    with pytest.raises(ValueError, match="animate: x-camera.png is a FIFO"):
        animate.write_pictures(None, "x.gif")
    assert sorted(p.name for p in here.iterdir()) == ["x-camera.png"]
    monkeypatch.setattr(animate, "camera_still_bytes", lambda res: b"\x89PNG")
    (here / "x-camera.png").unlink()
    assert animate.write_pictures(None, "x.gif") == (Path("x.gif"), Path("x-camera.png"))
    assert (here / "x.gif").read_bytes() == b"GIF89a" and (here / "x-camera.png").read_bytes() == b"\x89PNG"
    assert animate.still_path("run/a.mp4") == Path("run/a-camera.png")
