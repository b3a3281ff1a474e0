from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from common.bricks.catalog import shape_by_ldraw
from common.errors import LDrawError
from common.scene.ldraw import (
    PartRef,
    format_ldraw,
    parse_ldraw,
    read_assembly,
    read_scene,
    scene_from_text,
    scene_to_text,
    write_scene,
)
from common.scene.scene import Scene

U = np.diag([-1.0, -1.0, 1.0, 1.0])
IDENTITY = "1 0 0 0 1 0 0 0 1"


def proper_rotations() -> list[np.ndarray]:
    """The 24 rotations that map coordinate axes onto coordinate axes."""
    found = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = np.zeros((3, 3))
            r[range(3), perm] = signs
            if np.linalg.det(r) > 0:
                found.append(r)
    return found


ROTATIONS = proper_rotations()
TRANSLATIONS = [(0.0, 0.0, 0.0), (20.0, -24.0, 8.0), (0.1, -1 / 3, 1e-7), (-12345.678, 2.5e-12, 987654.5)]


def pose(rotation: np.ndarray, translation: tuple[float, float, float]) -> np.ndarray:
    p = np.eye(4)
    p[:3, :3] = rotation
    p[:3, 3] = translation
    return p


def ldraw_matrix(tokens: str) -> np.ndarray:
    """LDraw 4x4 matrix from 'x y z a b c d e f g h i'."""
    x, y, z, a, b, c, d, e, f, g, h, i = (float(t) for t in tokens.split())
    return np.array([[a, b, c, x], [d, e, f, y], [g, h, i, z], [0, 0, 0, 1]])


def test_there_are_24_rotations() -> None:
    assert len(ROTATIONS) == 24


@pytest.mark.parametrize("kind", ["mpd", "ldr"])
def test_round_trip_is_exact_for_all_orthogonal_rotations(kind: str) -> None:
    poses = [pose(r, t) for r, t in itertools.product(ROTATIONS, TRANSLATIONS)]
    parts = [("3001", 4 + i % 3, p) for i, p in enumerate(poses)]
    text = format_ldraw(parts, name="round", kind=kind)
    back = parse_ldraw(text, "round." + kind)
    assert [r.part for r in back] == ["3001"] * len(poses)
    assert [r.color for r in back] == [c for _, c, _ in parts]
    for ref, p in zip(back, poses, strict=True):
        assert ref.pose.dtype == np.float64
        assert np.array_equal(ref.pose, p)
    assert format_ldraw(back, name="round", kind=kind) == text


def test_round_trip_of_a_general_rotation() -> None:
    angle = 0.3
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    p = pose(rotation, (1.25, -3.0, 7 / 9))
    back = parse_ldraw(format_ldraw([("3023", 1, p)]))
    assert np.array_equal(back[0].pose, p)


def test_import_converts_ldraw_minus_y_up_to_simulator_plus_y_up() -> None:
    text = "1 4 10 -24 30 0 0 1 0 1 0 -1 0 0 3001.dat\n"
    (ref,) = parse_ldraw(text)
    m = ldraw_matrix("10 -24 30 0 0 1 0 1 0 -1 0 0")
    assert np.array_equal(ref.pose, U @ m @ U)
    assert np.array_equal(ref.pose[:3, 3], [-10.0, 24.0, 30.0])  # 24 LDU above the origin
    assert ref.part == "3001" and ref.color == 4 and ref.line == 1


def test_export_converts_back_to_ldraw() -> None:
    p = pose(np.eye(3), (-10.0, 24.0, 30.0))
    line = format_ldraw([("3001", 4, p)], kind="ldr").splitlines()[-1]
    assert line == "1 4 10 -24 30 1 0 0 0 1 0 0 0 1 3001.dat"


def test_mpd_layout_matches_ltron() -> None:
    text = format_ldraw([PartRef("3001", 4, np.eye(4)), ("3024", 15, np.eye(4))], name="scene_7")
    assert text == (
        "0 FILE scene_7.mpd\n"
        "0 Main\n"
        "0 Name: scene_7.mpd\n"
        "0 Author: InstructioNet\n"
        f"1 4 0 0 0 {IDENTITY} 3001.dat\n"
        f"1 15 0 0 0 {IDENTITY} 3024.dat\n"
        "0 NOFILE\n"
    )


def test_ldr_layout() -> None:
    text = format_ldraw([("3001.DAT", 4, np.eye(4))], name="car", kind="ldr", author="me")
    assert text == f"0 car\n0 Name: car.ldr\n0 Author: me\n1 4 0 0 0 {IDENTITY} 3001.dat\n"


