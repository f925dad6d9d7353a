"""renderer.collada on every course scene, each checked against numbers read independently
from the XML here, and on small synthetic scenes that pin down the binary's semantics."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import cs184_files, cs184_scene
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
    phong_effect,
    point_light,
    sphere_geometry,
    write,
)

from renderer import collada
from renderer.cli import run_cli
from renderer.scene import (
    LIGHT_AREA,
    LIGHT_DIRECTIONAL,
    LIGHT_HEMISPHERE,
    LIGHT_NAMES,
    LIGHT_POINT,
    MAT_DIFFUSE,
    MAT_EMISSION,
    MAT_GLASS,
    MAT_MICROFACET,
    MAT_MIRROR,
    MAT_REFRACTION,
)

# --- an independent reading of the course files (xml.etree, no importer code) ------------

Z_UP = np.array([[-1, 0, 0], [0, 0, 1], [0, 1, 0]], float)

# scenes built to pin down geometry and cameras carry no light on purpose
LIGHTLESS = pytest.mark.filterwarnings("ignore:.*has no lights:renderer.collada.SceneWarning")


def _xml(path: Path) -> ET.Element:
    root = ET.parse(path).getroot()
    for el in root.iter():
        el.tag = el.tag.split("}")[-1]
    return root


def _matrix(node: ET.Element) -> np.ndarray:
    vals = [float(x) for x in node.find("matrix").text.split()]
    return np.array(vals + [0.0] * (16 - len(vals))).reshape(4, 4)


def expected(path: Path) -> dict:
    """Counts and camera straight from the XML of a (flat, Z_UP, <matrix>-only) course file."""
    root = _xml(path)
    assert root.find("asset/up_axis").text == "Z_UP"
    ids = {el.get("id"): el for el in root.iter() if el.get("id")}
    tris = spheres = 0
    lights, cam = Counter(), None
    for nd in root.iter("node"):
        if nd.find("instance_camera") is not None:
            cam = (nd, ids[nd.find("instance_camera").get("url")[1:]])
        elif nd.find("instance_light") is not None:
            lt = ids[nd.find("instance_light").get("url")[1:]]
            cgl = [t for t in lt.iter("technique") if t.get("profile") == "CGL"]
            first = list(cgl[0] if cgl else lt.find("technique_common"))[0].tag
            lights[{"ambient": "hemisphere"}.get(first, first)] += 1
        elif nd.find("instance_geometry") is not None:
            geo = ids[nd.find("instance_geometry").get("url")[1:]]
            if geo.find("mesh") is not None:
                vcount = geo.find("mesh/polylist/vcount").text.split()
                tris += sum(int(v) - 2 for v in vcount)
            else:
                spheres += len(list(geo.iter("sphere")))
    persp = cam[1].find("optics/technique_common/perspective")
    hfov = float(persp.find("xfov").text)
    aspect = float(persp.find("aspect_ratio").text)
    vfov = 2 * math.degrees(math.atan(math.tan(math.radians(hfov / 2)) / aspect))
    view = Z_UP @ (_matrix(cam[0]) @ [0, 0, -1, 1])[:3]
    return dict(tris=tris, spheres=spheres, lights=lights, hfov=hfov, vfov=vfov,
                view=view / np.linalg.norm(view))


@pytest.mark.parametrize("path", cs184_files() or [pytest.param(None, marks=pytest.mark.skip(
    reason="CS184 course scenes not found (set CS184_SCENES)"))],
    ids=lambda p: p and f"{p.parent.name}/{p.stem}")
def test_course_scene_matches_its_xml(path):
    scene = collada.load(path)
    want = expected(path)
    assert scene.n_triangles == want["tris"]
    assert scene.n_spheres == want["spheres"]
    assert Counter(LIGHT_NAMES[k] for k in scene.lights.kind) == want["lights"]
    assert scene.camera.hfov == pytest.approx(want["hfov"], rel=1e-6)
    assert scene.camera.vfov == pytest.approx(want["vfov"], rel=1e-6)
    np.testing.assert_allclose(scene.camera.view_dir, want["view"], atol=1e-6)
    assert np.isfinite(scene.tri_vertices).all()
    np.testing.assert_allclose(np.linalg.norm(scene.tri_normals, axis=2), 1.0, atol=1e-9)
    assert scene.tri_material.max(initial=0) < len(scene.materials)


def test_cbspheres_lambertian_area_light_and_spheres():
    scene = collada.load(cs184_scene("CBspheres_lambertian"))
    lights = scene.lights
    assert list(lights.kind) == [LIGHT_AREA]
    np.testing.assert_allclose(lights.position[0], [0, 1.49, 0], atol=1e-6)
    np.testing.assert_allclose(lights.direction[0], [0, -1, 0], atol=1e-6)
    np.testing.assert_allclose(sorted(np.abs(lights.dim_x[0]) + np.abs(lights.dim_y[0])),
                               [0, 0.6, 0.8], atol=1e-6)
    np.testing.assert_allclose(lights.radiance[0], [10, 10, 10])
    # Sphere nodes in the file: Blender (0.4, -0.3, 0.3) and (-0.4, 0.3, 0.3), radius .3.
    np.testing.assert_allclose(scene.sphere_center, [[0.4, 0.3, 0.3], [-0.4, 0.3, -0.3]],
                               atol=1e-6)
    np.testing.assert_allclose(scene.sphere_radius, 0.3, rtol=1e-7)


@pytest.mark.parametrize("name", ["CBempty", "CBspheres_lambertian", "CBbunny", "CBcoil"])
def test_cornell_walls_face_into_the_box(name):
    """The binary's normals on the open wall meshes point inside, against the winding."""
    scene = collada.load(cs184_scene(name))
    centre = np.array([0, 0.75, 0])
    for mesh_name, (a, b) in zip(scene.mesh_names, scene.mesh_ranges, strict=True):
        if b - a != 2:
            continue
        tri = scene.tri_vertices[a:b]
        winding = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        inward = centre - tri.mean(axis=1)
        normals = scene.tri_normals[a:b].mean(axis=1)
        assert (np.einsum("ij,ij->i", normals, inward) > 0).all(), mesh_name
        assert (np.einsum("ij,ij->i", winding, inward) < 0).all(), mesh_name


