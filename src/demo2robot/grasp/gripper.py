"""Parallel-gripper specs: the geometry of ``DESIGN.md`` in the TCP frame, read from TOML.

TCP frame: origin midway between the fingertip pads, +z the approach direction, ±y the closing
direction, x = y × z. Fully open, each finger is the box ``|x| <= finger_width/2``,
``|z| <= finger_length/2``, ``max_opening/2 <= |y| <= max_opening/2 + finger_thickness``; the
palm is a box behind the fingers (``z <= -finger_length/2``), centred on the z axis.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from demo2robot.errors import InputError
from demo2robot.io.tum import read_text
from demo2robot.se3 import SE3

FloatArray = NDArray[np.float64]

#: the preset used when none is named
DEFAULT_GRIPPER = "pr2"


@dataclass(frozen=True)
class GripperSpec:
    """A parallel gripper, fully open.

    Attributes
    ----------
    name : str
    max_opening : float
        Distance between the finger pads, metres.
    finger_length, finger_width, finger_thickness : float
        Finger box extents along z, x and y, metres.
    palm_size : tuple of float
        Palm box extents ``(x, y, z)``, metres.
    tcp_in_flange : SE3 or None
        ``T_flange_tcp``, for robots that command their flange rather than the TCP.
    """

    name: str
    max_opening: float
    finger_length: float
    finger_width: float
    finger_thickness: float
    palm_size: tuple[float, float, float]
    tcp_in_flange: SE3 | None = None

    def __post_init__(self) -> None:
        sizes = {
            "max_opening": self.max_opening,
            "finger_length": self.finger_length,
            "finger_width": self.finger_width,
            "finger_thickness": self.finger_thickness,
            "palm x": self.palm_size[0],
            "palm y": self.palm_size[1],
            "palm z": self.palm_size[2],
        }
        for key, value in sizes.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a positive length, got {value}")
        if self.palm_size[1] < self.max_opening + 2 * self.finger_thickness:
            raise ValueError(
                f"palm y ({self.palm_size[1]}) must span both fingers "
                f"(max_opening + 2 finger_thickness = "
                f"{self.max_opening + 2 * self.finger_thickness:.4g})"
            )

    def boxes(self) -> tuple[FloatArray, FloatArray]:
        """The open gripper as boxes in the TCP frame: the two fingers, then the palm.

        Returns
        -------
        centres : ndarray, shape (3, 3)
        half_extents : ndarray, shape (3, 3)
        """
        o, t = self.max_opening / 2, self.finger_thickness
        half_l = self.finger_length / 2
        finger = [self.finger_width / 2, t / 2, half_l]
        palm = np.asarray(self.palm_size, dtype=np.float64) / 2
        centres = np.array(
            [[0.0, o + t / 2, 0.0], [0.0, -(o + t / 2), 0.0], [0.0, 0.0, -half_l - palm[2]]]
        )
        return centres, np.array([finger, finger, palm])

    def record(self) -> dict[str, Any]:
        """The spec as the tables of its TOML file (what :func:`parse_gripper` reads)."""
        out: dict[str, Any] = {
            "name": self.name,
            "max_opening": self.max_opening,
            "finger_length": self.finger_length,
            "finger_width": self.finger_width,
            "finger_thickness": self.finger_thickness,
            "palm": {"size": list(self.palm_size)},
        }
        if self.tcp_in_flange is not None:
            out["tcp_in_flange"] = {
                "position": self.tcp_in_flange.translation[0].tolist(),
                "quaternion_xyzw": self.tcp_in_flange.quat_xyzw[0].tolist(),
            }
        return out

    @property
    def reach(self) -> float:
        """Radius of a sphere about the TCP that holds the whole gripper."""
        centres, half = self.boxes()
        return float(np.max(np.linalg.norm(np.abs(centres) + half, axis=1)))


def _floats(value: Any, n: int, key: str, source: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{key} must be a list of {n} numbers", source)
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise InputError(f"{key} must be a list of {n} numbers", source) from None
    if not all(math.isfinite(v) for v in out):
        raise InputError(f"{key} must be finite", source)
    return out


def parse_gripper(data: dict[str, Any], source: str) -> GripperSpec:
    """A :class:`GripperSpec` from the parsed TOML table, with errors naming ``source``."""
    known = {
        "name",
        "max_opening",
        "finger_length",
        "finger_width",
        "finger_thickness",
        "palm",
        "tcp_in_flange",
    }
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"unknown key {unknown[0]!r} (expected {sorted(known)})", source)
    numbers = {}
    for key in ("max_opening", "finger_length", "finger_width", "finger_thickness"):
        if key not in data:
            raise InputError(f"missing {key}", source)
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{key} must be a number, got {value!r}", source)
        numbers[key] = float(value)
    palm = data.get("palm")
    if not isinstance(palm, dict) or "size" not in palm:
        raise InputError("missing [palm] size = [x, y, z]", source)
    palm_size = _floats(palm["size"], 3, "palm.size", source)
    flange = None
    if "tcp_in_flange" in data:
        table = data["tcp_in_flange"]
        if not isinstance(table, dict):
            raise InputError("[tcp_in_flange] must be a table", source)
        p = _floats(table.get("position"), 3, "tcp_in_flange.position", source)
        q = _floats(table.get("quaternion_xyzw"), 4, "tcp_in_flange.quaternion_xyzw", source)
        if np.linalg.norm(q) < 1e-9:
            raise InputError("tcp_in_flange.quaternion_xyzw is zero", source)
        flange = SE3.from_pos_quat(p, np.asarray(q) / np.linalg.norm(q))
    name = data.get("name", Path(source).stem)
    try:
        return GripperSpec(
            name=str(name),
            palm_size=(palm_size[0], palm_size[1], palm_size[2]),
            tcp_in_flange=flange,
            **numbers,
        )
    except ValueError as exc:
        raise InputError(str(exc), source) from None


def presets() -> list[str]:
    """Names of the shipped gripper specs."""
    folder = resources.files("demo2robot") / "data" / "grippers"
    names = (p.name for p in folder.iterdir())
    return sorted(name.removesuffix(".toml") for name in names if name.endswith(".toml"))


def load_gripper(name_or_path: str | Path = DEFAULT_GRIPPER) -> GripperSpec:
    """A shipped preset by name (``pr2``, ``panda``) or a TOML spec file.

    Raises
    ------
    InputError
        If the name is not a preset and no such file exists, or the spec is invalid.
    """
    text_source = str(name_or_path)
    if text_source in presets():
        resource = resources.files("demo2robot") / "data" / "grippers" / f"{text_source}.toml"
        text = resource.read_text()
    else:
        path = Path(name_or_path)
        if not path.is_file():
            known = ", ".join(presets())
            raise InputError(f"no such gripper preset or file (presets: {known})", path)
        text = read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", text_source) from None
    return parse_gripper(data, text_source)
