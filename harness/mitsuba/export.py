"""Scene → Mitsuba 3: the one mapping from our scene model to a Mitsuba scene.

`export` writes a folder (scene.xml, binary PLY meshes, export.json) without importing
Mitsuba, so a cache key or a task for another process can be made from it alone;
`load_scene` loads that same export into a live `mi.Scene`.

Every light and material maps to a plugin with the CS184 semantics of docs/design.md;
where Mitsuba's plugin differs, a Python-defined one (harness.mitsuba.plugins) takes its
place, and export.json says per light and material which semantics it uses and lists any
gap.  export.json records no file path: an export is named by its content
(`Export.digest`), so copies of one scene in two folders share their references.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.mitsuba import import_mitsuba
from renderer import fsutil
from renderer.camera import Camera
from renderer.errors import UserError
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
    MATERIAL_NAMES,
    Scene,
)
from renderer.semantics import COURSE, PHYSICAL, check

EXPORT_FORMAT = 3  # bump when the mapping changes: it is part of every cache key (3: no path)

LIGHT_SEMANTICS = {
    LIGHT_AREA: ("rectangle+area",
                 "one-sided parallelogram facing Lights.direction, radiance L, sampled by "
                 "area (pdf d²/(A|cos θ|)); opaque and reflecting nothing, as the "
                 "AreaLight's two triangles with their EmissionBSDF are in CS184's BVH "
                 "(scene/gl_scene/scene.cpp get_static_scene, scene/light.cpp)"),
    LIGHT_POINT: ("cs184_point",
                  "point: no falloff (CS184 PointLight::sample_L: radiance, pdf 1), "
                  "Python emitter cs184_point"),
    LIGHT_DIRECTIONAL: ("directional",
                        "directional: irradiance = radiance towards Lights.direction (the "
                        "direction light travels; CS184 DirectionalLight::sample_L)"),
    LIGHT_HEMISPHERE: ("cs184_hemisphere",
                       "hemisphere: radiance L from world directions with y > 0, reached "
                       "only by light sampling (CS184 InfiniteHemisphereLight has no "
                       "geometry; escaping rays are black), Python emitter cs184_hemisphere"),
}
MATERIAL_SEMANTICS = {
    MAT_DIFFUSE: ("cs184_diffuse",
                  "reflectance/π for light on the shading normal's side, seen from either "
                  "side (the staff solution never tests wo; renderer/bsdf.py, "
                  "renderer/mesh.py); Python BSDF cs184_diffuse"),
    MAT_EMISSION: ("area emitter, black BSDF",
                   "emits `emission` one-sided towards the mesh normals, reflects nothing"),
    MAT_MIRROR: ("twosided(conductor, material none)",
                 "perfect mirror on both sides, weight = reflectance (CS184 MirrorBSDF: "
                 "reflectance/|cos|, pdf 1, reflects about z whatever the side)"),
    MAT_GLASS: ("cs184_glass",
                "CS184 GlassBSDF: Schlick Fresnel, reflectance/transmittance tints, TIR "
                "reflects; Python BSDF cs184_glass"),
    MAT_REFRACTION: ("cs184_refraction",
                     "CS184 RefractionBSDF: always refracts, TIR absorbs; Python BSDF "
                     "cs184_refraction"),
    MAT_MICROFACET: ("cs184_microfacet",
                     "CS184 MicrofacetBSDF: Beckmann D, the handout's conductor Fresnel at "
                     "the light direction, starter G/Λ, zero unless viewer and light are on "
                     "the shading normal's side; Python BSDF cs184_microfacet"),
}
PYTHON_PLUGINS = {"cs184_point", "cs184_hemisphere", "cs184_diffuse", "cs184_glass",
                  "cs184_refraction", "cs184_microfacet", "cs184_moment", "cs184_course"}


# ------------------------------------------------------------------------ export

@dataclass
class Export:
    """An export in memory: scene.xml text, mesh files by relative path, export.json."""

    xml: str
    files: dict[str, bytes]
    meta: dict
    counts: dict = field(default_factory=dict)

    def digest(self) -> str:
        """sha256 over everything that is written: the identity of this Mitsuba scene."""
        h = hashlib.sha256()
        h.update(self.xml.encode())
        for name in sorted(self.files):
            h.update(name.encode() + b"\0" + hashlib.sha256(self.files[name]).digest())
        h.update(json.dumps(self.meta, sort_keys=True).encode())
        return h.hexdigest()

    def write(self, folder: str | os.PathLike) -> Path:
        """Write atomically file by file; export.json goes last and marks it complete."""
        folder = Path(folder)
        (folder / "export.json").unlink(missing_ok=True)
        meshes = folder / "meshes"
        for name, data in self.files.items():
            fsutil.write_bytes(folder / name, data)
        for stale in meshes.glob("*.ply") if meshes.is_dir() else []:
            # dot-files are temporaries of a writer racing on this folder (fsutil)
            if f"meshes/{stale.name}" not in self.files and not stale.name.startswith("."):
                stale.unlink(missing_ok=True)
        fsutil.write_text(folder / "scene.xml", self.xml)
        fsutil.write_text(folder / "export.json", json.dumps(self.meta, indent=2) + "\n")
        return folder / "scene.xml"


def _num(x: float) -> str:
    return format(float(x), ".9g")


def _vec(v) -> str:
    return ", ".join(_num(x) for x in np.asarray(v, dtype=np.float64).reshape(-1))


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def _ident(text: str, fallback: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_]+", "_", text).strip("_")
    return s or fallback


def _ply(vertices: np.ndarray, normals: np.ndarray) -> bytes:
    """Binary little-endian PLY of a triangle soup, corners with equal position and normal
    merged (normals are the per-corner shading normals of the scene)."""
    corners = np.concatenate([vertices.reshape(-1, 3), normals.reshape(-1, 3)], axis=1)
    corners = corners.astype("<f4")
    unique, inverse = np.unique(corners, axis=0, return_inverse=True)
    faces = np.empty(len(vertices), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = inverse.reshape(-1, 3)
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(unique)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              f"element face {len(vertices)}\n"
              "property list uchar int vertex_indices\nend_header\n")
    return header.encode("ascii") + np.ascontiguousarray(unique).tobytes() + faces.tobytes()


def _bsdf(root: ET.Element, scene: Scene, mid: int, course: bool) -> tuple[str, str]:
    """Declare material `mid` at the top level; returns (id, plugin description).  course:
    refraction scales radiance by the course's 1/η² (renderer.semantics)."""
    m = scene.materials
    kind = int(m.kind[mid])
    ident = f"mat{mid}_{_ident(m.names[mid] if mid < len(m.names) else '', 'm')}"
    plugin = MATERIAL_SEMANTICS[kind][0]
    if kind == MAT_DIFFUSE:
        node = _sub(root, "bsdf", type="cs184_diffuse", id=ident)
        _sub(node, "rgb", name="reflectance", value=_vec(m.reflectance[mid]))
    elif kind == MAT_EMISSION:
        node = _sub(root, "bsdf", type="diffuse", id=ident)
        _sub(node, "rgb", name="reflectance", value="0, 0, 0")
    elif kind == MAT_MIRROR:
        outer = _sub(root, "bsdf", type="twosided", id=ident)
        inner = _sub(outer, "bsdf", type="conductor")
        _sub(inner, "string", name="material", value="none")
        _sub(inner, "rgb", name="specular_reflectance", value=_vec(m.reflectance[mid]))
    elif kind == MAT_GLASS:
        node = _sub(root, "bsdf", type="cs184_glass", id=ident)
        _sub(node, "float", name="ior", value=_num(m.ior[mid]))
        _sub(node, "rgb", name="reflectance", value=_vec(m.reflectance[mid]))
        _sub(node, "rgb", name="transmittance", value=_vec(m.transmittance[mid]))
        _sub(node, "float", name="eta_power", value="-2" if course else "2")
    elif kind == MAT_REFRACTION:
        node = _sub(root, "bsdf", type="cs184_refraction", id=ident)
        _sub(node, "float", name="ior", value=_num(m.ior[mid]))
        _sub(node, "rgb", name="transmittance", value=_vec(m.transmittance[mid]))
        _sub(node, "float", name="eta_power", value="-2" if course else "2")
    elif kind == MAT_MICROFACET:
        node = _sub(root, "bsdf", type="cs184_microfacet", id=ident)
        _sub(node, "float", name="alpha", value=_num(m.alpha[mid]))
        _sub(node, "rgb", name="eta", value=_vec(m.eta[mid]))
        _sub(node, "rgb", name="k", value=_vec(m.k[mid]))
    else:
        raise UserError(f"material {mid} has unknown kind {kind}", where="mitsuba export")
    return ident, plugin


