"""DexYCB (NVIDIA's multi-camera hand-object grasps, read as ``NVlabs/dex-ycb-toolkit``
lays out its copy).

The copy's root holds ``calibration/``, ``models/`` and one folder per subject, each holding
its sequences::

    ROOT/calibration/extrinsics_NAME/extrinsics.yml    extrinsics: {SERIAL: [12 numbers]},
                                                       master: SERIAL
    ROOT/models/YCB_NAME/textured_simple.obj           each object's mesh
    ROOT/SUBJECT/SEQUENCE/meta.yml                     serials, num_frames, extrinsics (NAME),
                                                       ycb_ids, ycb_grasp_ind, mano_sides
    ROOT/SUBJECT/SEQUENCE/SERIAL/labels_FFFFFF.npz     per camera and frame (from 000000):
        pose_y    (objects, 3, 4)  [R | t] of each of ycb_ids' objects, camera frame
        pose_m    (hands, 51)      MANO: [0:3] the global axis-angle, [3:48] the PCA pose,
                                   [48:51] the translation, camera frame
        joint_3d  (hands, 21, 3)   the joints in the camera frame (metres), 0 the wrist

The extrinsics' 12 numbers are the row-major 3 × 4 ``[R | t]`` taking a camera's points to
the world (the toolkit's ``sequence_loader.py`` deprojects its depth with ``R p + t``); the
world is the master camera's frame. Poses of the camera used (``options.camera``, a serial;
default the first of the sorted serials) are mapped by its extrinsics, so that
``T_world_wrist`` has the rotation ``R_world_camera · exp(pose_m[0:3])`` and the position
``T_world_camera · joint_3d[0]``, and ``T_world_object = T_world_camera · pose_y``.

Frames are at 30 fps, ``timestamps = frame / 30``. The toolkit's README marks a hand not
visible (or not annotated) with ``pose_m`` all 0 and ``joint_3d`` all -1, and its
``visualize_pose.py`` skips an object whose ``pose_y`` is all 0: such frames are invalid.
The grasped object is ``ycb_ids[ycb_grasp_ind]``, named as YCB names it (the toolkit's
``dex_ycb.py`` table); the hand's side is ``mano_sides``.

The YAML files are read by a small reader of the subset they use (block and flow mappings
and sequences, quoted and plain scalars, tags such as ``!!python/tuple`` ignored), so that
no YAML package is needed.
"""

from __future__ import annotations

import json
import logging
import re
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from demo2robot.datasets.base import (
    BoolArray,
    FloatArray,
    HandObjectSequence,
    ImportOptions,
    finite_rows,
    poses,
)
from demo2robot.errors import InputError
from demo2robot.se3 import SE3, so3_exp

log = logging.getLogger(__name__)

FPS = 30.0

#: YCB object ids (meta.yml's ycb_ids) and their names
YCB_CLASSES = {
    1: "002_master_chef_can",
    2: "003_cracker_box",
    3: "004_sugar_box",
    4: "005_tomato_soup_can",
    5: "006_mustard_bottle",
    6: "007_tuna_fish_can",
    7: "008_pudding_box",
    8: "009_gelatin_box",
    9: "010_potted_meat_can",
    10: "011_banana",
    11: "019_pitcher_base",
    12: "021_bleach_cleanser",
    13: "024_bowl",
    14: "025_mug",
    15: "035_power_drill",
    16: "036_wood_block",
    17: "037_scissors",
    18: "040_large_marker",
    19: "051_large_clamp",
    20: "052_extra_large_clamp",
    21: "061_foam_brick",
}

#: how far a 3 × 3 block may be from a rotation (float32 data) before it is refused
_ROTATION_TOLERANCE = 1e-3


def read(path: Path, options: ImportOptions) -> Iterator[HandObjectSequence]:
    """The sequences of a DexYCB copy: ``path`` its root, a subject's folder or a sequence.

    Yields one record per sequence and hand (DexYCB has one hand a sequence), leaving out
    (with a warning) a hand or object the camera sees in fewer than two frames.

    Raises
    ------
    InputError
        Naming the file: no sequence, a missing or malformed file, a camera not among the
        sequence's serials.
    """
    for folder in _sequence_folders(Path(path)):
        yield from _read_sequence(folder, options)


def _sequence_folders(path: Path) -> list[Path]:
    if not path.is_dir():
        raise InputError("a DexYCB copy is a folder (its root, a subject, a sequence)", path)
    if (path / "meta.yml").is_file():
        return [path]
    found = sorted({m.parent for m in (*path.glob("*/meta.yml"), *path.glob("*/*/meta.yml"))})
    if not found:
        raise InputError("no DexYCB sequence here (a folder with meta.yml)", path)
    return found


