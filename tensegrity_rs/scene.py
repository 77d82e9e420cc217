"""Course files: a path of waypoints with plate pairs and windows on it (JSON or TOML).

The format (``docs/courses.md``)::

    name = "hall"                       # optional, default: the file's stem
    structure = "six-bar"               # optional: six-bar, prism:P or a file (relative
                                        # to this one); the CLI's --structure wins
    path = [[-2, 0, 0], [0, 0, 0], [2, 0, 0]]    # waypoints, at least two distinct
    plate_size = 1.0                    # optional defaults of every plate pair
    plate_thickness = 0.04

    [[obstacles]]
    type = "plates"                     # two parallel plates
    position = [0, 0, 0]                # the gap's centre, on the path
    normal = [0, 0, 1]                  # the plates' normal
    width = 0.4                         # the gap
    plate_size = 1.0                    # optional
    plate_thickness = 0.04              # optional

    [[obstacles]]
    type = "window"                     # a convex hole in a wall
    position = [1, 0, 0]                # on the path; the outline's origin
    normal = [1, 0, 0]                  # the wall's normal (the path crosses the wall)
    up = [0, 0, 1]                      # optional in-plane v axis (default: world z)
    outline = [[0.2, -0.2], [0.2, 0.2], [-0.2, 0.2], [-0.2, -0.2]]   # (u, v) vertices
    # or: width = 0.4, height = 0.4 (a rectangle)
    thickness = 0.04                    # optional
    extent = 0.5                        # optional: the wall reaches at least this far

Obstacles lie on the path and are listed in the order the path meets them. Every error
names the file and the field, e.g. ``scene.toml: obstacles[2].outline: ...``; unknown keys
are refused (a typo must not fall back to a default), and so are keys given twice (JSON
would keep the last). Every number is at most ``1e9`` in magnitude and every size (a width,
height, thickness, extent, plate size) at least ``1e-9``, in the course's units
(:data:`~tensegrity_rs.windows.MIN_LENGTH`, :data:`~tensegrity_rs.windows.MAX_LENGTH`).
A normal already of unit length (within ``1e-15``) is kept as written.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from tensegrity_rs import _core
from tensegrity_rs.course import Course, Opening, check_on_path
from tensegrity_rs.windows import MAX_LENGTH, MIN_LENGTH, Window, unit_vector

_TOP = {"name", "structure", "path", "obstacles", "plate_size", "plate_thickness"}
_PLATES = {"type", "position", "normal", "width", "plate_size", "plate_thickness"}
_WINDOW = {"type", "position", "normal", "up", "outline", "width", "height", "thickness",
           "extent"}  # fmt: skip


@dataclass(frozen=True)
class Scene:
    """A course read from a file, and the structure spec it names (None: not given)."""

    course: Course
    structure: str | None


class _Field:
    """Error messages prefixed with the file and the field."""

    def __init__(self, file: str) -> None:
        self.file = file

    def error(self, where: str, problem: str) -> _core.TensegrityInputError:
        return _core.TensegrityInputError(f"{self.file}: {where}: {problem}")

    def number(self, value: Any, where: str, positive: bool = False) -> float:
        """A finite number at most MAX_LENGTH in magnitude; with ``positive``, a size from
        MIN_LENGTH to MAX_LENGTH."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(where, f"must be a number, got {value!r}")
        if isinstance(value, int) and abs(value) > MAX_LENGTH:  # before float() overflows
            digits = len(str(abs(value)))
            shown = repr(value) if digits <= 20 else f"an integer of {digits} digits"
            raise self.error(where, f"must be at most {MAX_LENGTH:g} in magnitude (course "
                             f"units), got {shown}")  # fmt: skip
        v = float(value)
        if not np.isfinite(v) or (positive and v <= 0):
            raise self.error(where, f"must be finite{' and > 0' if positive else ''}, got {v}")
        if abs(v) > MAX_LENGTH:
            raise self.error(
                where, f"must be at most {MAX_LENGTH:g} in magnitude (course units), got {v:g}"
            )
        if positive and v < MIN_LENGTH:
            raise self.error(where, f"must be from {MIN_LENGTH:g} to {MAX_LENGTH:g} (course "
                             f"units), got {v:g}")  # fmt: skip
        return v

    def points(self, value: Any, where: str, dim: int) -> np.ndarray:
        if not isinstance(value, list) or not all(isinstance(p, list) for p in value):
            raise self.error(
                where, f"must be a list of [{', '.join('xyz'[:dim] if dim == 3 else 'uv')}] points"
            )
        for k, p in enumerate(value):
            if len(p) != dim:
                raise self.error(f"{where}[{k}]", f"needs {dim} coordinates, got {len(p)}")
        return np.array([[self.number(c, f"{where}[{k}]") for c in p]
                         for k, p in enumerate(value)], float).reshape(-1, dim)  # fmt: skip

    def vector(self, value: Any, where: str) -> np.ndarray:
        if not isinstance(value, list) or len(value) != 3:
            raise self.error(where, f"must be a list of 3 numbers, got {value!r}")
        return np.array([self.number(c, f"{where}[{k}]") for k, c in enumerate(value)])

    def keys(self, table: Any, known: set[str], where: str) -> dict:
        if not isinstance(table, dict):
            raise self.error(where, f"must be a table, got {type(table).__name__}")
        unknown = sorted(set(table) - known)
        if unknown:
            raise self.error(f"{where}.{unknown[0]}" if where else unknown[0],
                             f"unknown key (known: {', '.join(sorted(known))})")  # fmt: skip
        return table


