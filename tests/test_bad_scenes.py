"""Bad scene files: each gives one UserError line naming the file, the element and the
problem, and the CLI turns it into exactly one stderr line and exit code 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from cs184_dae import (
    CB_CAMERA_MATRIX,
    QUAD,
    camera,
    cgl_effect,
    geometry_instance,
    light,
    material,
    mesh_geometry,
    minimal,
    node,
    sphere_geometry,
    write,
)

from renderer import collada
from renderer.cli import run_cli
from renderer.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
CAM_NODE = node("Camera", '<instance_camera url="#cam"/>', CB_CAMERA_MATRIX)
FLOOR_NODE = node("floor", geometry_instance("#floor-mesh", "#floor-material"))

BILLION_LAUGHS = ('<!DOCTYPE lolz [<!ENTITY lol "lol">'
                  + "".join(f'<!ENTITY lol{i} "{f"&lol{i - 1};" if i > 1 else "&lol;"}' * 10
                            + '">' for i in range(1, 10))
                  + "]>")
EXTERNAL = '<!DOCTYPE x [<!ENTITY ext SYSTEM "file:///etc/passwd">]>'


def sphere_scene(radius: str) -> str:
    return minimal(geometries=sphere_geometry("ball", radius),
                   nodes=node("ball-node", geometry_instance("#ball")) + CAM_NODE)


def floor(**kw) -> str:
    return minimal(geometries=mesh_geometry("floor-mesh", *QUAD, **kw))


# name: (file text, fragments the one-line message must contain)
BAD = {
    "truncated": (minimal()[:-200], ["not well-formed XML", "line 1"]),
    "not collada": ('<?xml version="1.0"?><scene/>', ["not a COLLADA file"]),
    "up axis W_UP": (minimal(up="W_UP"), ["<up_axis> is 'W_UP'", "X_UP, Y_UP or Z_UP"]),
    "up axis padded": (minimal(up=" Z_UP "), ["<up_axis> is ' Z_UP '"]),
    "no up axis": (minimal(up=None), ["no <asset><up_axis>"]),
    "index past source": (minimal(geometries=mesh_geometry("floor-mesh", QUAD[0],
                                                           [(0, 1, 2), (0, 2, 7)])),
                          ['<polylist> in geometry "floor-mesh"', "vertex index 7",
                           "4 positions"]),
    "negative index": (minimal(geometries=mesh_geometry("floor-mesh", QUAD[0],
                                                        [(0, 1, 2), (0, 2, -1)])),
                       ["vertex index -1"]),
    "p too short": (floor().replace("<p>0 0 1 0 2 0 ", "<p>"), ["<p> holds 6 indices",
                                                                 "need 12"]),
    "polylist count": (floor(count="3"), ['<polylist> in geometry "floor-mesh"',
                                          "count=3 but <vcount> holds 2"]),
    "absurd polylist count": (floor(count="1000000000000"), ["count=1000000000000"]),
    "absurd array count": (floor(array_count="1000000000000"),
                           ['<float_array> "floor-mesh-pos-array"', "count=1000000000000",
                            "holds 12 numbers"]),
    "absurd vcount": (floor().replace("<vcount>3 3", "<vcount>3 999999999999"),
                      ["<p> holds 12 indices"]),
    "nan position": (floor().replace(">-1 -1 0 1", ">nan -1 0 1"), ["NaN or Inf"]),
    "bad number": (floor().replace(">-1 -1 0 1", ">-1 -x 0 1"), ["not a number"]),
    "dangling geometry url": (minimal(nodes=node("floor", geometry_instance("#nope"))
                                      + CAM_NODE),
                              ['node "floor"', '<instance_geometry url="#nope">',
                               "names no element"]),
    "dangling material target": (minimal(nodes=node("floor", geometry_instance(
        "#floor-mesh", "#nope")) + CAM_NODE), ['target="#nope"', "names no element"]),
    "dangling effect url": (minimal(materials=material("floor-material", "#gone")),
                            ['material "floor-material"', '<instance_effect url="#gone">']),
    "dangling camera url": (minimal(nodes=FLOOR_NODE + node(
        "Camera", '<instance_camera url="#elsewhere"/>')), ['node "Camera"', "#elsewhere"]),
    "dangling visual scene": (minimal().replace('url="#scene"', 'url="#nil"'), ["#nil"]),
    "billion laughs": (minimal(prolog=BILLION_LAUGHS), ["entity 'lol'", "refused"]),
    "external entity": (minimal(prolog=EXTERNAL), ["entity 'ext'", "refused"]),
    "negative radius": (sphere_scene("-0.3"), ['geometry "ball"', "radius is -0.3"]),
    "nan radius": (sphere_scene("nan"), ['geometry "ball"', "NaN or Inf"]),
    "inf radius": (sphere_scene("inf"), ["NaN or Inf"]),
    "negative fov": (minimal(cameras=camera(xfov="-40")), ['camera "cam"', "xfov is -40"]),
    "fov 180": (minimal(cameras=camera(xfov=None, yfov="180", aspect=None)),
                ["yfov is 180"]),
    "nan fov": (minimal(cameras=camera(xfov="nan")), ['camera "cam"', "NaN or Inf"]),
    "no vfov": (minimal(cameras=camera(aspect=None)), ["neither <yfov> nor <aspect_ratio>"]),
    "zero aspect": (minimal(cameras=camera(aspect="0")), ["<aspect_ratio> is 0"]),
    "no camera": (minimal(nodes=FLOOR_NODE), ["no <instance_camera>"]),
    "empty scene": (minimal(nodes=CAM_NODE), ["no meshes or spheres"]),
    "non-manifold": (minimal(geometries=mesh_geometry(
        "floor-mesh", QUAD[0], [(0, 1, 2), (0, 2, 3), (0, 2, 1)])),
        ['<polylist> in geometry "floor-mesh"', "same orientation"]),
    "unused vertex": (minimal(geometries=mesh_geometry(
        "floor-mesh", [*QUAD[0], (5, 5, 5)], QUAD[1])), ["1 of 5 positions are used by no"]),
    "stride mismatch": (floor().replace('offset="1"/>', 'offset="1"/><input semantic="COLOR"'
                                        ' source="#floor-mesh-nrm" offset="2"/>'),
                        ["3 index slots", "strides <p> by its 2"]),
    "unknown light": (minimal(lights=light("lamp", "<laser><color>1 1 1</color></laser>")),
                      ['light "lamp"', "<laser> is not supported"]),
    "point without attenuation": (minimal(lights=light("lamp", "<point><color>1 1 1</color>"
                                                       "</point>")),
                                  ["no <constant_attenuation>"]),
    "cgl without bsdf": (minimal(effects=cgl_effect("floor-effect", "<velvet/>")),
                         ['effect "floor-effect"', "names no BSDF"]),
    "emission without radiance": (minimal(effects=cgl_effect("floor-effect",
                                                             "<emission/>")),
                                  ["no <radiance>"]),
    "no mesh no sphere": (minimal(geometries='<geometry id="floor-mesh"/>'),
                          ['geometry "floor-mesh"', "no <mesh>"]),
    "nested too deep": (minimal(nodes="<node>" * 300 + "</node>" * 300 + FLOOR_NODE
                                + CAM_NODE), ["nest deeper than 256"]),
    "short color": (minimal(lights=light("lamp", "<ambient><color>1 1</color></ambient>")),
                    ["<color> holds 2 numbers, needs at least 3"]),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_scene_gives_one_clear_user_error(tmp_path, name):
    text, fragments = BAD[name]
    path = write(tmp_path, text, "bad.dae")
    with pytest.raises(UserError) as err:
        collada.load(path)
    message = str(err.value)
    assert message.startswith(str(path) + ": ")
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


@pytest.mark.parametrize("name", sorted(BAD))
def test_cli_prints_one_line_and_exits_2(tmp_path, capsys, name):
    path = write(tmp_path, BAD[name][0], "bad.dae")
    assert run_cli(collada.main, [str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.splitlines()) == 1 and "error:" in captured.err


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="cannot be read"):
        collada.load(tmp_path / "absent.dae")


@pytest.mark.parametrize("name", ["truncated", "billion laughs", "index past source"])
def test_module_cli_exit_code_and_stderr(tmp_path, name):
    """The real `python -m renderer.collada bad.dae`: exit 2, one stderr line, no traceback."""
    path = write(tmp_path, BAD[name][0], "bad.dae")
    proc = subprocess.run([sys.executable, "-m", "renderer.collada", str(path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("renderer.collada: error: ")
    assert "Traceback" not in proc.stderr