def _emits(scene: Scene, mid: int, course: bool = False) -> bool:
    """Whether material `mid` gets an area emitter (never under the course semantics,
    whose emissive meshes emit nothing)."""
    return (not course and int(scene.materials.kind[mid]) == MAT_EMISSION
            and bool(np.any(scene.materials.emission[mid] > 0)))


def joint_gap(scene: Scene) -> str | None:
    """Why the course export of `scene` should not also render its physical truth, or None.
    The two exports differ only in their integrator unless a material or an emitter is
    exported differently: the course's refraction scale and emissive meshes that emit
    nothing (renderer.semantics).  And the joint pass estimates physics by next-event
    estimation alone, which on a glossy microfacet surface finds the light's highlight only
    through rare light samples: on CBspheres_microfacet_al_ag `-m 2` (48×36 of the 480×360
    view, 1,024 spp each) its physical part read 0.3% below `path`'s, rejected at α = 10⁻³,
    where MIS is light-tailed.  Where either holds the truths get a pass each."""
    used = {int(x) for x in scene.tri_material} | {int(x) for x in scene.sphere_material}
    kinds = {int(scene.materials.kind[mid]) for mid in used if mid < len(scene.materials)}
    if kinds & {MAT_GLASS, MAT_REFRACTION}:
        return "refraction scales radiance differently under the two truths"
    if MAT_MICROFACET in kinds:
        return "next-event estimation alone is heavy-tailed on glossy surfaces; path's MIS is not"
    if any(_emits(scene, mid) for mid in used if mid < len(scene.materials)):
        return "its emissive surfaces light the scene only under physics"
    return None


