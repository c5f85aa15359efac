"""The Supermarket object set: catalogue, committed shapes and hulls, physics on a table, import.

The committed files under objects/ are loaded, not rebuilt (CoACD on all 20 takes about a minute); one build
of a small object goes into a temporary folder and must reproduce the committed files exactly.
"""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rig.config import PhysicsConfig, ProtocolConfig
from rig.errors import InputError
from rig.model import objects as O
from rig.model.objects import hulls, meshio
from rig.model.objects.folder import write_folder

# facts §2: the dataset's ids and names (lower case) and the published heights (m).
DATASET_NAMES = {
    1: "fish_flakes", 2: "sunscreen_roll_on", 3: "bathroom_cleaner", 4: "bubbles", 5: "burger_sauce",
    6: "nail_polish_remover", 7: "diced_tomatoes_can", 8: "hazelnut_spread", 9: "intimate_wash",
    10: "dishwashing_liquid", 11: "glow_sticks", 12: "dishwasher_powder", 13: "chest_rub_ointment",
    14: "gel_nail_polish_remover", 15: "toilet_cleaner", 16: "soap_box", 17: "bbq_sauce", 18: "water_crackers",
    19: "salt", 20: "sunscreen_tube",
}
PUBLISHED_HEIGHTS_M = {1: .115, 2: .107, 3: .257, 4: .101, 5: .156, 6: .145, 7: .108, 8: .102, 9: .177, 10: .208,
                   12: .218, 13: .069, 14: .125, 15: .244, 16: .183, 19: .204}

# facts §2, the product photos: the widest front width (mm) of the 14 photographed objects, as a fraction of
# the height for the BBQ sauce (its height is not published), and where the photo's printed content is.
PHOTO_WIDEST_MM = {1: 60.0, 3: 111.0, 5: 80.0, 7: 73.0, 8: 75.0, 9: 70.0, 10: 92.0, 12: 126.0, 13: 60.0,
                   14: 39.0, 15: 91.0, 16: 53.5, 19: 81.0}
PHOTO_WIDEST_PER_HEIGHT = {17: 0.32}
PHOTOGRAPHED = set(PHOTO_WIDEST_MM) | set(PHOTO_WIDEST_PER_HEIGHT)
PHOTO_TOLERANCE_MM = 3.0         # perspective leaves a photo width 1-2 mm uncertain (facts §2)
MATERIALS = {"pet", "hdpe", "pp", "cardboard", "tinplate", "glass"}

HULL_PROTRUSION_BOUND_MM = 3.0   # hull surface outside the visual solid, at most this far from it
HULL_GAP_BOUND_MM = 1.5          # visual surface outside every hull, at most this deep (= the weld radius)
MAX_HULLS = 16
MAX_VISUAL_FACES = 6000

NAMES = [DATASET_NAMES[i] for i in range(1, 21)]


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


