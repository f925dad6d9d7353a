"""A small writer of CS184-dialect COLLADA text for tests: valid by default, every part
replaceable, so a test can break exactly one thing."""

from __future__ import annotations

from pathlib import Path

from renderer import fsutil

IDENTITY = "<matrix>1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1</matrix>"
# The camera node of the course's Cornell boxes: Blender (0, 3, 0) looking down −y, Z_UP.
CB_CAMERA_MATRIX = "<matrix>-1 0 0 0 0 0 1 3 0 1 0 0 0 0 0 1</matrix>"
# A unit quad floor in the z = 0 plane (Z_UP), wound counter-clockwise seen from +z.
QUAD = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [(0, 1, 2), (0, 2, 3)]


def camera(cid: str = "cam", *, xfov: str | None = "49.13434", yfov: str | None = None,
           aspect: str | None = "1.333333", znear: str = "0.1", zfar: str = "100") -> str:
    fields = "".join(f"<{t}>{v}</{t}>" for t, v in (
        ("xfov", xfov), ("yfov", yfov), ("aspect_ratio", aspect), ("znear", znear),
        ("zfar", zfar)) if v is not None)
    return (f'<camera id="{cid}"><optics><technique_common><perspective>{fields}'
            "</perspective></technique_common></optics></camera>")


def point_light(lid: str = "lamp", color: str = "1 1 1") -> str:
    return (f'<light id="{lid}"><technique_common><point><color>{color}</color>'
            "<constant_attenuation>1</constant_attenuation>"
            "<linear_attenuation>0</linear_attenuation>"
            "<quadratic_attenuation>0</quadratic_attenuation></point></technique_common>"
            "</light>")


def light(lid: str, common: str = "", cgl: str = "") -> str:
    extra = f'<extra><technique profile="CGL">{cgl}</technique></extra>' if cgl else ""
    tc = f"<technique_common>{common}</technique_common>" if common else ""
    return f'<light id="{lid}">{tc}{extra}</light>'


def mesh_geometry(gid: str, positions, polys, *, prim: str = "polylist",
                  normals: bool = True, count: str | None = None,
                  array_count: str | None = None) -> str:
    """A mesh whose <p> interleaves VERTEX and (one-per-face) NORMAL indices."""
    flat = " ".join(f"{x:g}" for v in positions for x in v)
    n_floats = str(3 * len(positions)) if array_count is None else array_count
    sources = (f'<source id="{gid}-pos"><float_array id="{gid}-pos-array" count="{n_floats}">'
               f"{flat}</float_array></source>")
    inputs = f'<input semantic="VERTEX" source="#{gid}-vtx" offset="0"/>'
    if normals:
        sources += (f'<source id="{gid}-nrm"><float_array id="{gid}-nrm-array" '
                    f'count="{3 * len(polys)}">{" ".join(["0 0 1"] * len(polys))}'
                    "</float_array></source>")
        inputs += f'<input semantic="NORMAL" source="#{gid}-nrm" offset="1"/>'

    def corners(f, q):
        return " ".join(f"{v} {f}" if normals else f"{v}" for v in q)

    n = str(len(polys)) if count is None else count
    if prim == "polylist":
        body = (f'<polylist count="{n}">{inputs}<vcount>{" ".join(str(len(q)) for q in polys)}'
                f'</vcount><p>{" ".join(corners(f, q) for f, q in enumerate(polys))}</p>'
                "</polylist>")
    elif prim == "triangles":
        body = (f'<triangles count="{n}">{inputs}<p>'
                f'{" ".join(corners(f, q) for f, q in enumerate(polys))}</p></triangles>')
    else:
        body = (f'<polygons count="{n}">{inputs}'
                + "".join(f"<p>{corners(f, q)}</p>" for f, q in enumerate(polys))
                + "</polygons>")
    return (f'<geometry id="{gid}"><mesh>{sources}<vertices id="{gid}-vtx">'
            f'<input semantic="POSITION" source="#{gid}-pos"/></vertices>{body}</mesh>'
            "</geometry>")


def sphere_geometry(gid: str, radius: str) -> str:
    return (f'<geometry id="{gid}"><extra><technique profile="CGL"><sphere>'
            f"<radius>{radius}</radius></sphere></technique></extra></geometry>")


def phong_effect(eid: str, rgb: str) -> str:
    return (f'<effect id="{eid}"><profile_COMMON><technique sid="common"><phong><diffuse>'
            f"<color>{rgb} 1</color></diffuse></phong></technique></profile_COMMON></effect>")


def cgl_effect(eid: str, inner: str, rgb: str = "0.8 0.8 0.8") -> str:
    return phong_effect(eid, rgb).replace(
        "</effect>", f'<extra><technique profile="CGL">{inner}</technique></extra></effect>')


def material(mid: str, effect_url: str) -> str:
    return f'<material id="{mid}"><instance_effect url="{effect_url}"/></material>'


def geometry_instance(url: str, material_target: str | None = None) -> str:
    bind = (f'<bind_material><technique_common><instance_material symbol="m" '
            f'target="{material_target}"/></technique_common></bind_material>'
            if material_target else "")
    return f'<instance_geometry url="{url}">{bind}</instance_geometry>'


def node(nid: str, instance: str = "", transform: str = IDENTITY, children: str = "") -> str:
    return f'<node id="{nid}" name="{nid}" type="NODE">{transform}{instance}{children}</node>'


def dae(*, nodes: str, geometries: str = "", effects: str = "", materials: str = "",
        lights: str = "", cameras: str | None = None, up: str | None = "Z_UP",
        prolog: str = "") -> str:
    asset = f"<asset><up_axis>{up}</up_axis></asset>" if up is not None else ""
    return (f'<?xml version="1.0" encoding="utf-8"?>{prolog}'
            '<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">'
            f"{asset}<library_lights>{lights}</library_lights>"
            f"<library_cameras>{camera() if cameras is None else cameras}</library_cameras>"
            f"<library_effects>{effects}</library_effects>"
            f"<library_materials>{materials}</library_materials>"
            f"<library_geometries>{geometries}</library_geometries>"
            f'<library_visual_scenes><visual_scene id="scene">{nodes}</visual_scene>'
            '</library_visual_scenes><scene><instance_visual_scene url="#scene"/></scene>'
            "</COLLADA>")


def minimal(**parts: str) -> str:
    """A valid scene: a quad floor with a phong material, a camera and a point light."""
    defaults = dict(
        geometries=mesh_geometry("floor-mesh", *QUAD),
        effects=phong_effect("floor-effect", "0.6 0.6 0.6"),
        materials=material("floor-material", "#floor-effect"),
        lights=point_light(),
        nodes=node("floor", geometry_instance("#floor-mesh", "#floor-material"))
        + node("Camera", '<instance_camera url="#cam"/>', CB_CAMERA_MATRIX)
        + node("Lamp", '<instance_light url="#lamp"/>'),
    )
    return dae(**{**defaults, **parts})


def write(folder: Path, text: str, name: str = "scene.dae") -> Path:
    path = folder / name
    fsutil.write_text(path, text)
    return path