def _mesh_groups(scene: Scene) -> list[tuple[str, np.ndarray]]:
    """(name, triangle indices) per mesh range and material."""
    ranges = scene.mesh_ranges or ([(0, scene.n_triangles)] if scene.n_triangles else [])
    names = scene.mesh_names or [f"mesh{i}" for i in range(len(ranges))]
    groups = []
    for i, (start, end) in enumerate(ranges):
        idx = np.arange(start, end)
        mats = scene.tri_material[idx]
        for mid in np.unique(mats):
            name = names[i] if i < len(names) else f"mesh{i}"
            groups.append((f"{name}#{int(mid)}", idx[mats == mid]))
    return groups


def _camera_notes(scene: Scene, camera: Camera) -> list[str]:
    """Mitsuba clips at planes z = near/far; CS184 at distances near/far along each ray.
    Say so where the objects come close enough to either for that to matter."""
    lo, hi = scene.bbox()
    if not np.all(np.isfinite(lo)):
        return []
    d_min = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - camera.position,
                                                            camera.position - hi))))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    d_max = float(np.max(np.linalg.norm(corners - camera.position, axis=1)))
    th, tv = camera.tan_half()
    cos_edge = 1.0 / math.sqrt(1.0 + th * th + tv * tv)
    if d_min < camera.nclip / cos_edge or d_max > camera.fclip:
        return [f"objects lie between {d_min:.4g} and {d_max:.4g} from the camera: Mitsuba's "
                f"clip planes (near {camera.nclip:g}, far {camera.fclip:g}) can cut "
                "differently from CS184's clip distances"]
    return []