def _dataset_root(sequence: Path) -> Path:
    for folder in (sequence.parent.parent, sequence.parent, sequence):
        if (folder / "calibration").is_dir():
            return folder
    raise InputError(
        "no calibration/ folder beside the subject's folder (the DexYCB root)", sequence
    )


# -- meta.yml ---------------------------------------------------------------------------------


def _get(meta: dict[str, Any], key: str, path: Path) -> Any:
    if key not in meta:
        raise InputError(f"no '{key}'", path)
    return meta[key]


def _int(value: Any, key: str, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"'{key}' is not an integer", path)
    return value


def _list(value: Any, key: str, path: Path) -> list[Any]:
    if isinstance(value, (str, int, float)) and not isinstance(value, bool):
        return [value]
    if not isinstance(value, list) or not value:
        raise InputError(f"'{key}' is not a list", path)
    return value


def _camera_serials(meta: dict[str, Any], sequence: Path, meta_path: Path) -> list[str]:
    if "serials" in meta:
        return sorted(str(s) for s in _list(meta["serials"], "serials", meta_path))
    found = sorted(p.name for p in sequence.iterdir() if p.is_dir() and p.name.isdigit())
    if not found:
        raise InputError("no 'serials' and no camera folders", meta_path)
    return found


def _nearest_rotations(R: FloatArray) -> tuple[FloatArray, BoolArray]:
    """The rotations nearest to 3 × 3 blocks (n, 3, 3) (float32 data are off by ~1e-7), and
    which blocks are no rotation (farther than 1e-3, or a reflection)."""
    U, _, Vt = np.linalg.svd(R)
    nearest = U @ Vt
    off = np.abs(R - nearest).max(axis=(1, 2)) if len(R) else np.zeros(0)
    bad = (np.linalg.det(nearest) < 0.0) | (off > _ROTATION_TOLERANCE)
    return nearest, np.asarray(bad, dtype=bool)


def _extrinsics(
    root: Path, meta: dict[str, Any], camera: str, meta_path: Path
) -> tuple[SE3, str | None]:
    """T_world_camera of ``camera``, and the master camera (whose frame is the world)."""
    name = str(_get(meta, "extrinsics", meta_path))
    path = root / "calibration" / f"extrinsics_{name}" / "extrinsics.yml"
    data = load_yaml(path)
    table = data.get("extrinsics") if isinstance(data, dict) else None
    if not isinstance(table, dict):
        raise InputError("no 'extrinsics' mapping (serial -> 12 numbers)", path)
    if camera not in table:
        raise InputError(f"no extrinsics of camera {camera}", path)
    try:
        M = np.asarray(table[camera], dtype=np.float64).reshape(1, 3, 4)
    except (TypeError, ValueError):
        raise InputError(f"camera {camera}'s extrinsics are not 12 numbers", path) from None
    R, bad = _nearest_rotations(M[:, :, :3])
    if not np.isfinite(M).all() or bad.any():
        raise InputError(f"camera {camera}'s extrinsics are not a rotation and translation", path)
    master = data.get("master")
    return poses(R, M[:, :, 3]), None if master is None else str(master)


# -- labels -----------------------------------------------------------------------------------