def test_never_writes_negative_zero() -> None:
    # 180 degrees about Y, with explicit -0.0 entries; the frame flip also turns zeros into -0.0.
    p = pose(np.diag([-1.0, 1.0, -1.0]), (-0.0, 0.0, -0.0))
    p[0, 1] = p[2, 1] = -0.0
    text = format_ldraw([("3001", 4, p)])
    tokens = text.split()
    assert "-0" not in tokens and "-0.0" not in tokens
    assert all(not t.startswith("-0") or t.startswith("-0.") for t in tokens)
    (ref,) = parse_ldraw(text)
    assert not np.signbit(ref.pose[ref.pose == 0]).any()


def test_non_integral_numbers_are_plain_decimals() -> None:
    text = format_ldraw([("3001", 4, pose(np.eye(3), (0.5, 1e-7, 1 / 3)))], kind="ldr")
    line = text.splitlines()[-1]
    assert line.split()[2:5] == ["-0.5", "-0.0000001", "0.3333333333333333"]


def test_format_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="kind"):
        format_ldraw([], kind="dat")
    with pytest.raises(ValueError, match="whitespace"):
        format_ldraw([("30 01", 4, np.eye(4))])
    with pytest.raises(ValueError, match="rigid"):
        format_ldraw([("3001", 4, np.eye(3))])
    with pytest.raises(ValueError, match="mirrored"):
        format_ldraw([("3001", 4, np.diag([1.0, 1.0, -1.0, 1.0]))])
    with pytest.raises(ValueError, match="not a rotation"):
        format_ldraw([("3001", 4, np.diag([2.0, 1.0, 1.0, 1.0]))])


def test_mpd_submodels_are_flattened_with_composed_transforms_and_inherited_colour() -> None:
    text = "\n".join(
        [
            "0 FILE main.ldr",  # 1
            "0 Main",
            "1 4 100 -8 0 0 0 1 0 1 0 -1 0 0 Wheel Assembly.ldr",  # 3: a name with a space
            "1 2 0 0 0 1 0 0 0 1 0 0 0 1 3024.dat",  # 4
            "1 16 0 0 0 1 0 0 0 1 0 0 0 1 3023.dat",  # 5: colour 16 at top level stays 16
            "0 NOFILE",
            "0 FILE wheel assembly.ldr",  # 7
            "1 16 10 0 0 1 0 0 0 1 0 0 0 1 3001.dat",  # 8: inherits 4
            "1 1 0 0 20 1 0 0 0 1 0 0 0 1 3003.dat",  # 9: keeps 1
            "1 16 0 -24 0 0 0 -1 0 1 0 1 0 0 axle.ldr",  # 10: inherits 4 and passes it on
            "0 NOFILE",
            "0 FILE axle.ldr",  # 12
            "1 16 5 6 7 1 0 0 0 1 0 0 0 1 4600.dat",  # 13
            "0 NOFILE",
        ]
    )
    refs = parse_ldraw(text, "car.mpd")
    assert [(r.part, r.color, r.line) for r in refs] == [
        ("3001", 4, 8),
        ("3003", 1, 9),
        ("4600", 4, 13),
        ("3024", 2, 4),
        ("3023", 16, 5),
    ]
    wheel = ldraw_matrix("100 -8 0 0 0 1 0 1 0 -1 0 0")
    axle = ldraw_matrix("0 -24 0 0 0 -1 0 1 0 1 0 0")
    expected = [
        wheel @ ldraw_matrix(f"10 0 0 {IDENTITY}"),
        wheel @ ldraw_matrix(f"0 0 20 {IDENTITY}"),
        wheel @ axle @ ldraw_matrix(f"5 6 7 {IDENTITY}"),
        np.eye(4),
        np.eye(4),
    ]
    for ref, m in zip(refs, expected, strict=True):
        assert np.array_equal(ref.pose, U @ m @ U)


def test_a_submodel_used_twice_is_placed_twice() -> None:
    text = (
        "0 FILE main.ldr\n"
        f"1 4 0 0 0 {IDENTITY} sub.ldr\n"
        f"1 1 40 0 0 {IDENTITY} SUB.LDR\n"
        "0 FILE sub.ldr\n"
        f"1 16 0 0 0 {IDENTITY} 3001.dat\n"
    )
    refs = parse_ldraw(text)
    assert [r.color for r in refs] == [4, 1]
    assert [r.pose[0, 3] for r in refs] == [0.0, -40.0]