def test_emissive_light_mesh_is_not_instanced_in_the_course_boxes():
    for name in ("CBempty", "CBspheres_lambertian", "CBbunny"):
        scene = collada.load(cs184_scene(name))
        assert MAT_EMISSION not in scene.materials.kind
        assert "light" not in scene.mesh_names


def test_cow_directional_light_travels_away_from_its_node_point():
    path = cs184_scene("meshedit/cow.dae")
    root = _xml(path)
    sun = next(nd for nd in root.iter("node") if nd.find("instance_light") is not None)
    to_light = Z_UP @ (_matrix(sun) @ [0, 0, -1, 1])[:3]
    scene = collada.load(path)
    assert list(scene.lights.kind) == [LIGHT_DIRECTIONAL]
    np.testing.assert_allclose(scene.lights.direction[0], -to_light / np.linalg.norm(to_light),
                               atol=1e-9)


def test_course_materials_carry_their_cgl_parameters():
    mats = collada.load(cs184_scene("CBspheres_microfacet_al_ag")).materials
    micro = np.flatnonzero(mats.kind == MAT_MICROFACET)
    assert len(micro) == 2
    root = _xml(cs184_scene("CBspheres_microfacet_al_ag"))
    alphas = sorted(float(e.text) for e in root.iter("alpha"))
    assert sorted(mats.alpha[micro]) == pytest.approx(alphas, rel=1e-7)
    glass = collada.load(cs184_scene("CBspheres")).materials
    assert {MAT_MIRROR, MAT_GLASS} <= set(glass.kind)
    refr = collada.load(cs184_scene("CBspheres_refract")).materials
    assert MAT_REFRACTION in refr.kind


# --- synthetic scenes: the binary's semantics, one at a time --------------------------------

def load(tmp_path, text) -> collada.Scene:
    return collada.load(write(tmp_path, text))


@pytest.mark.parametrize("up, mapped", [("Y_UP", (1, 2, 3)), ("Z_UP", (-1, 3, 2)),
                                        ("X_UP", (2, 1, -3))])