def _table_scene(obj: O.ObjectModel) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A plane at z = 0 and the object on a free joint, with the rig's physics options (PhysicsConfig:
    elliptic cones, impratio 10, 2 ms timestep, implicitfast, no-slip iterations)."""
    p = PhysicsConfig()
    spec = mujoco.MjSpec()
    spec.option.timestep = p.timestep_s
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = p.impratio
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.noslip_iterations = p.noslip_iterations
    spec.option.iterations = p.solver_iterations
    spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.01])
    O.attach_object(spec, obj)
    model = spec.compile()
    return model, mujoco.MjData(model)


def _world_hull_vertices(obj, data, body_id) -> np.ndarray:
    R = data.xmat[body_id].reshape(3, 3)
    return np.vstack([np.asarray(v) @ R.T for v, _ in obj.hulls]) + data.xpos[body_id]


# --------------------------------------------------------------------------------------------- catalogue


def test_catalogue_has_the_datasets_objects():
    rows = O.catalog()
    builtin = [r for r in rows if r["catalog_file"] == O.CATALOG_FILE]
    assert {r["id"]: r["name"] for r in builtin} == DATASET_NAMES
    assert [r["id"] for r in rows] == sorted(r["id"] for r in rows)
    for r in builtin:
        assert r["source"] == "estimated"
        assert r["mass_kg"] > 0 and r["mass_note"].startswith("estimate")
        assert r["shape_note"].startswith("photo" if r["id"] in PHOTOGRAPHED else "estimate")
        assert r["friction_note"] and r["material_note"]
        if r["id"] in PUBLISHED_HEIGHTS_M:
            assert r["height_source"] == "published" and r["height_m"] == PUBLISHED_HEIGHTS_M[r["id"]]
        else:
            assert r["height_source"].startswith("estimate: ")
    listed = O.list_objects_json()
    assert all(set(r) == {"id", "name", "height_m", "mass_kg", "hulls", "source"} for r in listed)
    assert all(1 <= r["hulls"] <= MAX_HULLS for r in listed)


def test_every_dimension_says_where_it_comes_from():
    """Each length or angle of a recipe has a source beside it; the photographed objects cite the photo for
    their widths, the others cite no photo."""
    for r in O.catalog():
        if r["catalog_file"] != O.CATALOG_FILE:
            continue
        shape = r["shape"]
        dims = [k for k in shape if k.endswith("_m") or k.endswith("_deg")]
        assert dims
        kinds = set()
        for k in dims:
            src = shape[k[: k.rindex("_")] + "_source"]
            kind, _, detail = src.partition(":")
            assert kind in ("published", "photo", "estimate"), (r["name"], k, src)
            assert kind == "published" or detail.strip(), (r["name"], k, src)
            kinds.add(kind)
        width_key = next(k for k in ("width_m", "body_width_m", "diameter_m") if k in shape)
        if r["id"] in PHOTOGRAPHED:
            assert shape[width_key[:-2] + "_source"].startswith("photo: "), r["name"]
        else:
            assert "photo" not in kinds, r["name"]


def test_every_object_has_a_material():
    for r in O.catalog():
        assert r["material"] in MATERIALS, r["name"]
        obj = O.load_object(r["name"])
        assert obj.material == r["material"]
        assert obj.extra["meta"]["material"] == r["material"]
    assert O.box_object().material == "pp"


@pytest.mark.parametrize("obj_id", sorted(PHOTOGRAPHED))
def test_front_width_matches_the_photo_table(obj_id):
    """The widest front-view extent (the object frame's x: its longest horizontal extent) is the photo's."""
    obj = O.load_object(str(obj_id))
    V = obj.visual_vertices
    width_mm = float(V[:, 0].max() - V[:, 0].min()) * 1000
    if obj_id in PHOTO_WIDEST_MM:
        assert abs(width_mm - PHOTO_WIDEST_MM[obj_id]) <= PHOTO_TOLERANCE_MM, width_mm
    else:
        assert abs(width_mm / (obj.height_m * 1000) - PHOTO_WIDEST_PER_HEIGHT[obj_id]) <= 0.01


def _width_at(obj, z: float) -> float:
    """The widest horizontal extent (m) of the visual mesh's cross-section at height z."""
    mesh = trimesh.Trimesh(obj.visual_vertices, obj.visual_faces, process=False)
    P = mesh.section(plane_origin=[0.0, 0.0, z], plane_normal=[0.0, 0.0, 1.0]).vertices
    return float(max(np.ptp(P[:, 0]), np.ptp(P[:, 1])))


def test_dishwasher_powder_is_a_jug_with_an_open_handle_loop():
    obj = O.load_object("dishwasher_powder")
    shape = next(r for r in O.catalog() if r["name"] == "dishwasher_powder")["shape"]
    mesh = trimesh.Trimesh(obj.visual_vertices, obj.visual_faces, process=False)
    assert mesh.euler_number == 0                         # one through-hole: the handle loop
    ext = np.ptp(obj.visual_vertices, axis=0)
    assert ext[0] > shape["body_width_m"] + 0.04          # the handle reaches 50 mm past the body
    # the hole: a line front to back through its centre meets neither the visual mesh nor any hull
    x_hole = ext[0] / 2 - (shape["width_m"] - shape["body_width_m"]) + shape["hole_width_m"] / 2
    z_hole = (shape["hole_bottom_z_m"] + shape["hole_top_z_m"]) / 2
    for side in (-1.0, 1.0):                              # the handle is at +x or -x after the frame's turn
        origin = np.array([[side * x_hole, -0.2, z_hole]])
        if not mesh.ray.intersects_any(origin, np.array([[0.0, 1.0, 0.0]]))[0]:
            break
    else:
        raise AssertionError("no open hole through the handle")
    p = np.array([side * x_hole, 0.0, z_hole])
    for v, _ in obj.hulls:
        eq = scipy_hull_equations(v)
        assert np.any(p @ eq[:, :3].T + eq[:, 3] > 1e-4), "a hull fills the handle's hole"
    # a screw cap on top
    assert "cap" in obj.part_names


def scipy_hull_equations(v: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull
    return ConvexHull(np.asarray(v)).equations


def test_salt_is_a_tapered_bottle_widest_at_its_base():
    obj = O.load_object("salt")
    h = obj.height_m
    assert _width_at(obj, 0.15 * h) > _width_at(obj, 0.85 * h) + 0.015
    assert _width_at(obj, 0.15 * h) > _width_at(obj, 0.5 * h) > _width_at(obj, 0.85 * h)


def test_burger_sauce_stands_on_its_cap():
    obj = O.load_object("burger_sauce")
    cap = obj.part_names.index("cap")
    V, F = obj.visual_vertices, obj.visual_faces
    cap_z = V[F[np.asarray(obj.visual_face_part) == cap]][..., 2]
    body_z = V[F[np.asarray(obj.visual_face_part) != cap]][..., 2]
    assert cap_z.min() < 1e-6 and body_z.max() > obj.height_m - 1e-6 and cap_z.max() < 0.3 * obj.height_m


def test_soap_box_is_the_photos_flat_carton():
    ext = np.ptp(O.load_object("soap_box").visual_vertices, axis=0) * 1000
    assert np.allclose(ext, [53.5, 50.0, 183.0], atol=0.01)


def _catalogue_with(tmp_path, edit) -> Path:
    """A copy of the catalogue with one entry edited by ``edit(entry_dict)`` (via tomli_w)."""
    import tomli_w
    data = tomllib.loads((O.OBJECTS_DIR / O.CATALOG_FILE).read_text())
    edit(data["object"])
    (tmp_path / O.CATALOG_FILE).write_text(tomli_w.dumps(data))
    return tmp_path


@pytest.mark.parametrize("edit,message", [
    (lambda objs: objs[0].update(colour=[1, 0, 0]), r"colour: unknown key"),
    (lambda objs: objs[0]["shape"].update(cap_diamter_m=0.06), r"cap_diamter_m: not a key"),
    (lambda objs: objs[0]["shape"].pop("width_source"), r"width_m: no width_source"),
    (lambda objs: objs[0]["shape"].update(width_source="guess"), r"width_source = 'guess'"),
    (lambda objs: objs[0]["shape"].update(width_source="photo"), r"needs its detail"),
    (lambda objs: objs[0]["shape"].update(spout_source="photo: 3 mm"), r"spout_source: no dimension"),
    (lambda objs: objs[0].update(material="steel"), r"material = 'steel'"),
    (lambda objs: objs[0].pop("material"), r"missing key 'material'"),
    (lambda objs: objs[0].update(height_source="from the web"), r"height_source"),
])
def test_catalogue_refuses_unknown_keys_missing_sources_and_bad_materials(tmp_path, edit, message):
    d = _catalogue_with(tmp_path, edit)
    with pytest.raises(InputError, match=message):
        O.catalog(d)


def test_catalogue_reads_the_legacy_height_source(tmp_path):
    d = _catalogue_with(tmp_path, lambda objs: objs[0].update(height_source="measured"))
    assert O.catalog(d)[0]["height_source"] == "published"


def test_resolve_objects():
    assert O.resolve_objects("all")[:20] == NAMES
    assert O.resolve_objects("7,19") == ["diced_tomatoes_can", "salt"]
    assert O.resolve_objects(" salt , 7, salt") == ["salt", "diced_tomatoes_can"]
    for bad, word in (("tomatoes", "tomatoes"), ("99", "99"), ("salt,,7", "empty"), ("", "expected")):
        with pytest.raises(InputError, match=word):
            O.resolve_objects(bad)


# --------------------------------------------------------------------------------------------- shapes


@pytest.mark.parametrize("name", NAMES)
def test_committed_object_loads_with_real_height_mass_and_frame(name):
    obj = O.load_object(name)
    entry = next(r for r in O.catalog() if r["name"] == name)
    V, F = obj.visual_vertices, obj.visual_faces
    mesh = trimesh.Trimesh(V, F, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert len(F) <= MAX_VISUAL_FACES
    lo, hi = V.min(axis=0), V.max(axis=0)
    height = hi[2] - lo[2]
    if obj.id in PUBLISHED_HEIGHTS_M:
        assert abs(height - PUBLISHED_HEIGHTS_M[obj.id]) <= 0.005
    assert abs(height - entry["height_m"]) < 1e-5 and abs(obj.height_m - height) < 1e-5
    # object frame: bottom centre of the bounding box at the origin, x along the longest horizontal extent
    assert abs(lo[2]) < 1e-7
    assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-6)
    assert hi[0] - lo[0] >= hi[1] - lo[1] - 1e-7
    # mass as catalogued; centre of mass and inertia of the solid mesh (not a shell) of that mass
    assert obj.mass_kg == entry["mass_kg"]
    com, inertia = O.mass_properties(V, F, obj.mass_kg)
    assert np.allclose(obj.com_m, com, atol=1e-6)
    assert np.allclose(obj.inertia_kgm2, inertia, rtol=1e-4, atol=1e-10)
    pts, _ = trimesh.sample.sample_surface(mesh, 20000, seed=0)      # the same mass spread as a shell
    r = pts - com
    shell = obj.mass_kg * (np.eye(3) * (r * r).sum(1).mean() - (r[:, :, None] * r[:, None, :]).mean(0))
    assert np.trace(inertia) < 0.95 * np.trace(shell)                  # a solid, not a shell
    assert np.all(np.linalg.eigvalsh(obj.inertia_kgm2) > 0)
    # colour parts cover every face
    assert sum(len(f) for _, _, f in obj.visual_parts()) == len(F)


@pytest.mark.parametrize("name", NAMES)
def test_hulls_are_close_to_the_visual_surface(name):
    obj = O.load_object(name)
    assert 1 <= obj.n_hulls <= MAX_HULLS
    for v, f in obj.hulls:   # each hull convex and closed
        h = trimesh.Trimesh(v, f, process=False)
        assert h.is_watertight and h.volume > 0
        assert abs(h.volume - h.convex_hull.volume) < 1e-4 * h.volume
    protrusion_mm, gap_mm = hulls.hull_fit_mm(obj.hulls, obj.visual_vertices, obj.visual_faces,
                                              n_samples=1200, seed=7)
    assert protrusion_mm <= HULL_PROTRUSION_BOUND_MM
    assert gap_mm <= HULL_GAP_BOUND_MM
    assert obj.extra["meta"]["hull_protrusion_mm"] <= HULL_PROTRUSION_BOUND_MM


def test_attach_object_builds_hull_and_coloured_visual_geoms():
    obj = O.load_object("diced_tomatoes_can")
    model, _ = _table_scene(obj)
    body = model.body(O.OBJECT_BODY)
    assert math.isclose(body.mass[0], obj.mass_kg)
    names = [model.geom(i).name for i in range(model.ngeom)]
    assert sum(n.startswith("object_hull_") for n in names) == obj.n_hulls
    assert "object_visual" in names and "object_visual_1" in names      # label and rims
    assert model.jnt_type[model.joint(O.OBJECT_JOINT).id] == mujoco.mjtJoint.mjJNT_FREE


# --------------------------------------------------------------------------------------------- physics


@pytest.mark.parametrize("name", NAMES)
def test_upright_object_stays_upright_and_drop_comes_to_rest(name):
    obj = O.load_object(name)
    model, data = _table_scene(obj)
    bid = model.body(O.OBJECT_BODY).id
    proto = ProtocolConfig()
    dt = model.opt.timestep

    # upright on the table: stays put and upright
    data.qpos[:7] = [0.0, 0.0, 0.0005, 1.0, 0.0, 0.0, 0.0]
    for _ in range(int(1.5 / dt)):
        mujoco.mj_step(model, data)
    tilt_deg = math.degrees(math.acos(min(1.0, data.xmat[bid].reshape(3, 3)[2, 2])))
    assert tilt_deg < 1.0
    assert np.linalg.norm(data.qpos[:2]) < 0.002
    assert np.linalg.norm(data.qvel[:3]) < proto.settle_linear_m_s
    assert np.linalg.norm(data.qvel[3:6]) < proto.settle_angular_rad_s

    # dropped from 20 cm (lowest point) in two random orientations: at rest, no jitter, no penetration
    for k in range(2):
        rng = np.random.default_rng(1000 * obj.id + k)
        rot = Rotation.random(random_state=rng)
        mujoco.mj_resetData(model, data)
        low = min((np.asarray(v) @ rot.as_matrix().T)[:, 2].min() for v, _ in obj.hulls)
        x, y, z, w = rot.as_quat()
        data.qpos[:7] = [0.0, 0.0, proto.drop_height_m - low, w, x, y, z]
        steps = int(4.0 / dt)
        tail = int(0.3 / dt)
        v_tail, w_tail = 0.0, 0.0
        for i in range(steps):
            mujoco.mj_step(model, data)
            if i >= steps - tail:
                v_tail = max(v_tail, float(np.linalg.norm(data.qvel[:3])))
                w_tail = max(w_tail, float(np.linalg.norm(data.qvel[3:6])))
        assert v_tail < proto.settle_linear_m_s, f"{name} drop {k}: still moving at {v_tail:.4f} m/s"
        assert w_tail < proto.settle_angular_rad_s, f"{name} drop {k}: still turning at {w_tail:.3f} rad/s"
        assert _world_hull_vertices(obj, data, bid)[:, 2].min() > -0.002
        assert data.ncon > 0 and min(c.dist for c in data.contact[:data.ncon]) > -0.002


# --------------------------------------------------------------------------------------------- build


def test_build_reproduces_the_committed_files(tmp_path):
    shutil.copy(O.OBJECTS_DIR / O.CATALOG_FILE, tmp_path / O.CATALOG_FILE)
    stats = O.build_objects(["glow_sticks"], objects_dir=tmp_path)
    assert [s["name"] for s in stats] == ["glow_sticks"]
    assert 1 <= stats[0]["hulls"] <= MAX_HULLS and stats[0]["hausdorff_mm"] <= HULL_PROTRUSION_BOUND_MM
    for fname in (O.VISUAL_FILE, O.HULLS_FILE, O.META_FILE):
        assert (tmp_path / "glow_sticks" / fname).read_bytes() == \
            (O.OBJECTS_DIR / "glow_sticks" / fname).read_bytes(), fname
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]    # no temporary folders left


# --------------------------------------------------------------------------------------------- import


def _write_mm_copy(obj: O.ObjectModel, path: Path, yaw_deg: float, offset_mm=(123.0, -45.0, 67.0)) -> None:
    """The object's visual mesh in millimetres, turned about z and moved, as a file trimesh can write."""
    R = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    V = (obj.visual_vertices * 1000.0) @ R.T + np.array(offset_mm)
    trimesh.Trimesh(V, obj.visual_faces, process=False).export(path)


@pytest.mark.parametrize("name,yaw_deg,suffix", [pytest.param("sunscreen_tube", 90.0, ".stl", marks=pytest.mark.slow),
                                            ("soap_box", 30.0, ".ply")])
def test_import_of_a_built_mesh_in_millimetres_gives_it_back(tmp_path, name, yaw_deg, suffix):
    objects_dir = tmp_path / "objects"
    objects_dir.mkdir()
    shutil.copy(O.OBJECTS_DIR / O.CATALOG_FILE, objects_dir / O.CATALOG_FILE)
    orig = O.load_object(name)
    src = tmp_path / f"scan{suffix}"
    _write_mm_copy(orig, src, yaw_deg)
    stats = O.import_mesh(src, f"real_{name}", orig.mass_kg, scale=0.001, objects_dir=objects_dir,
                          material="glass")
    assert stats["id"] == 21 and stats["source"] == "imported" and stats["material"] == "glass"
    assert 1 <= stats["hulls"] <= MAX_HULLS

    obj = O.load_object(f"real_{name}", objects_dir)
    assert obj.source == "imported" and obj.id == 21 and obj.material == "glass"
    assert obj.extra["meta"]["material"] == "glass"
    assert abs(obj.height_m - orig.height_m) < 1e-6
    assert abs(obj.volume_m3 / orig.volume_m3 - 1.0) < 1e-5
    # same frame: every vertex back where it was (up to the x -> -x, y -> -y turn the frame leaves open)
    d1, _ = cKDTree(orig.visual_vertices).query(obj.visual_vertices)
    d2, _ = cKDTree(orig.visual_vertices * [-1.0, -1.0, 1.0]).query(obj.visual_vertices)
    assert min(d1.max(), d2.max()) < 1e-6
    # listed and loadable by name and id everywhere
    listed = {r["name"]: r for r in O.list_objects_json(objects_dir)}
    assert listed[f"real_{name}"] == {"id": 21, "name": f"real_{name}", "height_m": round(obj.height_m, 6),
                                      "mass_kg": orig.mass_kg, "hulls": obj.n_hulls, "source": "imported"}
    assert O.resolve_objects("21", objects_dir) == [f"real_{name}"]
    assert tomllib.loads((objects_dir / O.IMPORTED_FILE).read_text())["object"][0]["name"] == f"real_{name}"
    with pytest.raises(InputError, match="already exists"):
        O.import_mesh(src, f"real_{name}", orig.mass_kg, scale=0.001, objects_dir=objects_dir)


@pytest.mark.slow
def test_import_with_force_replaces_and_build_rehulls_an_imported_object(tmp_path):
    objects_dir = tmp_path / "objects"
    objects_dir.mkdir()
    shutil.copy(O.OBJECTS_DIR / O.CATALOG_FILE, objects_dir / O.CATALOG_FILE)
    src = tmp_path / "carton.obj"
    trimesh.creation.box(extents=(0.09, 0.06, 0.183)).export(src)     # metres, centred: the frame moves it
    first = O.import_mesh(src, "my_carton", 0.4, objects_dir=objects_dir)
    again = O.import_mesh(src, "my_carton", 0.5, force=True, objects_dir=objects_dir)
    assert first["id"] == again["id"] == 21
    assert O.load_object("my_carton", objects_dir).mass_kg == 0.5            # the cache saw the new import
    assert O.load_object("my_carton", objects_dir).material == "pp"          # the default
    # a catalogue object replaced by a real mesh keeps its id and becomes "imported"
    O.import_mesh(src, "soap_box", 0.45, force=True, objects_dir=objects_dir)
    rows = {r["name"]: r for r in O.list_objects_json(objects_dir)}
    assert rows["soap_box"]["id"] == 16 and rows["soap_box"]["source"] == "imported"
    assert len(rows) == 21 and O.resolve_objects("all", objects_dir)[-1] == "my_carton"
    obj = O.load_object("soap_box", objects_dir)
    assert obj.visual_vertices[:, 2].min() == 0.0 and abs(obj.height_m - 0.183) < 1e-6
    assert obj.material == "cardboard"                # the replaced catalogue object's material is kept
    stats = O.build_objects(["soap_box"], objects_dir=objects_dir)           # re-hulls the stored mesh
    assert stats[0]["hulls"] == 1 and O.load_object("soap_box", objects_dir).source == "imported"


def test_import_bad_inputs_raise_and_write_nothing(tmp_path):
    good = tmp_path / "good.stl"
    _write_mm_copy(O.load_object("soap_box"), good, 0.0)            # millimetres: 183 "m" tall unscaled
    small = tmp_path / "small.obj"
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.1))
    box.export(small)
    files = {
        "empty.ply": b"",
        "garbage.stl": bytes(range(256)) * 7,
        "garbage.obj": b"this is not a mesh\nat all\n",
        "nan.obj": b"v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n",
        "triangle.obj": b"v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n",
        "cloud.xyz": b"0 0 0\n1 1 1\n",
    }
    for fname, data in files.items():
        (tmp_path / fname).write_bytes(data)
    cases = [
        (tmp_path / "empty.ply", "empty", 0.1, 1.0, "empty"),
        (tmp_path / "garbage.stl", "garbage", 0.1, 1.0, "garbage.stl"),
        (tmp_path / "garbage.obj", "garbage", 0.1, 1.0, "garbage.obj"),
        (tmp_path / "nan.obj", "nan_mesh", 0.1, 1.0, "NaN"),
        (tmp_path / "triangle.obj", "triangle", 0.1, 1.0, "not a closed surface"),
        (tmp_path / "cloud.xyz", "cloud", 0.1, 1.0, "unknown mesh format"),
        (tmp_path / "missing.stl", "missing", 0.1, 1.0, "no such file"),
        (small, "zero_mass", 0.0, 1.0, "mass"),
        (small, "negative_mass", -1.0, 1.0, "mass"),
        (small, "nan_mass", float("nan"), 1.0, "mass"),
        (small, "../x", 0.1, 1.0, r"\.\./x"),
        (small, "a/b", 0.1, 1.0, "a/b"),
        (small, "all", 0.1, 1.0, "'all'"),
        (small, "salt", 0.1, 1.0, "already exists"),
        (small, "bad_scale", 0.1, -0.001, "scale"),
        (good, "metres_tall", 0.45, 1.0, "--scale 0.001"),
    ]
    before = _snapshot(O.OBJECTS_DIR)
    for path, name, mass, scale, message in cases:
        with pytest.raises(InputError, match=message):
            O.import_mesh(path, name, mass, scale=scale)
    with pytest.raises(InputError, match="material = 'steel'"):
        O.import_mesh(small, "steel_box", 0.1, material="steel")
    assert _snapshot(O.OBJECTS_DIR) == before


