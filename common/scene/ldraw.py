"""LDraw ``.ldr``/``.mpd`` import and export, between LDraw's -Y-up frame and the simulator's +Y-up frame."""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.bricks.catalog import shape_by_ldraw
from common.bricks.colors import color
from common.bricks.shape import BrickShape
from common.errors import LDrawError, UnknownColorError, UnknownShapeError
from common.scene.assembly import Assembly
from common.scene.connections import ConnectionIndex
from common.scene.scene import Scene

MAIN_COLOR = 16
"""LDraw's "main colour": a part or submodel line with it takes the colour of the line that placed it."""

_SIGNS = np.outer([-1.0, -1.0, 1.0, 1.0], [-1.0, -1.0, 1.0, 1.0])
# U @ M @ U with U = diag(-1, -1, 1, 1) (180 degrees about Z) only flips signs, so it is computed as an
# elementwise product: exact, and its own inverse, which makes import and export bit-exact inverses.

_NUMBER_FIELDS = ("x", "y", "z", "a", "b", "c", "d", "e", "f", "g", "h", "i")
_TYPE1_FIELDS = "1 <colour> x y z a b c d e f g h i <file>"
_ROTATION_TOLERANCE = 1e-4
_MODEL_SUFFIXES = (".ldr", ".mpd")
_EXCERPT = 24

MAX_COORDINATE = 1e6
"""LDU: a part line's x, y, z must lie within this (400 m); beyond it poses lose precision and overflow."""
MAX_PARTS = 10_000
"""Parts `read_assembly` accepts after flattening submodels (scoring refuses larger models)."""
MAX_FILE_BYTES = 4 * 1024 * 1024
"""Bytes `read_assembly` accepts (about 50,000 part lines; scoring refuses larger files)."""


@dataclass(frozen=True, eq=False)
class PartRef:
    """One part placement read from (or to be written to) an LDraw file.

    Attributes:
        part: lower-case part file name without ``.dat``, e.g. ``"3001"``.
        color: LDraw colour code.
        pose: 4x4 float64 rigid transform in the simulator frame (+Y up), read-only.
        line: 1-based line of the type-1 line in the source text (0 for parts not read from a file).
    """

    part: str
    color: int
    pose: np.ndarray
    line: int = 0


@dataclass(frozen=True, eq=False)
class _Reference:
    """A validated type-1 line, still in the LDraw frame and not yet resolved to a part or submodel."""

    target: str
    color: int
    matrix: np.ndarray
    line: int


def parse_ldraw(text: str, source: str = "<string>", max_parts: int | None = None) -> list[PartRef]:
    """Read every part of an LDraw model, flattening the submodels of an ``.mpd``.

    A text without ``0 FILE`` lines is a single model (``.ldr``). Otherwise the first ``0 FILE`` section
    is the main model, and type-1 lines naming another section (other than a ``.dat`` one, which is an
    embedded part) place that submodel: its parts are composed with the placement, and its colour 16
    parts take the placing line's colour. Only sections reachable from the main model are read.

    Args:
        text: the file's contents (LF or CRLF line ends, tabs or repeated spaces between fields).
        source: the file name to put in error messages.
        max_parts: refuse models with more parts than this, counted while flattening (a submodel
            placed many times multiplies its parts); None for no limit.

    Returns:
        The parts in file order, poses in the simulator frame. Part names are not checked against the
        catalog, and colour 16 at the top level is returned as 16.

    Raises:
        LDrawError: a binary (not text) input, a malformed or unsupported line, a coordinate beyond
            MAX_COORDINATE, a missing ``.ldr``/``.mpd`` submodel, a submodel reference cycle, more than
            max_parts parts, or a model without parts; the error names the source and the line, and
            quotes file content only as a short escaped excerpt.
    """
    if "\x00" in text:
        raise LDrawError(source, None, "not a text file (it contains NUL bytes); expected an LDraw model")
    sections, names, main = _split_sections(text.lstrip("\ufeff").split("\n"), source)
    references: dict[str, list[_Reference]] = {}
    parts: list[PartRef] = []

    def visit(key: str, placement: np.ndarray, inherited: int, chain: tuple[str, ...]) -> None:
        if key not in references:
            references[key] = _read_section(sections[key], source, names)
        for ref in references[key]:
            code = inherited if ref.color == MAIN_COLOR else ref.color
            matrix = placement @ ref.matrix
            target = ref.target.lower()
            if target in sections and not target.endswith(".dat"):
                if target in chain:
                    cycle = " -> ".join(
                        _excerpt(names[k], quote=False) for k in (*chain[chain.index(target) :], target)
                    )
                    raise LDrawError(source, ref.line, f"submodel reference cycle: {cycle}")
                visit(target, matrix, code, (*chain, target))
            elif target.endswith(_MODEL_SUFFIXES):
                raise LDrawError(
                    source,
                    ref.line,
                    f"submodel {_excerpt(ref.target)} is referenced but not defined in this file",
                )
            else:
                if max_parts is not None and len(parts) >= max_parts:
                    raise LDrawError(
                        source, ref.line, f"the model has more than {max_parts} parts (the limit)"
                    )
                parts.append(PartRef(_part_name(target), code, _to_simulator(matrix), ref.line))

    visit(main, np.eye(4), MAIN_COLOR, (main,))
    if not parts:
        raise LDrawError(source, None, "the model contains no parts (no type-1 lines)")
    return parts