def test_up_axis_entry_transform(tmp_path, up, mapped):
    tri = [(1, 2, 3), (2, 2, 3), (1, 3, 3)]
    text = minimal(up=up, geometries=mesh_geometry("floor-mesh", tri, [(0, 1, 2)]))
    scene = load(tmp_path, text)
    np.testing.assert_allclose(scene.tri_vertices[0, 0], mapped)


@LIGHTLESS
def test_node_hierarchy_and_spec_transform_order(tmp_path):
    """parent <translate> · child <translate><rotate><scale>, applied right to left."""
    child = node("floor", geometry_instance("#floor-mesh", "#floor-material"),
                 "<translate>1 0 0</translate><rotate>0 0 1 90</rotate>"
                 "<scale>2 2 2</scale>")
    group = node("group", "", "<translate>0 0 5</translate>", children=child)
    text = minimal(up="Y_UP", geometries=mesh_geometry("floor-mesh", *QUAD),
                   nodes=group + node("Camera", '<instance_camera url="#cam"/>'))
    scene = load(tmp_path, text)
    # (1,1,0) → scale (2,2,0) → rotate z 90° (−2,2,0) → translate (−1,2,0) → (−1,2,5)
    corners = scene.tri_vertices.reshape(-1, 3)
    assert any(np.allclose(c, [-1, 2, 5]) for c in corners)


@LIGHTLESS
def test_children_are_visited_first_and_the_last_camera_wins(tmp_path):
    cams = camera("cam") + camera("wide", xfov="80")
    inner = node("inner", '<instance_camera url="#wide"/>')
    outer = node("outer", '<instance_camera url="#cam"/>', CB_CAMERA_MATRIX, children=inner)
    floor = node("floor", geometry_instance("#floor-mesh"))
    scene = load(tmp_path, minimal(cameras=cams, nodes=floor + outer))
    assert scene.camera.hfov == pytest.approx(49.13434, rel=1e-6)  # outer visited last
    np.testing.assert_allclose(scene.camera.view_dir, [0, 0, 1], atol=1e-9)


def test_one_instance_per_node_camera_then_light_then_geometry(tmp_path):
    both = node("both", '<instance_light url="#lamp"/>' + geometry_instance("#floor-mesh"))
    extra = node("floor", geometry_instance("#floor-mesh"))
    scene = load(tmp_path, minimal(nodes=both + extra + node(
        "Camera", '<instance_camera url="#cam"/>', CB_CAMERA_MATRIX)))
    assert len(scene.lights) == 1 and scene.n_triangles == 2