def test_embedded_dat_section_is_a_part_not_a_submodel() -> None:
    text = (
        "0 FILE main.ldr\n"
        f"1 4 0 0 0 {IDENTITY} custom.dat\n"
        "0 FILE custom.dat\n"
        "3 16 0 0 0 1 0 0 0 1 0\n"  # geometry of the embedded part: not read
    )
    (ref,) = parse_ldraw(text)
    assert ref.part == "custom"


def test_tolerates_crlf_tabs_spaces_meta_and_case() -> None:
    text = (
        "\ufeff0 Untitled\r\n"
        "0 Name: x.ldr\r\n"
        "0 BFC CERTIFY CCW\r\n"
        "\r\n"
        "   \t\r\n"
        "0 // a comment with 1 2 3 4\r\n"
        f"1\t4   0 0 0\t{IDENTITY}\t3001.DAT\r\n"
        f"  1 14 0 -8 0 {IDENTITY} 3024\r\n"
        f"1 7 0 0 0 {IDENTITY} s\\3001s01.dat"
    )
    refs = parse_ldraw(text)
    assert [(r.part, r.color, r.line) for r in refs] == [
        ("3001", 4, 7),
        ("3024", 14, 8),
        ("s\\3001s01", 7, 9),
    ]
    assert np.array_equal(refs[1].pose[:3, 3], [0.0, 8.0, 0.0])


def test_parsed_poses_are_read_only() -> None:
    (ref,) = parse_ldraw(f"1 4 0 0 0 {IDENTITY} 3001.dat")
    with pytest.raises(ValueError):
        ref.pose[0, 0] = 2.0


GOOD = f"1 4 0 0 0 {IDENTITY} 3001.dat"

ERRORS = [
    (f"1 4 0 0 0 {IDENTITY}", 2, "needs 15 fields", "found 14"),
    (f"1 4 0 0 0 {IDENTITY} 3001.dat extra", 2, "needs 15 fields", "found 16"),
    ("1 4 0 abc 0 1 0 0 0 1 0 0 0 1 3001.dat", 2, "field y is not a number: 'abc'", ""),
    ("1 4 0 0 0 1 0 0 0 1 0 0 0 x1 3001.dat", 2, "field i is not a number: 'x1'", ""),
    (f"1 4.5 0 0 0 {IDENTITY} 3001.dat", 2, "colour '4.5' is not an integer", ""),
    (f"1 0x2FF0000 0 0 0 {IDENTITY} 3001.dat", 2, "colour '0x2FF0000' is not an integer", ""),
    (f"1 4 nan 0 0 {IDENTITY} 3001.dat", 2, "field x is not a finite number: 'nan'", ""),
    (f"1 4 0 0 inf {IDENTITY} 3001.dat", 2, "field z is not a finite number: 'inf'", ""),
    ("1 4 0 0 0 2 0 0 0 1 0 0 0 1 3001.dat", 2, "is not a rotation", "orthonormal"),
    ("1 4 0 0 0 0 0 0 0 0 0 0 0 0 3001.dat", 2, "is not a rotation", "orthonormal"),
    ("1 4 0 0 0 -1 0 0 0 1 0 0 0 1 3001.dat", 2, "mirrored", "determinant -1"),
    ("2 24 0 0 0 1 1 1", 2, "line type 2", "not supported in model files"),
    ("3 16 0 0 0 1 0 0 0 1 0", 2, "line type 3", "not supported in model files"),
    ("4 16 0 0 0 1 0 0 1 1 0 0 1 0", 2, "line type 4", "not supported in model files"),
    ("5 24 0 0 0 1 0 0 0 1 0 0 0 1", 2, "line type 5", "not supported in model files"),
    ("7 1 2 3", 2, "unknown line type '7'", ""),
    ("hello", 2, "unknown line type 'hello'", ""),
    (f"1 4 0 0 0 {IDENTITY} wheels.ldr", 2, "submodel 'wheels.ldr' is referenced but not defined", ""),
    (f"1 4 0 0 0 {IDENTITY} wheels.mpd", 2, "submodel 'wheels.mpd'", "not defined"),
]


@pytest.mark.parametrize(("bad", "line", "problem", "detail"), ERRORS)
def test_errors_name_file_line_and_problem(bad: str, line: int, problem: str, detail: str) -> None:
    text = f"0 title\n{bad}\n{GOOD}\n"
    with pytest.raises(LDrawError) as info:
        parse_ldraw(text, "bad.ldr")
    message = str(info.value)
    assert message.startswith(f"bad.ldr:{line}: ")
    assert problem in message and detail in message
    assert (info.value.source, info.value.line) == ("bad.ldr", line)