def format_ldraw(
    parts: Sequence[PartRef] | Sequence[tuple[str, int, np.ndarray]],
    name: str = "model",
    kind: str = "mpd",
    author: str = "InstructioNet",
) -> str:
    """Write parts as LTRON-compatible LDraw text.

    Integral numbers are written as integers (never ``-0``) and the others as the shortest decimal that
    reads back to the same float, so ``parse_ldraw(format_ldraw(parts))`` gives identical poses.

    Args:
        parts: ``PartRef``s or ``(part, colour, pose)`` tuples, pose in the simulator frame.
        name: model name, written as ``<name>.mpd`` or ``<name>.ldr`` (a name already ending in that
            suffix is kept as is).
        kind: ``"mpd"`` (one ``0 FILE`` section, as LTRON writes) or ``"ldr"`` (a plain model).
        author: the ``0 Author:`` line.

    Returns:
        The file text, with LF line ends and a final newline.

    Raises:
        ValueError: an unknown kind, a part name that is empty or contains whitespace, or a pose that is
            not a finite 4x4 rigid transform.
    """
    if kind not in ("mpd", "ldr"):
        raise ValueError(f"unknown LDraw file kind {kind!r}; expected 'mpd' or 'ldr'")
    file_name = name if name.lower().endswith(f".{kind}") else f"{name}.{kind}"
    lines = [f"0 FILE {file_name}", "0 Main"] if kind == "mpd" else [f"0 {name}"]
    lines += [f"0 Name: {file_name}", f"0 Author: {author}"]
    for item in parts:
        part, code, pose = (item.part, item.color, item.pose) if isinstance(item, PartRef) else item
        lines.append(_format_part(part, code, pose))
    if kind == "mpd":
        lines.append("0 NOFILE")
    return "\n".join(lines) + "\n"


def read_scene(path: str | Path) -> Scene:
    """Load an ``.ldr`` or ``.mpd`` file as a scene (see `scene_from_text`).

    Args:
        path: the file to read; its contents, not its suffix, decide between a model and an MPD.

    Returns:
        A new scene, instance ids 1..N in file order.

    Raises:
        LDrawError: the file is missing, a directory, binary or malformed, or names a part or colour
            the simulator does not know.
    """
    return scene_from_text(read_text(path), str(path))


def read_assembly(path: str | Path, max_parts: int = MAX_PARTS, max_bytes: int = MAX_FILE_BYTES) -> Assembly:
    """Load an ``.ldr`` or ``.mpd`` file straight to an Assembly, without building a scene.

    No collision geometry is made, so this is the reader for scoring: edges come from snap positions
    alone, exactly as a `Scene` of the same file would report them.

    Args:
        path: the file to read.
        max_parts: refuse models with more parts (after flattening submodels).
        max_bytes: refuse larger files before reading them.

    Returns:
        The assembly, instance ids 1..N in file order.

    Raises:
        LDrawError: as `read_scene`, or a file or model beyond the limits.
    """
    return assembly_from_text(read_text(path, max_bytes), str(path), max_parts)