class _Object(dict):
    """A JSON object that remembers the first key given twice in it."""

    twice: str | None = None


def _pairs(pairs: list[tuple[str, Any]]) -> _Object:
    out = _Object()
    for key, value in pairs:
        if key in out and out.twice is None:
            out.twice = key
        out[key] = value
    return out


def _twice(value: Any, where: str = "") -> str | None:
    """Where the first key given twice is (``obstacles[0].width``), or None."""
    if isinstance(value, _Object):
        if value.twice is not None:
            return f"{where}.{value.twice}" if where else value.twice
        found = (_twice(v, f"{where}.{k}" if where else k) for k, v in value.items())
    elif isinstance(value, list):
        found = (_twice(v, f"{where}[{k}]") for k, v in enumerate(value))
    else:
        return None
    return next((w for w in found if w is not None), None)


def read_scene(path: str | Path) -> Scene:
    """Reads a course file (``.json`` or ``.toml``); see the module notes for the format.

    Example:
        >>> import pathlib, tempfile
        >>> f = pathlib.Path(tempfile.mkdtemp()) / "one.toml"
        >>> _ = f.write_text('path = [[-2, 0, 0], [2, 0, 0]]\\n[[obstacles]]\\ntype = "window"\\n'
        ...                  'position = [0, 0, 0]\\nnormal = [1, 0, 0]\\nwidth = 0.5\\n'
        ...                  'height = 0.45\\n')
        >>> scene = read_scene(f)
        >>> scene.course.name, scene.course.openings[0].size()
        ('one', 'rectangle 0.500 x 0.450')
    """
    path = Path(path)
    f = _Field(path.name)
    if not path.is_file():
        raise _core.TensegrityInputError(f"scene: {path} is not a file")
    text = path.read_bytes()
    if path.suffix not in (".json", ".toml"):
        raise _core.TensegrityInputError(
            f"scene: {path.name} must end in .json or .toml (the format)"
        )
    try:
        if path.suffix == ".toml":
            data = tomllib.loads(text.decode())
        else:
            data = json.loads(text, object_pairs_hook=_pairs)
    except (ValueError, UnicodeDecodeError) as e:  # decode errors; too long an integer
        raise _core.TensegrityInputError(f"{path.name}: not valid {path.suffix[1:]}: {e}") from None
    twice = _twice(data)  # JSON only: TOML refuses a key given twice itself
    if twice is not None:
        raise f.error(twice, "key given twice (JSON would keep the last silently)")
    top = f.keys(data, _TOP, "")
    for key in ("path", "obstacles"):
        if key not in top:
            raise f.error(key, "is required")
    name = top.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise f.error("name", f"must be a nonempty string, got {name!r}")
    structure = top.get("structure")
    if structure is not None:
        if not isinstance(structure, str) or not structure:
            raise f.error("structure", f"must be a structure spec string, got {structure!r}")
        local = path.parent / structure
        structure = str(local) if local.is_file() else structure
    waypoints = f.points(top["path"], "path", 3)
    distinct = np.unique(waypoints, axis=0)
    if len(distinct) < 2:
        raise f.error("path", "needs at least two distinct waypoints")
    if (np.linalg.norm(np.diff(waypoints, axis=0), axis=1) == 0).any():
        raise f.error("path", "repeats a waypoint in a row (every segment needs a length)")
    defaults = {k: f.number(top[k], k, True) for k in ("plate_size", "plate_thickness") if k in top}
    if not isinstance(top["obstacles"], list) or not top["obstacles"]:
        raise f.error("obstacles", "must be a nonempty list of obstacle tables")
    obstacles = [_obstacle(f, o, f"obstacles[{k}]") for k, o in enumerate(top["obstacles"])]
    try:
        check_on_path(waypoints, obstacles)
    except _core.TensegrityInputError as e:  # names the field already
        raise _core.TensegrityInputError(f"{f.file}: {e}") from None
    try:
        course = Course(tuple(obstacles), waypoints[0], waypoints[-1], name,
                        waypoints=waypoints, **defaults)  # fmt: skip
    except _core.TensegrityInputError as e:
        raise f.error("obstacles", str(e)) from None
    return Scene(course, structure)