def test_error_line_numbers_count_the_whole_mpd() -> None:
    text = f"0 FILE a.ldr\n{GOOD}\n1 16 0 0 0 {IDENTITY} b.ldr\n0 NOFILE\n"
    text += f"0 FILE b.ldr\n0 b\n1 4 0 0 0 {IDENTITY}\n"
    with pytest.raises(LDrawError, match=r"^m\.mpd:7: a type-1 line needs 15 fields"):
        parse_ldraw(text, "m.mpd")


@pytest.mark.parametrize("text", ["", "0 just a comment\n0 Name: empty.ldr\n", "0 FILE a.ldr\n0 NOFILE\n"])
def test_empty_model_is_an_error(text: str) -> None:
    with pytest.raises(LDrawError) as info:
        parse_ldraw(text, "empty.ldr")
    assert str(info.value) == "empty.ldr: the model contains no parts (no type-1 lines)"


def test_reference_cycle_is_an_error() -> None:
    text = (
        "0 FILE main.ldr\n"
        f"1 4 0 0 0 {IDENTITY} A.ldr\n"
        "0 FILE A.ldr\n"
        f"1 4 0 0 0 {IDENTITY} 3001.dat\n"
        f"1 4 0 0 0 {IDENTITY} b.ldr\n"
        "0 FILE b.ldr\n"
        f"1 4 0 0 0 {IDENTITY} a.ldr\n"
    )
    with pytest.raises(LDrawError) as info:
        parse_ldraw(text, "loop.mpd")
    assert str(info.value) == "loop.mpd:7: submodel reference cycle: A.ldr -> b.ldr -> A.ldr"


def test_self_reference_is_a_cycle() -> None:
    text = f"0 FILE main.ldr\n1 4 0 0 0 {IDENTITY} main.ldr\n"
    with pytest.raises(LDrawError, match=r"^self\.mpd:2: submodel reference cycle: main\.ldr -> main\.ldr$"):
        parse_ldraw(text, "self.mpd")


def test_mpd_structure_errors() -> None:
    with pytest.raises(LDrawError, match=r"^x\.mpd:3: line outside any '0 FILE' section"):
        parse_ldraw(f"0 FILE a.ldr\n0 NOFILE\n{GOOD}\n", "x.mpd")
    with pytest.raises(LDrawError, match=r"^x\.mpd:1: line outside any '0 FILE' section"):
        parse_ldraw(f"{GOOD}\n0 FILE a.ldr\n{GOOD}\n", "x.mpd")
    with pytest.raises(LDrawError, match=r"^x\.mpd:3: file 'A.LDR' is defined twice"):
        parse_ldraw(f"0 FILE a.ldr\n{GOOD}\n0 FILE A.LDR\n", "x.mpd")
    with pytest.raises(LDrawError, match=r"^x\.mpd:1: '0 FILE' line without a file name"):
        parse_ldraw("0 FILE\n", "x.mpd")


# ---------------------------------------------------------------- scene layer


def sample_scene() -> Scene:
    scene = Scene()
    scene.add(shape_by_ldraw("3001"), 4, pose(np.eye(3), (0.0, 0.0, 0.0)), check_collision=False)
    scene.add(shape_by_ldraw("3024"), 47, pose(ROTATIONS[5], (10.0, 24.0, -30.0)), check_collision=False)
    scene.add(shape_by_ldraw("54383"), 128, pose(ROTATIONS[17], (0.5, 48.0, 1 / 3)), check_collision=False)
    return scene


@pytest.mark.parametrize("suffix", [".mpd", ".ldr", ".MPD"])
def test_write_and_read_scene_round_trip(tmp_path, suffix: str) -> None:
    scene = sample_scene()
    path = tmp_path / f"vehicle{suffix}"
    write_scene(scene, path)
    text = path.read_text()
    assert text == scene_to_text(scene, name="vehicle", kind=suffix.lower()[1:])
    back = read_scene(path)
    assert [i.id for i in back.instances()] == [1, 2, 3]
    for a, b in zip(scene.instances(), back.instances(), strict=True):
        assert a.shape is b.shape
        assert a.color == b.color
        assert np.array_equal(a.pose, b.pose)
    assert scene_to_text(back, name="vehicle", kind=suffix.lower()[1:]) == text


def test_write_scene_rejects_other_suffixes(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"'\.dat'"):
        write_scene(sample_scene(), tmp_path / "x.dat")