def read_text(path: str | Path, max_bytes: int | None = None) -> str:
    """An LDraw file's text; LDrawError (never a bare OSError) for a file that cannot be read as one."""
    path = Path(path)
    try:
        if path.is_dir():
            raise LDrawError(str(path), None, "is a directory, not an LDraw file")
        with path.open("rb") as f:
            # Reading at most one byte past the limit also bounds pipes and devices, whose size is unknown.
            data = f.read() if max_bytes is None else f.read(max_bytes + 1)
    except FileNotFoundError:
        raise LDrawError(str(path), None, "no such file") from None
    except OSError as exc:
        raise LDrawError(str(path), None, f"cannot be read: {exc.strerror or exc}") from None
    if max_bytes is not None and len(data) > max_bytes:
        raise LDrawError(str(path), None, f"the file is larger than the limit of {max_bytes} bytes")
    # LDraw files are ASCII in their model lines; "replace" keeps odd bytes in comments from failing.
    return data.decode("utf-8", errors="replace")


def scene_from_text(text: str, source: str = "<string>") -> Scene:
    """Build a scene from LDraw text, one instance per part line, in file order.

    Collisions are not checked: files from other tools may interpenetrate slightly.

    Args:
        text: ``.ldr`` or ``.mpd`` contents.
        source: the file name to put in error messages.

    Returns:
        A new scene, instance ids 1..N in file order.

    Raises:
        LDrawError: as `parse_ldraw`, or a part not in the catalog, or an unknown colour code.
    """
    scene = Scene()
    for ref in parse_ldraw(text, source):
        scene.add(_resolve(ref, source), ref.color, ref.pose, check_collision=False)
    return scene


def assembly_from_text(text: str, source: str = "<string>", max_parts: int | None = None) -> Assembly:
    """The Assembly of LDraw text (as `scene_from_text(...).assembly()`, without collision geometry).

    Args:
        text: ``.ldr`` or ``.mpd`` contents.
        source: the file name to put in error messages.
        max_parts: refuse models with more parts; None for no limit.

    Raises:
        LDrawError: as `scene_from_text`, or more than max_parts parts.
    """
    refs = parse_ldraw(text, source, max_parts)
    out = Assembly.empty(len(refs))
    connections = ConnectionIndex()
    for iid, ref in enumerate(refs, start=1):
        shape = _resolve(ref, source)
        out.shape[iid], out.color[iid], out.pose[iid] = shape.class_id, ref.color, ref.pose
        connections.add(iid, shape, out.pose[iid])
    edges = connections.edges()
    edge_array = np.array(edges, dtype=np.int64).T if edges else np.zeros((4, 0), np.int64)
    return Assembly(out.shape, out.color, out.pose, edge_array)


def _resolve(ref: PartRef, source: str) -> BrickShape:
    """The catalog shape of a part line, after checking its part and colour are known."""
    shape = _catalog_shape(ref.part)
    if shape is None:
        raise LDrawError(
            source,
            ref.line,
            f"unknown part {_excerpt(ref.part + '.dat')} (not in the InstructioNet catalog; "
            "see `instructionet catalog` for the list)",
        )
    if ref.color == MAIN_COLOR:
        raise LDrawError(
            source, ref.line, "colour 16 (main colour) needs a parent colour; give the part a colour code"
        )
    try:
        color(ref.color)
    except UnknownColorError:
        raise LDrawError(
            source,
            ref.line,
            f"unknown colour code {ref.color} (valid codes: common.bricks.colors.COLORS)",
        ) from None
    return shape


def scene_to_text(scene: Scene, name: str = "model", kind: str = "mpd") -> str:
    """LDraw text for a scene's instances, in id order (see `format_ldraw`).

    Args:
        scene: the scene to write.
        name: model name in the header.
        kind: ``"mpd"`` or ``"ldr"``.

    Returns:
        The file text.
    """
    parts = [(inst.shape.ldraw_part, inst.color, inst.pose) for inst in scene.instances()]
    return format_ldraw(parts, name=name, kind=kind)