def build_export(scene: Scene, camera: Camera, *, max_depth: int | None = None,
                 integrator: str = "path", spp: int = 16, seed: int = 0,
                 semantics: str = PHYSICAL, accumulate: bool = True,
                 hemisphere: bool = False, physical_too: bool = False,
                 minus_depth: int | None = None) -> Export:
    """The Mitsuba scene for `scene` seen by `camera`, in memory (see `export`).

    Under the physical semantics the integrator is `path` ("path") or `path` with moments
    ("moment"), and accumulate/hemisphere are left to harness.plan.mitsuba_meaning.  Under
    the course semantics it is always cs184_course (moments included), which renders the
    course's estimator itself: max_depth m, only bounce m unless accumulate, hemisphere
    sampling of direct light; emissive meshes get no emitter and refraction the course's
    scale (renderer.semantics).  physical_too (course only, where `joint_gap` finds none):
    cs184_course also gives the physical truth from the same paths.  minus_depth
    (physical "moment" only): the image is that of max_depth minus that of this CS184
    depth, on one random stream (cs184_moment's `minus_depth`)."""
    if physical_too and (why := joint_gap(scene) if check(semantics) == COURSE
                         else "not the course truth"):
        raise ValueError(f"no joint export here: {why}")
    if integrator not in ("path", "moment"):
        raise ValueError(f"integrator must be 'path' or 'moment', not {integrator!r}")
    course = check(semantics) == COURSE
    if minus_depth is not None and (course or integrator != "moment"):
        raise ValueError("minus_depth needs the physical moment integrator")
    notes: list[str] = []
    plugins: set[str] = set()
    root = ET.Element("scene", version="3.0.0")

    depth = -1 if max_depth is None else int(max_depth) + 1
    if course:
        if max_depth is None:
            raise ValueError("the course integrator needs a max depth")
        integ = _sub(root, "integrator", type="cs184_course")
        _sub(integ, "integer", name="depth", value=int(max_depth))
        _sub(integ, "boolean", name="accumulate", value=str(bool(accumulate)).lower())
        _sub(integ, "boolean", name="hemisphere", value=str(bool(hemisphere)).lower())
        if physical_too:
            _sub(integ, "boolean", name="physical", value="true")
        plugins.add("cs184_course")
    else:
        integ = _sub(root, "integrator",
                     type="path" if integrator == "path" else "cs184_moment")
        _sub(integ, "integer", name="max_depth", value=depth)
        _sub(integ, "boolean", name="hide_emitters", value="false")
        if minus_depth is not None:
            _sub(integ, "integer", name="minus_depth", value=int(minus_depth) + 1)
        if integrator == "moment":
            plugins.add("cs184_moment")

    sensor = _sub(root, "sensor", type="perspective")
    _sub(sensor, "string", name="fov_axis", value="x")
    _sub(sensor, "float", name="fov", value=_num(camera.hfov))
    _sub(sensor, "float", name="near_clip", value=_num(camera.nclip))
    _sub(sensor, "float", name="far_clip", value=_num(camera.fclip))
    to_world = _sub(sensor, "transform", name="to_world")
    _sub(to_world, "lookat", origin=_vec(camera.position),
         target=_vec(camera.position + camera.forward), up=_vec(camera.up))
    sampler = _sub(sensor, "sampler", type="independent")
    _sub(sampler, "integer", name="sample_count", value=int(spp))
    _sub(sampler, "integer", name="seed", value=int(seed) % 2**32)
    film = _sub(sensor, "film", type="hdrfilm")
    _sub(film, "integer", name="width", value=camera.width)
    _sub(film, "integer", name="height", value=camera.height)
    _sub(film, "string", name="pixel_format", value="rgb")
    _sub(film, "string", name="component_format", value="float32")
    _sub(film, "rfilter", type="box")
    notes += _camera_notes(scene, camera)

    used = sorted({int(x) for x in scene.tri_material} | {int(x) for x in scene.sphere_material})
    mat_ids, materials_meta = {}, []
    for mid in used:
        if mid >= len(scene.materials):
            raise UserError(f"material id {mid} is not in the materials table",
                            where="mitsuba export")
        mat_ids[mid], plugin = _bsdf(root, scene, mid, course)
        kind = int(scene.materials.kind[mid])
        plugins |= {p for p in PYTHON_PLUGINS if p in plugin}
        materials_meta.append({"id": mat_ids[mid], "name": scene.materials.names[mid]
                               if mid < len(scene.materials.names) else "",
                               "kind": MATERIAL_NAMES[kind], "plugin": plugin,
                               "semantics": MATERIAL_SEMANTICS[kind][1]})
        if kind == MAT_EMISSION and _emits(scene, mid, course):
            notes.append(f"material {mat_ids[mid]}: emissive mesh exported as a one-sided "
                         "area emitter that lights the scene.  Our renderer never samples "
                         "emissive meshes as lights: it adds their emission, one-sided "
                         "towards the shading normal, only where a camera, delta-bounce or "
                         "hemisphere ray hits them, so ours and this reference agree only "
                         "at max depth 0 (harness.plan leaves the deeper configs out).  The "
                         "course's code makes them emit nothing (renderer.semantics)")

    files: dict[str, bytes] = {}
    shapes_meta = []
    surface_emitters = 0
    for name, idx in _mesh_groups(scene):
        mid = int(scene.tri_material[idx[0]])
        fname = f"meshes/{len(shapes_meta):03d}_{_ident(name, 'mesh')}.ply"
        files[fname] = _ply(scene.tri_vertices[idx], scene.tri_normals[idx])
        shape = _sub(root, "shape", type="ply", id=f"shape{len(shapes_meta)}")
        _sub(shape, "string", name="filename", value=fname)
        _sub(shape, "boolean", name="face_normals", value="false")
        _sub(shape, "ref", id=mat_ids[mid])
        if _emits(scene, mid, course):
            em = _sub(shape, "emitter", type="area")
            _sub(em, "rgb", name="radiance", value=_vec(scene.materials.emission[mid]))
            surface_emitters += 1
        shapes_meta.append({"id": f"shape{len(shapes_meta)}", "file": fname, "name": name,
                            "triangles": int(len(idx)), "material": mat_ids[mid]})
    for i in range(scene.n_spheres):
        mid = int(scene.sphere_material[i])
        shape = _sub(root, "shape", type="sphere", id=f"sphere{i}")
        _sub(shape, "point", name="center", value=_vec(scene.sphere_center[i]))
        _sub(shape, "float", name="radius", value=_num(scene.sphere_radius[i]))
        _sub(shape, "ref", id=mat_ids[mid])
        if _emits(scene, mid, course):
            em = _sub(shape, "emitter", type="area")
            _sub(em, "rgb", name="radiance", value=_vec(scene.materials.emission[mid]))
            surface_emitters += 1
        shapes_meta.append({"id": f"sphere{i}", "material": mat_ids[mid]})

    lights_meta = []
    lo, hi = scene.bbox(with_area_lights=True)
    for i in range(len(scene.lights)):
        kind = int(scene.lights.kind[i])
        lights_meta.append(_light(root, scene, i, (lo, hi), notes))
        plugins |= {p for p in PYTHON_PLUGINS if p == LIGHT_SEMANTICS[kind][0]}

    ET.indent(root)
    xml = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode")
    n_area = scene.lights.count(LIGHT_AREA)
    counts = {"shapes": len(shapes_meta) + n_area,
              "emitters": len(scene.lights) + surface_emitters}
    meta = {
        "format": EXPORT_FORMAT,
        "load": "from harness.mitsuba import import_mitsuba; "
                "import_mitsuba().load_file('scene.xml')  (registers the Python plugins)",
        "python_plugins": sorted(plugins),
        "semantics": semantics,
        "integrator": {"type": integ.get("type"), "max_depth": depth,
                       "cs184_max_ray_depth": max_depth, "hide_emitters": False,
                       "accumulate": bool(accumulate) if course else None,
                       "hemisphere": bool(hemisphere) if course else None,
                       "semantics": ("the course's estimator (cs184_course): next-event "
                                     "estimation only, emission where the staff solution "
                                     "adds it, the starter code's area-light weights"
                                     if course else
                                     "Mitsuba path tracing with MIS; CS184 adds emission "
                                     "only through light sampling after the first hit: "
                                     "same expectation")},
        "camera": {"position": camera.position.tolist(), "target": camera.target.tolist(),
                   "up": camera.up.tolist(), "hfov": camera.hfov, "vfov": camera.vfov,
                   "width": camera.width, "height": camera.height, "fov_axis": "x",
                   "film": "hdrfilm, box rfilter: one sample = one point in its pixel"},
        "sampler": {"type": "independent", "spp": int(spp), "seed": int(seed)},
        "counts": counts,
        "materials": materials_meta,
        "lights": lights_meta,
        "shapes": shapes_meta,
        "notes": notes,
    }
    if physical_too:  # only here, so that every other export keeps its digest
        meta["integrator"]["physical_too"] = True
    if minus_depth is not None:  # likewise
        meta["integrator"]["minus_cs184_max_ray_depth"] = int(minus_depth)
    return Export(xml, files, meta, counts)


