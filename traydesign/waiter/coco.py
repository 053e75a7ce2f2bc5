"""Hand-up / hand-down segmentation labels from COCO-Pose (paper Sec. V-B's data preparation).

For each person instance of a COCO keypoints file (``person_keypoints_*.json``): the head height
is the mean image y of the nose, eye and ear keypoints with visibility ``v > 0``; the instance is
*hand-up* (class 1) if either wrist with ``v > 0`` is above it (smaller image y), else *hand-down*
(class 0).  Instances without a head keypoint, and crowd instances (``iscrowd`` or an RLE
segmentation), are skipped and counted.  Output, for a YOLO segmentation model::

    OUT/labels/<stem>.txt      one per image: "class x1 y1 x2 y2 ..." per instance, the polygon
                               normalised by the image width and height (clipped to [0, 1])
    OUT/hand_gesture.yaml      the dataset file naming the two classes (images go in OUT/images)

An instance drawn as several polygons (occlusion) keeps its largest one.

The file is read with bounded memory: at most :data:`MAX_FILE` bytes, a regular file, nested at
most :data:`MAX_DEPTH` deep (checked on the bytes before parsing).  Every field of every image
and annotation is checked before anything is written (errors name the field and its index).
``OUT/labels`` belongs to this command: it is built in a scratch folder beside it and swapped in
as a whole (:func:`traydesign.io.replace_folder`), so a re-run leaves no label of an earlier run
and a failure leaves the earlier labels as they were.  Anything else in ``OUT`` (the images) is
left alone; an ``OUT/labels`` or ``OUT/hand_gesture.yaml`` that label-coco did not write (the
YAML's first line, :data:`HEADER`, says it did) is refused.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from .. import limits
from ..params import parse_json
from ..io import NAME_MAX, atomic_write_text, check_owned_folder, check_writable, read_regular, replace_folder
from .camera import CLASSES

#: COCO keypoint indices (the 17-point skeleton)
HEAD_KEYPOINTS = (0, 1, 2, 3, 4)  #: nose, left/right eye, left/right ear
WRIST_KEYPOINTS = (9, 10)  #: left/right wrist
N_KEYPOINTS = 17
VISIBILITY = (0, 1, 2)  #: COCO's keypoint flags: not labelled, labelled but occluded, visible
#: the largest annotation file read
MAX_FILE = limits.Limit(256 * 1024 ** 2, "bytes", "COCO train2017's person keypoints file is 238 MB; labelling "
                        "peaks at about 6.7 times the file's size in memory (measured: 484 MB for a synthetic 76 MB "
                        "COCO file), so this bounds the peak near 1.8 GB")
#: deepest nesting of the annotation JSON
MAX_DEPTH = limits.Limit(32, "levels", "a COCO file nests 5 deep (file, list, annotation, segmentation, polygon); "
                         "a deeper file is not COCO and would exhaust the parser's recursion")
MAX_FILE_BYTES = int(MAX_FILE.value)
YAML_NAME = "hand_gesture.yaml"
LABELS = "labels"  #: the folder of label files, owned by label-coco
#: first line of the dataset YAML: marks an output folder as label-coco's
HEADER = "# hand-up / hand-down person segmentation from COCO-Pose (traydesign waiter label-coco)"
_CHUNK = 1 << 22  #: bytes scanned at a time by :func:`nesting_depth`


def classify(keypoints: list[float]) -> int | None:
    """1 (hand-up), 0 (hand-down) or None (no visible head keypoint) for a flat COCO keypoint
    list ``[x, y, v] * 17`` (image pixels; y down)."""
    head = [keypoints[3 * i + 1] for i in HEAD_KEYPOINTS if keypoints[3 * i + 2] > 0]
    if not head:
        return None
    h_head = sum(head) / len(head)
    return int(any(keypoints[3 * i + 2] > 0 and keypoints[3 * i + 1] < h_head for i in WRIST_KEYPOINTS))


def polygon_area(xy: list[float]) -> float:
    """Area of the polygon ``[x1, y1, x2, y2, ...]`` (shoelace), px^2."""
    xs, ys = xy[0::2], xy[1::2]
    n = len(xs)
    return 0.5 * abs(sum(xs[i] * ys[(i + 1) % n] - xs[(i + 1) % n] * ys[i] for i in range(n)))


# --------------------------------------------------------------------------- reading
def nesting_depth(data: bytes, limit: int | None = None, chunk: int = _CHUNK) -> tuple[int, int | None]:
    """Deepest nesting of ``[``/``{`` outside JSON strings in ``data`` (UTF-8 JSON text), and the
    byte offset where it first exceeds ``limit`` (None if it does not, or without ``limit``).

    Vectorised over ``chunk`` bytes at a time (memory about ten times that, whatever the file); an
    escaped character (``\\"``, ``\\\\``) is blanked out first so that only real quotes open and
    close strings.  On text that is not JSON the count may differ from a parser's, but never on
    the valid prefix a parser reads before it fails."""
    if b"\\" in data:
        import re

        data = re.sub(rb"\\.", b"__", data, flags=re.S)  # same length: offsets stay true
    buf = np.frombuffer(data, np.uint8)
    depth, deepest, in_string = 0, 0, False
    for start in range(0, len(buf), chunk):
        c = buf[start:start + chunk]
        quotes = np.flatnonzero(c == ord('"'))
        opens = (c == ord("[")) | (c == ord("{"))
        pos = np.flatnonzero(opens | (c == ord("]")) | (c == ord("}")))
        if pos.size:
            outside = (np.searchsorted(quotes, pos) + in_string) % 2 == 0  # quotes before each bracket
            pos = pos[outside]
            d = depth + np.cumsum(np.where(opens[pos], 1, -1))
            if d.size:
                if limit is not None and d.max() > limit:
                    return int(d.max()), start + int(pos[int(np.argmax(d > limit))])
                deepest, depth = max(deepest, int(d.max())), int(d[-1])
        in_string ^= bool(quotes.size % 2)
    return deepest, None


def read_annotations(path: str | Path) -> Any:
    """The parsed COCO file ``path``, read with bounded memory (:data:`MAX_FILE`, :data:`MAX_DEPTH`,
    a regular file, UTF-8); ``ValueError`` naming ``annotations`` and the file."""
    data = read_regular("annotations", path, MAX_FILE_BYTES, MAX_FILE.why.split(";")[0])
    depth, at = nesting_depth(data, int(MAX_DEPTH.value))
    if at is not None:
        raise ValueError(f"annotations: {path} nests deeper than the limit of {MAX_DEPTH.text()} (byte {at:,}; "
                         f"{MAX_DEPTH.why.split(';')[0]})")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"annotations: {path} is not UTF-8 text (byte {exc.start:,})") from None
    del data
    return parse_json(text, f"annotations: {path}")


# --------------------------------------------------------------------------- checking
def _finite(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name}: must be a finite number, got {_show(v)}")
    return float(v)


def _id(name: str, v: Any) -> int | str:
    if isinstance(v, bool) or not isinstance(v, (int, str)):
        raise ValueError(f"{name}: must be an integer or a string, got {_show(v)}")
    return v


def _show(v: Any) -> str:
    """``v`` for an error line: its repr, cut to 60 characters."""
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _field(d: dict, key: str, name: str):
    if not isinstance(d, dict):
        raise ValueError(f"{name}: must be an object, got {type(d).__name__}")
    if key not in d:
        raise ValueError(f"{name}.{key}: missing")
    return d[key]


def label_stem(name: str, file_name: Any) -> str:
    """The label file's stem for an image's ``file_name`` (``name``: the field, for errors).

    A relative path with ``/`` (or ``\\``) between its parts is taken (the label is named after
    its last part); refused: not a string, a NUL or an unpaired surrogate, an absolute path, an
    empty, ``.`` or ``..`` part, a part longer than the file system's :data:`NAME_MAX` bytes, or
    a stem whose label file name would be."""
    if not isinstance(file_name, str):
        raise ValueError(f"{name}: must be a string, got {_show(file_name)}")
    if "\x00" in file_name:
        raise ValueError(f"{name}: holds a NUL byte: {_show(file_name)}")
    try:
        file_name.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(f"{name}: not valid Unicode (an unpaired surrogate): {_show(file_name)}") from None
    parts = file_name.replace("\\", "/").split("/")
    if file_name.startswith(("/", "\\")) or any(p in ("", ".", "..") for p in parts):
        raise ValueError(f"{name}: must be a file name or a relative path without empty, '.' or '..' parts, got "
                         f"{_show(file_name)}")
    for p in parts:
        if len(p.encode()) > NAME_MAX:
            raise ValueError(f"{name}: the name {_show(p[:24])}... is {len(p.encode())} bytes long, above the file "
                             f"system's limit of {NAME_MAX} bytes per name")
    stem = PurePosixPath(parts[-1]).stem
    if stem in ("", ".", ".."):
        raise ValueError(f"{name}: must be a file name, got {_show(file_name)}")
    if len(f"{stem}.txt".encode()) > NAME_MAX:
        raise ValueError(f"{name}: its label file {_show(stem[:24])}....txt would be {len(stem.encode()) + 4} "
                         f"bytes long, above the file system's limit of {NAME_MAX} bytes per name")
    return stem


def _keypoints(name: str, kp: Any) -> list[float]:
    if not isinstance(kp, list) or len(kp) != 3 * N_KEYPOINTS:
        raise ValueError(f"{name}: must be {3 * N_KEYPOINTS} numbers (x, y, v per keypoint)")
    kp = [_finite(f"{name}[{k}]", v) for k, v in enumerate(kp)]
    for k in range(2, len(kp), 3):
        if kp[k] not in VISIBILITY:
            raise ValueError(f"{name}[{k}]: a visibility flag is 0, 1 or 2, got {kp[k]:g}")
    return kp


def label(data: dict) -> tuple[dict[str, str], dict[str, int]]:
    """The label files (stem -> text) and the counts for a parsed COCO keypoints object.

    Counts: ``images``, ``instances`` (every annotation: ``hand_up + hand_down + skipped_no_head
    + skipped_crowd``), ``hand_up``, ``hand_down``, ``skipped_no_head``, ``skipped_crowd``.
    ``ValueError`` naming the field (``images[3].file_name``) on malformed input; every field is
    checked, of skipped instances too.
    """
    if not isinstance(data, dict):
        raise ValueError("annotations: the file must hold a JSON object")
    images = _field(data, "images", "annotations")
    anns = _field(data, "annotations", "annotations")
    if not isinstance(images, list):
        raise ValueError("images: must be a list")
    if not isinstance(anns, list):
        raise ValueError("annotations: must be a list")
    info: dict[Any, tuple[str, float, float]] = {}
    stems: set[str] = set()
    for i, im in enumerate(images):
        n = f"images[{i}]"
        iid = _id(f"{n}.id", _field(im, "id", n))
        stem = label_stem(f"{n}.file_name", _field(im, "file_name", n))
        w, h = (_finite(f"{n}.{k}", _field(im, k, n)) for k in ("width", "height"))
        if w <= 0 or h <= 0:
            raise ValueError(f"{n}.width: width and height must be positive, got {w:g} x {h:g}")
        if iid in info:
            raise ValueError(f"{n}.id: duplicate image id {_show(iid)}")
        if stem in stems:
            raise ValueError(f"{n}.file_name: two images would share the label file {stem}.txt")
        info[iid] = (stem, w, h)
        stems.add(stem)
    lines: dict[str, list[str]] = {stem: [] for stem, _, _ in info.values()}
    counts = {"images": len(info), "instances": 0, "hand_up": 0, "hand_down": 0, "skipped_no_head": 0,
              "skipped_crowd": 0}
    for j, a in enumerate(anns):
        n = f"annotations[{j}]"
        iid = _id(f"{n}.image_id", _field(a, "image_id", n))
        if iid not in info:
            raise ValueError(f"{n}.image_id: no image with id {_show(iid)}")
        seg = _field(a, "segmentation", n)
        if not isinstance(seg, (list, dict)):
            raise ValueError(f"{n}.segmentation: must be a list of polygons or an RLE object, got {_show(seg)}")
        crowd = a.get("iscrowd", 0)
        if crowd not in (0, 1, True, False) or isinstance(crowd, float):
            raise ValueError(f"{n}.iscrowd: must be 0 or 1, got {_show(crowd)}")
        counts["instances"] += 1
        if crowd or isinstance(seg, dict):
            if "keypoints" in a:
                _keypoints(f"{n}.keypoints", a["keypoints"])
            counts["skipped_crowd"] += 1
            continue
        kp = _keypoints(f"{n}.keypoints", _field(a, "keypoints", n))
        if not seg:
            raise ValueError(f"{n}.segmentation: must be a non-empty list of polygons (or an RLE object)")
        polys = []
        for k, poly in enumerate(seg):
            if not isinstance(poly, list) or len(poly) < 6 or len(poly) % 2:
                raise ValueError(f"{n}.segmentation[{k}]: a polygon is an even list of at least 6 numbers")
            polys.append([_finite(f"{n}.segmentation[{k}][{q}]", v) for q, v in enumerate(poly)])
        cls = classify(kp)
        if cls is None:
            counts["skipped_no_head"] += 1
            continue
        counts["hand_up" if cls else "hand_down"] += 1
        stem, w, h = info[iid]
        poly = max(polys, key=polygon_area)
        xy = [min(1.0, max(0.0, v / (w if q % 2 == 0 else h))) for q, v in enumerate(poly)]
        lines[stem].append(" ".join([str(cls)] + [f"{v:.6f}" for v in xy]))
    return {stem: "".join(ln + "\n" for ln in ls) for stem, ls in lines.items()}, counts


# --------------------------------------------------------------------------- writing
def dataset_yaml(out: Path) -> str:
    names = "".join(f"  {i}: {c}\n" for i, c in enumerate(CLASSES))
    return (f"{HEADER}\n"
            f"# put the images in images/ (labels/<stem>.txt belongs to images/<stem>.jpg)\n"
            f"path: {json.dumps(str(out.resolve()))}\ntrain: images\nval: images\nnames:\n{names}")


def is_label_output(out: str | Path) -> bool:
    """Whether ``out`` holds a dataset YAML label-coco wrote (its first line is :data:`HEADER`):
    then ``out/labels`` is label-coco's to replace."""
    try:
        with open(Path(out) / YAML_NAME, "rb") as fh:
            first = fh.readline(len(HEADER) + 2)
    except OSError:
        return False
    return first.rstrip(b"\r\n") == HEADER.encode()


_OURS = f"no {YAML_NAME} of traydesign waiter label-coco beside it"


def check_out(out_dir: str | Path) -> Path:
    """Refuse, before any work, an output folder label-coco cannot write: ``out`` must be a
    folder that can be written (new, or holding anything); ``out/labels`` new, empty or an
    earlier output (:func:`is_label_output`), as it is replaced as a whole; ``out/hand_gesture.yaml``
    new or label-coco's and a regular file.  ``ValueError`` naming ``out``."""
    out = check_writable("out", out_dir, folder=True)
    check_writable("out", out / YAML_NAME, folder=False)
    if os.path.lexists(out / YAML_NAME) and not is_label_output(out):
        raise ValueError(f"out: {out / YAML_NAME} was not written by label-coco (its first line is not "
                         f"{HEADER!r}); choose another folder")
    check_owned_folder("out", out / LABELS, lambda _: is_label_output(out), _OURS)
    return out


def write_labels(out_dir: str | Path, files: dict[str, str]) -> None:
    """Write the label files (stem -> text) and the dataset YAML into ``out_dir``: the labels
    into a scratch folder swapped in for ``out_dir/labels`` as a whole, the YAML atomically
    just before the swap."""
    out = check_out(out_dir)
    with replace_folder("out", out / LABELS, lambda _: is_label_output(out), _OURS) as new:
        for stem, text in files.items():
            try:
                with open(new / f"{stem}.txt", "x", encoding="utf-8") as fh:
                    fh.write(text)
            except FileExistsError:  # a file system that folds case: "A.jpg" and "a.jpg"
                raise ValueError(f"out: two images would share the label file {stem}.txt on this file "
                                 "system") from None
        atomic_write_text(out / YAML_NAME, dataset_yaml(out))


def label_coco(annotations: str | Path, out_dir: str | Path) -> dict[str, int]:
    """Read ``annotations`` (a COCO keypoints JSON file), write the labels and the dataset YAML
    into ``out_dir``; returns the counts plus ``files`` (label files written).

    The output folder is checked first, then the whole file is read and checked, and only then
    is anything written (:func:`write_labels`)."""
    check_out(out_dir)
    files, counts = label(read_annotations(annotations))
    write_labels(out_dir, files)
    return {**counts, "files": len(files)}