def test_scene_from_text_keeps_file_order_and_accepts_aliases_and_overlaps() -> None:
    text = f"0 t\n1 1 0 0 0 {IDENTITY} 4081.DAT\n1 4 0 0 0 {IDENTITY} 3001.dat\n1 4 0 0 0 {IDENTITY} 3001\n"
    scene = scene_from_text(text, "overlap.ldr")  # two bricks in the same place: not checked
    assert [(i.id, i.shape.ldraw_part, i.color) for i in scene.instances()] == [
        (1, "4081b", 1),
        (2, "3001", 4),
        (3, "3001", 4),
    ]


@pytest.mark.parametrize(
    ("part_line", "problem"),
    [
        (f"1 4 0 0 0 {IDENTITY} 99999.dat", "unknown part '99999.dat' (not in the InstructioNet catalog"),
        (f"1 4 0 0 0 {IDENTITY} s\\3001.dat", "unknown part 's\\3001.dat'"),
        (f"1 777 0 0 0 {IDENTITY} 3001.dat", "unknown colour code 777"),
        (f"1 16 0 0 0 {IDENTITY} 3001.dat", "colour 16 (main colour) needs a parent colour"),
    ],
)
def test_scene_errors_name_file_line_and_problem(tmp_path, part_line: str, problem: str) -> None:
    path = tmp_path / "bad.ldr"
    path.write_text(f"0 bad\r\n{GOOD}\r\n{part_line}\r\n")
    with pytest.raises(LDrawError) as info:
        read_scene(path)
    assert str(info.value).startswith(f"{path}:3: ")
    assert problem in str(info.value)


def test_read_assembly_equals_the_scene_assembly_without_building_a_scene(tmp_path, monkeypatch) -> None:
    text = (
        f"1 4 0 0 0 {IDENTITY} 3001.dat\n1 1 0 -24 0 {IDENTITY} 3001.dat\n"
        f"1 14 -20 -32 0 {IDENTITY} 3003.dat\n1 2 200 0 0 0 0 1 0 1 0 -1 0 0 3004.dat\n"
    )
    path = tmp_path / "m.ldr"
    path.write_text(text)
    expected = scene_from_text(text, str(path)).assembly()
    monkeypatch.setattr("common.scene.scene.Scene.__init__", lambda *a, **k: pytest.fail("built a scene"))
    got = read_assembly(path)
    assert got.equals(expected) and len(got.edges[0]) > 0


def test_read_assembly_limits(tmp_path) -> None:
    path = tmp_path / "m.ldr"
    path.write_text(f"1 4 0 0 0 {IDENTITY} 3001.dat\n" * 3)
    assert len(read_assembly(path, max_parts=3)) == 3
    with pytest.raises(LDrawError, match=r"m\.ldr:3: the model has more than 2 parts"):
        read_assembly(path, max_parts=2)
    with pytest.raises(LDrawError, match=r"m\.ldr: the file is larger than the limit of 10 bytes"):
        read_assembly(path, max_bytes=10)


def test_submodels_count_towards_the_part_limit() -> None:
    text = "0 FILE main.ldr\n" + f"1 4 0 0 0 {IDENTITY} sub.ldr\n" * 3 + "0 FILE sub.ldr\n"
    text += f"1 16 0 0 0 {IDENTITY} 3001.dat\n" * 2
    with pytest.raises(LDrawError, match=r"m\.mpd:7: the model has more than 5 parts"):
        parse_ldraw(text, "m.mpd", max_parts=5)


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        (f"1 4 1e308 0 0 {IDENTITY} 3001.dat", "field x = '1e308' is beyond the 1e+06 LDU limit"),
        (f"1 4 0 -1000001 0 {IDENTITY} 3001.dat", "field y = '-1000001' is beyond"),
        (
            "1 4 0 0 0 1e308 0 0 0 1 0 0 0 1 3001.dat",
            "the matrix a..i is not a rotation: field a = '1e308' is not in [-1, 1]",
        ),
    ],
)
def test_out_of_range_numbers_are_errors_without_warnings(line: str, problem: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(LDrawError) as info:
            parse_ldraw(line, "far.ldr")
    assert str(info.value).startswith(f"far.ldr:1: {problem}")


def test_binary_text_is_refused_and_excerpts_are_escaped_and_short() -> None:
    with pytest.raises(LDrawError, match=r"^b\.ldr: not a text file \(it contains NUL bytes\)"):
        parse_ldraw("1 4\x00\x01\x02", "b.ldr")
    with pytest.raises(LDrawError) as info:
        parse_ldraw("\x1b[2J" + "x" * 100 + "\n", "b.ldr")
    assert (
        str(info.value)
        == "b.ldr:1: unknown line type '\\x1b[2Jxxxxxxxxxxxxxxxxxxxx...' (LDraw line types are 0-5)"
    )