def _light(root: ET.Element, scene: Scene, i: int, bbox, notes: list[str]) -> dict:
    L = scene.lights
    kind = int(L.kind[i])
    name = L.names[i] if i < len(L.names) else f"light{i}"
    radiance = _vec(L.radiance[i])
    if kind == LIGHT_AREA:
        n = np.asarray(L.direction[i], dtype=np.float64)
        dx, dy = np.asarray(L.dim_x[i], np.float64), np.asarray(L.dim_y[i], np.float64)
        cross = np.cross(dx, dy)
        area = float(np.linalg.norm(cross))
        if area <= 1e-12 or np.linalg.norm(n) == 0:
            raise UserError(f"area light {name!r} has zero area or no direction",
                            where="mitsuba export")
        n = n / np.linalg.norm(n)
        if abs(float(np.dot(cross / area, n))) < 1 - 1e-6 or abs(np.dot(dx, dy)) > 1e-9 * area:
            notes.append(f"area light {name!r}: not a rectangle perpendicular to its "
                         "direction; Mitsuba emits along the plane normal, CS184 weights by "
                         "cos to `direction` and uses |dim_x|·|dim_y| as the area")
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = dx / 2, dy / 2, n, L.position[i]
        shape = _sub(root, "shape", type="rectangle", id=f"arealight{i}")
        tr = _sub(shape, "transform", name="to_world")
        _sub(tr, "matrix", value=" ".join(_num(x) for x in m.reshape(-1)))
        bsdf = _sub(shape, "bsdf", type="diffuse")
        _sub(bsdf, "rgb", name="reflectance", value="0, 0, 0")
        em = _sub(shape, "emitter", type="area")
        _sub(em, "rgb", name="radiance", value=radiance)
    elif kind == LIGHT_POINT:
        em = _sub(root, "emitter", type="cs184_point", id=f"light{i}")
        _sub(em, "point", name="position", value=_vec(L.position[i]))
        _sub(em, "rgb", name="radiance", value=radiance)
    elif kind == LIGHT_DIRECTIONAL:
        em = _sub(root, "emitter", type="directional", id=f"light{i}")
        _sub(em, "vector", name="direction", value=_vec(L.direction[i]))
        _sub(em, "rgb", name="irradiance", value=radiance)
    elif kind == LIGHT_HEMISPHERE:
        lo, hi = bbox
        finite = np.all(np.isfinite(lo))
        center = (lo + hi) / 2 if finite else np.zeros(3)
        radius = float(np.linalg.norm(hi - lo)) / 2 if finite else 1.0
        em = _sub(root, "emitter", type="cs184_hemisphere", id=f"light{i}")
        _sub(em, "rgb", name="radiance", value=radiance)
        _sub(em, "point", name="center", value=_vec(center))
        _sub(em, "float", name="radius", value=_num(max(radius, 1e-3)))
    else:
        raise UserError(f"light {name!r} has unknown kind {kind}", where="mitsuba export")
    plugin, semantics = LIGHT_SEMANTICS[kind]
    return {"name": name, "kind": LIGHT_NAMES[kind], "plugin": plugin, "semantics": semantics}