def _label(path: Path, objects: int, hands: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """pose_y (objects, 3, 4), pose_m (hands, 51), joint_3d (hands, 21, 3) of one frame."""
    if not path.is_file():
        raise InputError("no such file (a frame's labels)", path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {
                k: np.asarray(npz[k], dtype=np.float64) for k in ("pose_y", "pose_m", "joint_3d")
            }
    except KeyError as exc:
        raise InputError(f"no array {exc}", path) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"not an NPZ file ({exc})", path) from None
    shapes = {"pose_y": (objects, 3, 4), "pose_m": (hands, 51), "joint_3d": (hands, 21, 3)}
    for key, shape in shapes.items():
        a = arrays[key]
        if a.size != int(np.prod(shape)):
            raise InputError(f"'{key}' has shape {a.shape}, not {shape}", path)
        arrays[key] = a.reshape(shape)
    return arrays["pose_y"], arrays["pose_m"], arrays["joint_3d"]


def _read_sequence(sequence: Path, options: ImportOptions) -> Iterator[HandObjectSequence]:
    meta_path = sequence / "meta.yml"
    meta = load_yaml(meta_path)
    if not isinstance(meta, dict):
        raise InputError("not a mapping of keys", meta_path)
    n = _int(_get(meta, "num_frames", meta_path), "num_frames", meta_path)
    if n < 1:
        raise InputError(f"num_frames {n} is not positive", meta_path)
    ycb_ids = [
        _int(v, "ycb_ids", meta_path)
        for v in _list(_get(meta, "ycb_ids", meta_path), "ycb_ids", meta_path)
    ]
    grasp = _int(_get(meta, "ycb_grasp_ind", meta_path), "ycb_grasp_ind", meta_path)
    if not 0 <= grasp < len(ycb_ids):
        raise InputError(f"ycb_grasp_ind {grasp} is not an index of ycb_ids {ycb_ids}", meta_path)
    if ycb_ids[grasp] not in YCB_CLASSES:
        raise InputError(f"{ycb_ids[grasp]} is not a YCB object id of DexYCB (1-21)", meta_path)
    sides = [str(s) for s in _list(_get(meta, "mano_sides", meta_path), "mano_sides", meta_path)]
    if any(s not in ("right", "left") for s in sides):
        raise InputError(f"mano_sides {sides} are not 'right'/'left'", meta_path)
    serials = _camera_serials(meta, sequence, meta_path)
    camera = options.camera if options.camera is not None else serials[0]
    if camera not in serials:
        raise InputError(f"camera {camera} is not one of {', '.join(serials)}", meta_path)
    root = _dataset_root(sequence)
    T_world_camera, master = _extrinsics(root, meta, camera, meta_path)

    pose_y = np.zeros((n, len(ycb_ids), 3, 4))
    pose_m = np.zeros((n, len(sides), 51))
    joint_3d = np.zeros((n, len(sides), 21, 3))
    for f in range(n):
        path = sequence / camera / f"labels_{f:06d}.npz"
        pose_y[f], pose_m[f], joint_3d[f] = _label(path, len(ycb_ids), len(sides))

    name = YCB_CLASSES[ycb_ids[grasp]]
    obj = pose_y[:, grasp]
    obj_valid = finite_rows(obj) & np.any(obj != 0.0, axis=(1, 2))
    blocks = np.where(obj_valid[:, None, None], obj, np.eye(3, 4))
    R, bad = _nearest_rotations(blocks[:, :, :3])
    if bad.any():
        f = int(np.argmax(bad))
        raise InputError(
            f"pose_y[{grasp}] is not a rotation and translation [R | t]",
            sequence / camera / f"labels_{f:06d}.npz",
        )
    object_poses = T_world_camera @ poses(R, blocks[:, :, 3])
    mesh = root / "models" / name / "textured_simple.obj"
    frames = np.arange(n, dtype=np.int64)
    for h, side in enumerate(sides):
        m, j = pose_m[:, h], joint_3d[:, h]
        valid: BoolArray = (
            finite_rows(m, j) & np.any(m != 0.0, axis=1) & np.any(j != -1.0, axis=(1, 2))
        )
        if np.count_nonzero(valid) < 2 or np.count_nonzero(obj_valid) < 2:
            log.warning(
                "%s: camera %s sees the %s hand or %s in fewer than two frames; left out",
                sequence,
                camera,
                side,
                name,
            )
            continue
        rotvec = np.where(valid[:, None], m[:, 0:3], 0.0)
        wrist = np.where(valid[:, None], j[:, 0], 0.0)
        hand_poses = T_world_camera @ poses(so3_exp(rotvec), wrist)
        yield HandObjectSequence(
            dataset="dexycb",
            sequence=f"{sequence.parent.name}/{sequence.name}",
            hand=side,
            object_name=name,
            frames=frames,
            timestamps=frames / FPS,
            hand_poses=hand_poses,
            object_poses=object_poses,
            hand_valid=valid,
            object_valid=obj_valid,
            camera=camera,
            mesh=mesh if mesh.is_file() else None,
            extra={
                "ycb_id": ycb_ids[grasp],
                "extrinsics": str(meta["extrinsics"]),
                "world": f"camera {master}" if master else "extrinsics",
            },
        )


# -- YAML -------------------------------------------------------------------------------------


def load_yaml(path: Path) -> Any:
    """The value of a YAML file of the subset DexYCB's files use.

    Mapping keys are strings (as written, quotes removed); plain scalars become ``int``,
    ``float``, ``bool``, ``None`` or ``str`` as YAML reads them; tags are ignored.

    Raises
    ------
    InputError
        If the file cannot be read or holds YAML outside that subset.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read file: {exc}", path) from None
    return _Yaml(text, path).document()


_INT = re.compile(r"[-+]?[0-9]+")
_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")
_SPECIAL = {
    "": None,
    "~": None,
    "null": None,
    "Null": None,
    "NULL": None,
    "true": True,
    "True": True,
    "TRUE": True,
    "false": False,
    "False": False,
    "FALSE": False,
    ".inf": float("inf"),
    "+.inf": float("inf"),
    "-.inf": float("-inf"),
    ".nan": float("nan"),
    ".NaN": float("nan"),
}


def _plain(text: str) -> Any:
    s = text.strip()
    if s in _SPECIAL:
        return _SPECIAL[s]
    if _INT.fullmatch(s):
        return int(s)
    if _FLOAT.fullmatch(s):
        return float(s)
    return s


def _opens_quote(text: str, i: int) -> bool:
    """Whether the quote at ``text[i]`` starts a quoted scalar (it does at a scalar's start,
    not inside a plain one such as ``it's``)."""
    before = text[:i].rstrip(" ")
    return not before or before[-1] in "[{,:-"


def _strip_comment(line: str) -> str:
    quote = ""
    escaped = False
    for i, c in enumerate(line):
        if quote:
            if escaped:
                escaped = False
            elif c == "\\" and quote == '"':
                escaped = True
            elif c == quote:
                quote = ""
        elif c in "'\"" and _opens_quote(line, i):
            quote = c
        elif c == "#" and (i == 0 or line[i - 1] in " \t"):
            return line[:i]
    return line


def _is_item(text: str) -> bool:
    return text == "-" or text.startswith("- ")


def _strip_tag(text: str) -> str:
    while text.startswith("!"):
        text = text.split(None, 1)[1] if " " in text else ""
    return text


def _spaces(text: str, i: int) -> int:
    """The index of the first character from ``i`` on that is not a space."""
    while i < len(text) and text[i] == " ":
        i += 1
    return i


class _Yaml:
    """A line-based reader of block YAML with flow collections inside."""

    def __init__(self, text: str, path: Path) -> None:
        self.path = path
        self.lines: list[tuple[int, str, int]] = []
        for lineno, raw in enumerate(text.splitlines(), 1):
            body = _strip_comment(raw).rstrip()
            stripped = body.lstrip(" ")
            if not stripped or stripped in ("---", "...") or stripped.startswith("%"):
                continue
            if stripped.startswith("\t"):
                self.fail("a tab in the indentation", lineno)
            self.lines.append((len(body) - len(stripped), stripped, lineno))
        self.i = 0

    def fail(self, what: str, line: int | None = None) -> None:
        if line is None and self.i < len(self.lines):
            line = self.lines[self.i][2]
        raise InputError(f"not YAML this reader understands ({what})", self.path, line)

    def document(self) -> Any:
        if not self.lines:
            return None
        value = self.block(self.lines[0][0])
        if self.i < len(self.lines):
            self.fail("unexpected indentation")
        return value

    def block(self, indent: int) -> Any:
        _, text, lineno = self.lines[self.i]
        if _is_item(text):
            return self.sequence(indent)
        if self.key(text, lineno) is not None:
            return self.mapping(indent)
        self.i += 1
        return self.inline(_strip_tag(text), lineno)

    def nested(self, indent: int, indentless: bool) -> Any:
        """The block value of a key or item whose line holds none (None if nothing follows)."""
        if self.i < len(self.lines):
            ind, text, _ = self.lines[self.i]
            if ind > indent:
                return self.block(ind)
            if indentless and ind == indent and _is_item(text):
                return self.sequence(ind)
        return None

    def sequence(self, indent: int) -> list[Any]:
        items: list[Any] = []
        while self.i < len(self.lines):
            ind, text, lineno = self.lines[self.i]
            if ind != indent or not _is_item(text):
                break
            after = text[1:]
            rest = _strip_tag(after.strip())
            self.i += 1
            if not rest:
                items.append(self.nested(indent, indentless=False))
            elif _is_item(rest) or self.key(rest, lineno) is not None:
                # "- key: value" starts a mapping, "- - value" a sequence, in the item
                column = indent + 1 + len(after) - len(after.lstrip(" "))
                self.i -= 1
                self.lines[self.i] = (column, rest, lineno)
                items.append(self.block(column))
            else:
                items.append(self.inline(rest, lineno))
        return items

    def mapping(self, indent: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        while self.i < len(self.lines):
            ind, text, lineno = self.lines[self.i]
            if ind != indent or _is_item(text):
                break
            split = self.key(text, lineno)
            if split is None:
                self.fail("expected 'key: value'", lineno)
                break  # pragma: no cover (fail raises)
            key, rest = split
            self.i += 1
            rest = _strip_tag(rest)
            out[key] = (
                self.nested(indent, indentless=True) if not rest else self.inline(rest, lineno)
            )
        return out

    def key(self, text: str, lineno: int) -> tuple[str, str] | None:
        """``(key, rest)`` of a ``key: value`` line, None if the line is no such pair."""
        if text[0] in "'\"":
            value, end = self.quoted(text, 0, lineno)
            tail = text[end:].lstrip(" ")
            if tail == ":" or tail.startswith(": "):
                return str(value), tail[1:].strip()
            return None
        if text[0] in "[{!&*|>":
            return None
        m = re.match(r"([^:]*?[^\s:]|[^\s:]):(?: |$)", text)
        if m is None:
            return None
        return m.group(1), text[m.end() :].strip()

    def inline(self, text: str, lineno: int) -> Any:
        if not text:
            return None
        if text[0] in "[{":
            buffer = text
            while not self.balanced(buffer, lineno):
                if self.i >= len(self.lines):
                    self.fail(f"an unclosed {text[0]}", lineno)
                buffer += " " + self.lines[self.i][1]
                self.i += 1
            value, end = self.flow(buffer, 0, lineno)
            if buffer[end:].strip():
                self.fail("text after a closing bracket", lineno)
            return value
        if text[0] in "'\"":
            value, end = self.quoted(text, 0, lineno)
            if text[end:].strip():
                self.fail("text after a quoted string", lineno)
            return value
        if text[0] in "&*|>":
            self.fail("anchors, aliases and block scalars", lineno)
        return _plain(text)

    def balanced(self, text: str, lineno: int) -> bool:
        depth, i = 0, 0
        while i < len(text):
            c = text[i]
            if c in "'\"" and _opens_quote(text, i):
                _, i = self.quoted(text, i, lineno)
                continue
            depth += c in "[{"
            depth -= c in "]}"
            i += 1
        return depth <= 0

    def quoted(self, text: str, start: int, lineno: int) -> tuple[str, int]:
        q = text[start]
        i = start + 1
        while i < len(text):
            if q == "'" and text[i] == "'":
                if text[i + 1 : i + 2] == "'":
                    i += 2
                    continue
                return text[start + 1 : i].replace("''", "'"), i + 1
            if q == '"' and text[i] == "\\":
                i += 2
                continue
            if q == '"' and text[i] == '"':
                try:
                    return str(json.loads(text[start : i + 1])), i + 1
                except json.JSONDecodeError:
                    self.fail("an escape in a double-quoted string", lineno)
            i += 1
        self.fail("an unclosed quoted string", lineno)
        raise AssertionError  # pragma: no cover (fail raises)

    def flow(self, text: str, i: int, lineno: int) -> tuple[Any, int]:
        """The flow node at ``text[i:]`` and the index after it."""
        i = _spaces(text, i)
        if text.startswith("!", i):
            while i < len(text) and text[i] != " ":
                i += 1
            return self.flow(text, i, lineno)
        if i >= len(text):
            self.fail("a missing value", lineno)
        c = text[i]
        if c in "'\"":
            return self.quoted(text, i, lineno)
        if c == "[":
            items: list[Any] = []
            i += 1
            while True:
                i = _spaces(text, i)
                if text.startswith("]", i):
                    return items, i + 1
                value, i = self.flow(text, i, lineno)
                items.append(value)
                i = self.after_item(text, i, "]", lineno)
        if c == "{":
            out: dict[str, Any] = {}
            i += 1
            while True:
                i = _spaces(text, i)
                if text.startswith("}", i):
                    return out, i + 1
                key, i = self.flow_scalar(text, i, lineno, ":,}")
                i = _spaces(text, i)
                item: Any = None
                if text.startswith(":", i):
                    item, i = self.flow(text, i + 1, lineno)
                out[str(key)] = item
                i = self.after_item(text, i, "}", lineno)
        return self.flow_scalar(text, i, lineno, ",]}")

    def after_item(self, text: str, i: int, close: str, lineno: int) -> int:
        """The index after the spaces and the ``,`` that follow an item of a flow collection,
        or of its ``close`` (left to be read)."""
        i = _spaces(text, i)
        if text.startswith(",", i):
            return i + 1
        if not text.startswith(close, i):
            self.fail(f"expected ',' or '{close}'", lineno)
        return i

    def flow_scalar(self, text: str, i: int, lineno: int, stops: str) -> tuple[Any, int]:
        if i >= len(text):
            self.fail("an unclosed bracket", lineno)
        if text[i] in "'\"":
            return self.quoted(text, i, lineno)
        start = i
        while i < len(text) and text[i] not in stops:
            i += 1
        raw = text[start:i]
        if ":" in stops:  # a key: as written
            return raw.strip(), i
        return _plain(raw), i