def write_scene(scene: Scene, path: str | Path) -> None:
    """Write a scene as ``.ldr`` or ``.mpd``, chosen by the path's suffix; the model is named by the stem.

    Args:
        scene: the scene to write.
        path: destination file, ending in ``.ldr`` or ``.mpd`` (any case).

    Raises:
        ValueError: any other suffix.
    """
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("ldr", "mpd"):
        raise ValueError(f"cannot tell the LDraw file kind from suffix {path.suffix!r}; use .ldr or .mpd")
    path.write_text(scene_to_text(scene, name=path.stem, kind=kind), encoding="utf-8", newline="\n")


def _catalog_shape(part: str) -> BrickShape | None:
    """The catalog shape for a parsed part name, or None if the catalog has none."""
    # A path (s\..., p\...) names an LDraw subpart or primitive, never a whole catalog part, even
    # though the catalog lookup would strip it.
    if "\\" in part or "/" in part:
        return None
    try:
        return shape_by_ldraw(part)
    except UnknownShapeError:
        return None


def _split_sections(
    lines: list[str], source: str
) -> tuple[dict[str, list[tuple[int, str]]], dict[str, str], str]:
    """Group numbered lines by ``0 FILE`` section (lower-case keys; "" holds lines outside any section).

    Returns the sections, the names as written, and the main model's key.
    """
    sections: dict[str, list[tuple[int, str]]] = {"": []}
    names = {"": source}
    main: str | None = None
    current = ""
    for number, line in enumerate(lines, start=1):
        tokens = line.split(maxsplit=2)
        meta = tokens[1].upper() if len(tokens) >= 2 and tokens[0] == "0" else ""
        if meta == "FILE":
            name = tokens[2].strip() if len(tokens) == 3 else ""
            if not name:
                raise LDrawError(source, number, "'0 FILE' line without a file name")
            current = name.lower()
            if current in sections:
                raise LDrawError(source, number, f"file {_excerpt(name)} is defined twice")
            sections[current], names[current] = [], name
            main = main or current
        elif meta == "NOFILE":
            current = ""
        else:
            sections[current].append((number, line))
    if main is None:
        return sections, names, ""
    for number, line in sections[""]:
        # In an .mpd every model line belongs to a section; one outside would silently be dropped.
        if line.split()[:1] not in ([], ["0"]):
            raise LDrawError(source, number, "line outside any '0 FILE' section of a multi-part file")
    return sections, names, main


def _read_section(lines: list[tuple[int, str]], source: str, names: dict[str, str]) -> list[_Reference]:
    """Validate a section's lines and return its type-1 references; meta and blank lines are skipped."""
    references = []
    for number, line in lines:
        tokens = line.split()
        if not tokens or tokens[0] == "0":
            continue
        if tokens[0] in ("2", "3", "4", "5"):
            raise LDrawError(
                source,
                number,
                f"line type {tokens[0]} (geometry) is not supported in model files; "
                "a model may only hold type 0 (meta/comment) and type 1 (part or submodel) lines",
            )
        if tokens[0] != "1":
            raise LDrawError(
                source, number, f"unknown line type {_excerpt(tokens[0])} (LDraw line types are 0-5)"
            )
        references.append(_read_type1(line, number, source, names))
    return references