def test_light_kinds_and_transforms(tmp_path):
    lights = (light("area", "<point><color>1 1 1</color><constant_attenuation>1"
                    "</constant_attenuation><linear_attenuation>0</linear_attenuation>"
                    "<quadratic_attenuation>0</quadratic_attenuation></point>",
                    "<area><color>5 6 7</color></area>")
              + light("sun", "<directional><color>2 2 2</color></directional>")
              + light("sky", "<ambient><color>0.5 0.5 0.5</color></ambient>")
              + light("spot", "<spot><color>1 1 1</color><falloff_angle>45</falloff_angle>"
                      "<falloff_exponent>0</falloff_exponent><constant_attenuation>1"
                      "</constant_attenuation><linear_attenuation>0</linear_attenuation>"
                      "<quadratic_attenuation>0</quadratic_attenuation></spot>")
              + point_light("lamp", "3 3 3"))
    t = "<matrix>2 0 0 1 0 3 0 2 0 0 1 4 0 0 0 1</matrix>"
    nodes = "".join(node(f"{n}-node", f'<instance_light url="#{n}"/>', t)
                    for n in ("area", "sun", "sky", "spot", "lamp"))
    text = minimal(up="Y_UP", lights=lights,
                   nodes=nodes + node("floor", geometry_instance("#floor-mesh"))
                   + node("Camera", '<instance_camera url="#cam"/>'))
    L = load(tmp_path, text).lights
    assert list(L.kind) == [LIGHT_AREA, LIGHT_DIRECTIONAL, LIGHT_HEMISPHERE, LIGHT_POINT]
    np.testing.assert_allclose(L.radiance[0], [5, 6, 7])  # the CGL <area> wins
    np.testing.assert_allclose(L.position[0], [1, 2, 4])
    np.testing.assert_allclose(L.direction[0], [0, 0, -1])
    np.testing.assert_allclose(L.dim_x[0], [-2, 0, 0])
    np.testing.assert_allclose(L.dim_y[0], [0, 3, 0])
    to_light = np.array([1, 2, 3.0])  # T·(0,0,−1,1)
    np.testing.assert_allclose(L.direction[1], -to_light / np.linalg.norm(to_light))
    np.testing.assert_allclose(L.radiance[2], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(L.position[3], [1, 2, 4])


@LIGHTLESS
def test_materials_cgl_phong_lambert_and_default(tmp_path):
    effects = (phong_effect("red", "0.9 0.1 0.1")
               + '<effect id="flat"><profile_COMMON><technique sid="common"><lambert>'
                 "<diffuse><color>0.1 0.9 0.1 1</color></diffuse></lambert></technique>"
                 "</profile_COMMON></effect>"
               + cgl_effect("lamp", "<emission><radiance>4 5 6</radiance></emission>")
               + cgl_effect("chrome", "<mirror><reflectance>0.9 0.8 0.7</reflectance></mirror>")
               + cgl_effect("gl", "<glass><transmittance>1 1 1</transmittance><reflectance>"
                            "1 1 1</reflectance><roughness>0</roughness><ior>1.5</ior></glass>")
               + cgl_effect("wat", "<refraction><transmittance>1 1 1</transmittance>"
                            "<roughness>0</roughness><ior>1.33</ior></refraction>")
               + cgl_effect("cu", "<mirror><reflectance>1 1 1</reflectance></mirror>"
                            "<microfacet><alpha>0.25</alpha><eta>0.2 0.9 1.1</eta>"
                            "<k>3.9 2.4 2.2</k></microfacet>"))
    names = ["red", "flat", "lamp", "chrome", "gl", "wat", "cu"]
    mats = "".join(material(f"{n}-m", f"#{n}") for n in names)
    geos = "".join(mesh_geometry(f"{n}-g", *QUAD) for n in names + ["plain"])
    nodes = "".join(node(f"{n}-n", geometry_instance(f"#{n}-g", f"#{n}-m")) for n in names)
    nodes += node("plain-n", geometry_instance("#plain-g"))
    nodes += node("Camera", '<instance_camera url="#cam"/>', CB_CAMERA_MATRIX)
    m = load(tmp_path, minimal(effects=effects, materials=mats, geometries=geos,
                               nodes=nodes)).materials
    assert list(m.kind) == [MAT_DIFFUSE, MAT_DIFFUSE, MAT_EMISSION, MAT_MIRROR, MAT_GLASS,
                            MAT_REFRACTION, MAT_MICROFACET, MAT_DIFFUSE]
    np.testing.assert_allclose(m.reflectance[0], [0.9, 0.1, 0.1])
    np.testing.assert_allclose(m.reflectance[1], 0.5)  # lambert: the binary reads phong only
    np.testing.assert_allclose(m.emission[2], [4, 5, 6])
    np.testing.assert_allclose(m.reflectance[3], [0.9, 0.8, 0.7])
    assert m.ior[4] == pytest.approx(1.5) and m.ior[5] == pytest.approx(1.33)
    assert m.alpha[6] == pytest.approx(0.25)  # the last CGL BSDF listed wins
    np.testing.assert_allclose(m.eta[6], [0.2, 0.9, 1.1])
    np.testing.assert_allclose(m.k[6], [3.9, 2.4, 2.2])
    np.testing.assert_allclose(m.reflectance[7], 0.5)
    assert m.names[7] == "default"


@LIGHTLESS
def test_sphere_transform_and_material(tmp_path):
    t = "<matrix>2 0 0 1 0 2 0 2 0 0 2 3 0 0 0 1</matrix>"
    text = minimal(up="Y_UP", geometries=sphere_geometry("ball", "0.25"),
                   nodes=node("ball-node", geometry_instance("#ball", "#floor-material"), t)
                   + node("Camera", '<instance_camera url="#cam"/>'))
    scene = load(tmp_path, text)
    np.testing.assert_allclose(scene.sphere_center, [[1, 2, 3]])
    np.testing.assert_allclose(scene.sphere_radius, [0.5])
    np.testing.assert_allclose(scene.materials.reflectance[scene.sphere_material[0]], 0.6)
    lo, hi = scene.bbox()
    np.testing.assert_allclose([lo, hi], [[0.5, 1.5, 2.5], [1.5, 2.5, 3.5]])


@pytest.mark.parametrize("prim", ["triangles", "polygons"])
def test_triangles_and_polygons_read_like_polylist(tmp_path, prim):
    ref = load(tmp_path, minimal())
    other = load(tmp_path, minimal(geometries=mesh_geometry("floor-mesh", *QUAD, prim=prim)))
    np.testing.assert_allclose(other.tri_vertices, ref.tri_vertices)
    np.testing.assert_allclose(other.tri_normals, ref.tri_normals)


def test_only_the_first_polylist_of_a_mesh_is_read(tmp_path):
    text = minimal()
    first = text[text.index("<polylist"):text.index("</polylist>") + len("</polylist>")]
    scene = load(tmp_path, text.replace(first, first + first.replace("0 0 1 0 2 0", "9 9 9")))
    assert scene.n_triangles == 2


def test_quads_are_fan_triangulated(tmp_path):
    pos, _ = QUAD
    scene = load(tmp_path, minimal(geometries=mesh_geometry("floor-mesh", pos, [(0, 1, 2, 3)])))
    assert scene.n_triangles == 2
    area = np.linalg.norm(np.cross(scene.tri_vertices[:, 1] - scene.tri_vertices[:, 0],
                                   scene.tri_vertices[:, 2] - scene.tri_vertices[:, 0]), axis=1)
    assert area.sum() / 2 == pytest.approx(4.0)


def test_file_normals_are_ignored_and_positions_pass_through_float32(tmp_path):
    pos = [(-1, -1, 0), (1, -1, 0), (1, 1, 0.1), (-1, 1, 0)]
    text = minimal(geometries=mesh_geometry("floor-mesh", pos, QUAD[1]).replace(
        "0 0 1 0 0 1", "1 0 0 0 1 0"))
    scene = load(tmp_path, text)
    assert scene.tri_vertices[0, 2, 1] == float(np.float32(0.1))
    n = scene.tri_normals.reshape(-1, 3)
    assert (np.abs(n[:, 1]) > 0.9).all()  # Z_UP: the floor's normal is ±y, not the file's


@LIGHTLESS
def test_short_camera_matrix_is_padded_with_zeros_like_the_binary(tmp_path):
    cam = node("Camera", '<instance_camera url="#cam"/>',
               "<matrix>-1 0 0 0 0 0 1 3 0 0 0 0 0 0 1</matrix>")  # CBgems' 15 numbers
    scene = load(tmp_path, minimal(nodes=node("floor", geometry_instance("#floor-mesh"))
                                   + cam))
    np.testing.assert_allclose(scene.camera.view_dir, [0, 0, 1], atol=1e-12)


def test_camera_fov_from_yfov_or_aspect(tmp_path):
    s = load(tmp_path, minimal(cameras=camera(xfov=None, yfov="30", aspect=None)))
    assert (s.camera.hfov, s.camera.vfov) == (50.0, 30.0)
    s = load(tmp_path, minimal(cameras=camera(xfov="60", aspect="2")))
    assert s.camera.vfov == pytest.approx(2 * math.degrees(math.atan(math.tan(math.pi / 6) / 2)),
                                          rel=1e-6)


def test_cli_summary(capsys):
    path = cs184_scene("CBspheres_lambertian")
    assert run_cli(collada.main, [str(path), "-r", "480", "360"]) == 0
    out = capsys.readouterr().out
    assert "triangles  10 in 5 meshes" in out and "spheres    2" in out
    assert "lights     1: area 1" in out and "at 480x360" in out
    assert len(out.splitlines()) <= 24


@LIGHTLESS
def test_group_node_without_instance_is_accepted(tmp_path):
    text = minimal(nodes=node("empty") + node("floor", geometry_instance("#floor-mesh"))
                   + node("Camera", '<instance_camera url="#cam"/>', CB_CAMERA_MATRIX))
    assert load(tmp_path, text).n_triangles == 2