def test_repair_fills_a_small_hole_and_fixes_winding():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    faces = np.asarray(sphere.faces).copy()
    faces[::2] = faces[::2, ::-1]                                          # half the faces flipped
    holed = trimesh.Trimesh(sphere.vertices, np.delete(faces, [5], axis=0), process=False)   # one hole
    repaired, report = meshio.repair_mesh(holed, "sphere")
    assert report.filled_holes == 1
    assert repaired.is_watertight and repaired.is_winding_consistent
    assert abs(repaired.volume - sphere.volume) < 0.01 * sphere.volume


def test_a_failed_folder_write_leaves_the_old_folder_and_no_temporary_files(tmp_path, monkeypatch):
    folder = tmp_path / "soap_box"
    folder.mkdir()
    (folder / O.META_FILE).write_text("{}\n")
    real_write = Path.write_bytes

    def failing_write(self, data):
        if self.name == O.HULLS_FILE:
            raise OSError("disk full")
        return real_write(self, data)

    monkeypatch.setattr(Path, "write_bytes", failing_write)
    with pytest.raises(OSError, match="disk full"):
        write_folder(folder, {O.VISUAL_FILE: b"ply", O.HULLS_FILE: b"npz", O.META_FILE: b"{}"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["soap_box"]
    assert sorted(p.name for p in folder.iterdir()) == [O.META_FILE]
    assert (folder / O.META_FILE).read_text() == "{}\n"