def export(scene: Scene, camera: Camera, folder: str | os.PathLike, *,
           max_depth: int | None = None, integrator: str = "path", spp: int = 16,
           seed: int = 0, semantics: str = PHYSICAL) -> Path:
    """Write folder/scene.xml, folder/meshes/*.ply and folder/export.json; returns the
    path of scene.xml.

    max_depth is CS184's max ray depth m (None: unbounded); Mitsuba gets m + 1.
    integrator "moment" wraps `path` in cs184_moment (per-channel second moments as AOVs).
    """
    return build_export(scene, camera, max_depth=max_depth, integrator=integrator, spp=spp,
                        seed=seed, semantics=semantics).write(folder)


def load_export(folder: str | os.PathLike):
    """Load an exported folder into a live mi.Scene, on this thread.

    Not in parallel: twice in long runs (2026-12-24: the report and the injected bench,
    after many renders) a load failed in the parser with `basic_string::_M_create` while
    instantiating a built-in plugin (a sampler, a directional emitter), the mark of a
    corrupted heap; cs184_moment's one-stream pass instantiates two nested `path`
    integrators from inside the parser.  300 loads in a loop did not reproduce it, so the
    cause is not known; loading serially takes the parser's worker threads out of it, and
    a load took 2 ms either way on the largest cached export."""
    mi = import_mitsuba()
    return mi.load_file(str(Path(folder) / "scene.xml"), parallel=False)


def load_scene(scene: Scene, camera: Camera, **options):
    """The same scene as a live mi.Scene, through the one mapping (`export`)."""
    with tempfile.TemporaryDirectory(prefix="cs184-mitsuba-") as tmp:
        export(scene, camera, tmp, **options)
        return load_export(tmp)