def _read_type1(line: str, number: int, source: str, names: dict[str, str]) -> _Reference:
    """Parse ``1 colour x y z a b c d e f g h i file``.

    The file name may contain spaces only if it names a section of this file: submodel names such as
    ``Main Model.ldr`` are common, while a part name never has one.
    """
    fields = line.split(maxsplit=14)
    target = fields[14].strip() if len(fields) == 15 else ""
    if not target or (len(target.split()) > 1 and target.lower() not in names):
        raise LDrawError(
            source, number, f"a type-1 line needs 15 fields ({_TYPE1_FIELDS}), found {len(line.split())}"
        )
    try:
        code = int(fields[1])
    except ValueError:
        raise LDrawError(
            source,
            number,
            f"colour {_excerpt(fields[1])} is not an integer LDraw colour code "
            "(direct colours are not supported)",
        ) from None
    values = []
    for field, token in zip(_NUMBER_FIELDS, fields[2:14], strict=True):
        try:
            value = float(token)
        except ValueError:
            raise LDrawError(source, number, f"field {field} is not a number: {_excerpt(token)}") from None
        if not math.isfinite(value):
            raise LDrawError(source, number, f"field {field} is not a finite number: {_excerpt(token)}")
        # Bounds before any arithmetic: huge values would overflow into inf with RuntimeWarnings.
        if field in "xyz" and abs(value) > MAX_COORDINATE:
            raise LDrawError(
                source,
                number,
                f"field {field} = {_excerpt(token)} is beyond the {MAX_COORDINATE:g} LDU limit",
            )
        if field not in "xyz" and abs(value) > 2.0:
            raise LDrawError(
                source,
                number,
                f"the matrix a..i is not a rotation: field {field} = {_excerpt(token)} is not in [-1, 1]",
            )
        values.append(value)
    x, y, z, a, b, c, d, e, f, g, h, i = values
    matrix = np.array([[a, b, c, x], [d, e, f, y], [g, h, i, z], [0.0, 0.0, 0.0, 1.0]])
    problem = _rotation_problem(matrix[:3, :3])
    if problem:
        raise LDrawError(source, number, f"the matrix a..i {problem}")
    return _Reference(target, code, matrix, number)


def _rotation_problem(rotation: np.ndarray) -> str | None:
    """Why a 3x3 matrix is not a proper rotation, or None if it is one."""
    if np.abs(rotation @ rotation.T - np.eye(3)).max() > _ROTATION_TOLERANCE:
        return (
            f"is not a rotation: its rows are not orthonormal within {_ROTATION_TOLERANCE:g} "
            "(scaled or sheared parts are not supported)"
        )
    if np.linalg.det(rotation) < 0:
        return "is mirrored (determinant -1); mirrored parts are not supported"
    return None


def _excerpt(text: str, quote: bool = True) -> str:
    """File content for a message: short, with anything but printable ASCII escaped (no raw bytes)."""
    safe = "".join(c if " " <= c <= "~" else ascii(c)[1:-1] for c in text[:_EXCERPT])
    safe = safe + "..." if len(text) > _EXCERPT else safe
    return f"'{safe}'" if quote else safe


def _part_name(file_name: str) -> str:
    """Catalog-style part name: lower case, without the ``.dat`` suffix."""
    lower = file_name.lower()
    return lower[: -len(".dat")] if lower.endswith(".dat") else lower


def _to_simulator(matrix: np.ndarray) -> np.ndarray:
    # "+ 0.0" turns the -0.0 entries that sign flips of zeros produce into 0.0.
    pose = matrix * _SIGNS + 0.0
    pose.setflags(write=False)
    return pose


def _format_part(part: str, code: int, pose: np.ndarray) -> str:
    """One type-1 line for a part in the simulator frame; ValueError if the line could not be read back."""
    name = _part_name(part)
    if not name or any(ch.isspace() for ch in name):
        raise ValueError(f"part name {part!r} is empty or contains whitespace")
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all() or not np.array_equal(pose[3], [0, 0, 0, 1]):
        raise ValueError(f"pose of part {part!r} is not a finite 4x4 rigid transform:\n{pose}")
    problem = _rotation_problem(pose[:3, :3])
    if problem:
        raise ValueError(f"the rotation of part {part!r} {problem}")
    m = pose * _SIGNS
    numbers = (m[0, 3], m[1, 3], m[2, 3], *m[0, :3], *m[1, :3], *m[2, :3])
    return f"1 {operator.index(code)} {' '.join(_format_number(v) for v in numbers)} {name}.dat"


def _format_number(value: float) -> str:
    if value.is_integer():
        return str(int(value))  # int() also drops the sign of -0.0
    # Shortest digits that read back to the same float, like repr(), but never in exponent notation,
    # which some LDraw tools do not read.
    return np.format_float_positional(value, unique=True, trim="-")