def _obstacle(f: _Field, table: Any, where: str) -> Opening | Window:
    if not isinstance(table, dict):
        raise f.error(where, f"must be a table, got {type(table).__name__}")
    kind = table.get("type")
    if kind not in ("plates", "window"):
        raise f.error(f"{where}.type", f"must be 'plates' or 'window', got {kind!r}")
    f.keys(table, _PLATES if kind == "plates" else _WINDOW, where)
    for key in ("position", "normal"):
        if key not in table:
            raise f.error(f"{where}.{key}", "is required")
    position = f.vector(table["position"], f"{where}.position")
    normal = f.vector(table["normal"], f"{where}.normal")
    if not np.any(normal):
        raise f.error(f"{where}.normal", "is the zero vector")
    normal = unit_vector(normal, f"{where}.normal")  # a unit one stays as written
    if kind == "plates":
        if "width" not in table:
            raise f.error(f"{where}.width", "is required")
        sizes = {k: f.number(table[k], f"{where}.{k}", True)
                 for k in ("plate_size", "plate_thickness") if k in table}  # fmt: skip
        return Opening(position, normal, f.number(table["width"], f"{where}.width", True), **sizes)
    has_outline, has_box = "outline" in table, "width" in table or "height" in table
    if has_outline == has_box:
        raise f.error(f"{where}.outline", "give either outline or width and height")
    options = {k: f.number(table[k], f"{where}.{k}", True)
               for k in ("thickness", "extent") if k in table}  # fmt: skip
    if "up" in table:
        options["up"] = f.vector(table["up"], f"{where}.up")
    try:
        if has_outline:
            outline = f.points(table["outline"], f"{where}.outline", 2)
            return Window(position, normal, outline, **options)
        for key in ("width", "height"):
            if key not in table:
                raise f.error(f"{where}.{key}", "is required with a rectangle")
        w, h = (f.number(table[k], f"{where}.{k}", True) for k in ("width", "height"))
        return Window.rectangle(position, normal, w, h, **options)
    except _core.TensegrityInputError as e:
        if str(e).startswith(f.file):
            raise
        raise f.error(where, str(e)) from None


def scene_data(course: Course, structure: str | None = None) -> dict[str, Any]:
    """The course as the plain data of a course file (what :func:`write_scene` writes).

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course
        >>> d = scene_data(preset_course(tr.six_bar(), "windows"))
        >>> [o["type"] for o in d["obstacles"]], len(d["path"])
        (['plates', 'window', 'window'], 5)
    """
    obstacles: list[dict[str, Any]] = []
    for o in course.openings:
        common = {"position": o.position.tolist(), "normal": o.normal.tolist()}
        if isinstance(o, Window):
            obstacles.append({"type": "window", **common, "up": o.up.tolist(),
                              "outline": o.outline.tolist(), "thickness": o.thickness,
                              "extent": o.extent})  # fmt: skip
        else:
            sizes = {k: getattr(o, k) for k in ("plate_size", "plate_thickness")
                     if getattr(o, k) is not None}  # fmt: skip
            obstacles.append({"type": "plates", **common, "width": float(o.width), **sizes})
    data: dict[str, Any] = {"name": course.name}
    if structure is not None:
        data["structure"] = structure
    data |= {"path": course.path.tolist(), "plate_size": float(course.plate_size),
             "plate_thickness": float(course.plate_thickness), "obstacles": obstacles}  # fmt: skip
    return data


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def write_scene(course: Course, path: str | Path, structure: str | None = None) -> Path:
    """Writes ``course`` as a course file (``.json`` or ``.toml``) that :func:`read_scene`
    reads back to the same course (floats round-trip exactly).

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course
        >>> c = preset_course(tr.six_bar(), "windows")
        >>> back = read_scene(write_scene(c, tempfile.mkdtemp() + "/w.toml")).course
        >>> back.openings[1].outline.tolist() == c.openings[1].outline.tolist()
        True
    """
    path = Path(path)
    data = scene_data(course, structure)
    if path.suffix == ".json":
        text = json.dumps(data, indent=1) + "\n"
    elif path.suffix == ".toml":
        obstacles = data.pop("obstacles")
        lines = [f"{k} = {_toml_value(v)}" for k, v in data.items()]
        for o in obstacles:
            lines += ["", "[[obstacles]]", *(f"{k} = {_toml_value(v)}" for k, v in o.items())]
        text = "\n".join(lines) + "\n"
    else:
        raise _core.TensegrityInputError(f"path: {path.name} must end in .json or .toml")
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(text)
    temporary.replace(path)  # whole or not at all
    return path
