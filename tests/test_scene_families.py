"""Object families, layouts, clutter control, user mesh files and scene statistics."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from synth.scene import meshes
from synth.errors import ConfigError
from synth.scene.families import OBJECT_FAMILIES, family_params, sample_family_shape
from synth.scene.layouts import LAYOUTS
from synth.scene.sampler import sample_scene
from synth.scene.config import SceneSamplerConfig
from synth.scene.spec import load_scene, save_scene, scene_to_yaml
from synth.scene.stats import dataset_scene_specs, format_statistics, scene_statistics

TAN_X, TAN_Y, BASELINE_M = 960 / 2048, 600 / 2048, 0.165
GEOMETRIC_FAMILIES = ["primitive", "blob", "thin", "container", "box_stack"]


def _winding_number(m: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013): Σ signed solid angles / 4π, ~1 inside
    a consistently outward-wound closed mesh and ~0 outside."""
    tri = m.triangles[None, :, :, :] - points[:, None, None, :]  # [P, F, 3, 3]
    a, b, c = tri[:, :, 0], tri[:, :, 1], tri[:, :, 2]
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la + np.einsum("pfi,pfi->pf", c, a) * lb
    return np.sum(2 * np.arctan2(det, den), axis=1) / (4 * np.pi)


def _outward(m: trimesh.Trimesh) -> bool:
    """Outward normals: positive signed volume, and the winding number drops by exactly 1 across
    every sampled face along its normal (0 -> 1 for a simple solid; 1 -> 2 where a part of a
    cluster, such as a plant's leaf base, lies inside another part)."""
    if not m.volume > 0:
        return False
    rng = np.random.default_rng(0)
    idx = rng.choice(len(m.faces), size=min(48, len(m.faces)), replace=False)
    eps = 1e-4 * float(np.min(m.extents))
    c, n = m.triangles_center[idx], m.face_normals[idx]
    w_out, w_in = _winding_number(m, c + eps * n), _winding_number(m, c - eps * n)
    return bool(np.all(np.abs(w_in - w_out - 1.0) < 0.05))


@pytest.mark.parametrize("family", GEOMETRIC_FAMILIES)
def test_family_shapes_are_closed_outward_and_sized(family):
    p = family_params(family, None)
    rng = np.random.default_rng(5)
    cfg = SceneSamplerConfig()
    for _ in range(6):
        size = float(rng.uniform(0.06, 0.25))
        kind, params = sample_family_shape(family, p, size, rng, cfg.object_kinds)
        m = meshes.build_local_mesh(kind, params)
        assert kind in meshes.CLOSED_SHAPE_KINDS
        assert m.is_watertight and m.is_winding_consistent, (kind, params)
        assert _outward(m), (kind, params)
        assert np.max(m.extents) <= 1.6 * size, (kind, np.max(m.extents), size)
        assert len(m.faces) <= 20480
        np.testing.assert_array_equal(m.vertices, meshes.build_local_mesh(kind, params).vertices)  # deterministic


def test_superquadric_limits_and_container_is_concave():
    sq = meshes.build_local_mesh("superquadric", {"extents_m": [0.1, 0.1, 0.1], "e1": 1.0, "e2": 1.0, "rings": 64, "sections": 96})
    assert sq.volume == pytest.approx(4 / 3 * np.pi * 0.1**3, rel=0.01)  # e = 1: a sphere
    cup = meshes.build_local_mesh("container", {"radius_m": 0.05, "height_m": 0.1, "taper": 1.0, "wall_m": 0.005})
    v_closed = np.pi * 0.05**2 * 0.1
    v_cavity = np.pi * 0.045**2 * 0.095
    assert cup.volume == pytest.approx(v_closed - v_cavity, rel=0.01)
    assert cup.convex_hull.volume > 3 * cup.volume  # concave: mostly cavity


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_layouts_keep_objects_in_working_volume(layout):
    cfg = SceneSamplerConfig(layout=layout)
    for seed in range(4):
        spec = sample_scene(cfg, seed)
        assert spec == sample_scene(cfg, seed)  # reproducible from the seed
        objects = [s for s in spec.shapes if s.role == "object"]
        assert cfg.min_objects <= len(objects) <= cfg.max_objects
        b = next((s for s in spec.shapes if s.name == "bin"), None)
        for s in objects:
            v = meshes.shape_to_world_mesh(s).vertices
            x, y, z = v.T
            assert z.min() >= 0.5 - 1e-9 and z.max() <= 1.5 + 1e-9, s.name
            assert np.all(np.abs(x / z) <= TAN_X) and np.all(np.abs((x - BASELINE_M) / z) <= TAN_X)
            assert np.all(np.abs(y / z) <= TAN_Y)
            if b is not None:  # inside the bin's walls and in front of its bottom
                bw = meshes.shape_to_world_mesh(b).vertices
                assert x.min() >= bw[:, 0].min() and x.max() <= bw[:, 0].max()
                assert z.max() <= bw[:, 2].max() - 0.01 + 1e-9
    assert len({scene_to_yaml(sample_scene(cfg, s)) for s in range(3)}) == 3


def test_overlap_control_and_counts():
    base = dict(layout="bin", min_objects=6, max_objects=6, object_size_m=(0.08, 0.15))
    for overlap in (0.0, 0.5):
        spec = sample_scene(SceneSamplerConfig(max_overlap=overlap, **base), 2)
        spheres = []
        for s in spec.shapes:
            if s.role == "object":
                c = np.array([row[3] for row in s.to_world[:3]])
                spheres.append((c, np.linalg.norm(meshes.shape_to_world_mesh(s).vertices - c, axis=1).max()))
        assert len(spheres) == 6
        for i in range(len(spheres)):
            for j in range(i + 1, len(spheres)):
                (ca, ra), (cb, rb) = spheres[i], spheres[j]
                assert np.linalg.norm(ca - cb) >= (1 - overlap) * (ra + rb) - 1e-9


def test_mesh_folder_family_scales_user_meshes(tmp_path):
    trimesh.creation.box(extents=[2.0, 1.0, 0.5]).export(tmp_path / "a.stl")
    trimesh.creation.icosphere(radius=3.0).export(tmp_path / "b.ply")
    (tmp_path / "notes.txt").write_text("not a mesh")
    cfg = SceneSamplerConfig(object_families={"mesh_folder": 1.0}, family_params={"mesh_folder": {"folder": str(tmp_path)}},
                             min_objects=2, max_objects=3)
    spec = sample_scene(cfg, 0)
    objs = [s for s in spec.shapes if s.role == "object"]
    assert objs and all(s.kind == "mesh_file" for s in objs)
    for s in objs:
        m = meshes.build_local_mesh(s.kind, s.params)
        assert np.max(m.extents) == pytest.approx(s.params["size_m"])
        assert m.is_watertight and m.volume > 0  # watertight inputs keep outward normals
    p = tmp_path / "s.yaml"
    assert load_scene(save_scene(spec, p)) == spec


def test_mesh_file_errors(tmp_path, monkeypatch):
    (tmp_path / "x.txt").write_text("v 0 0 0\n")
    with pytest.raises(ConfigError, match="suffix|not a mesh"):
        meshes.build_local_mesh("mesh_file", {"path": str(tmp_path / "x.txt"), "size_m": 0.1})
    with pytest.raises(ConfigError, match="does not exist|cannot read|not a"):
        meshes.build_local_mesh("mesh_file", {"path": str(tmp_path / "none.obj"), "size_m": 0.1})
    (tmp_path / "bad.obj").write_text("garbage\n" * 10)
    with pytest.raises(ConfigError):
        meshes.build_local_mesh("mesh_file", {"path": str(tmp_path / "bad.obj"), "size_m": 0.1})
    with pytest.raises(ConfigError, match="folder"):
        family_params("mesh_folder", {"folder": str(tmp_path / "nope")}) and sample_family_shape(
            "mesh_folder", family_params("mesh_folder", {"folder": str(tmp_path / "nope")}), 0.1, np.random.default_rng(0), [])


def test_config_errors_name_the_key():
    with pytest.raises(ValueError, match="layout.*did you mean 'bin'"):
        SceneSamplerConfig(layout="bni")
    with pytest.raises(ValueError, match="object_families.*did you mean 'blob'"):
        SceneSamplerConfig(object_families={"blb": 1.0})
    with pytest.raises(ValueError, match=r"family_params\.blob\.modes"):
        SceneSamplerConfig(family_params={"blob": {"modes": 0}})
    with pytest.raises(ValueError, match="conductor_materials"):
        SceneSamplerConfig(conductor_materials=["Gold"])
    assert set(GEOMETRIC_FAMILIES) | {"mesh_folder"} == set(OBJECT_FAMILIES)


def test_scene_statistics_and_stats_command(tmp_path):
    from synth.commands import stats as stats_cmd

    specs = [sample_scene(SceneSamplerConfig(layout=lay), s) for lay in ("room", "bin") for s in range(3)]
    for i, spec in enumerate(specs):
        save_scene(spec, tmp_path / "samples" / f"{i:06d}" / "scene.yaml")
    st = scene_statistics(specs)
    assert st["num_scenes"] == 6
    assert sum(st["shape_roles"].values()) == sum(len(s.shapes) for s in specs)
    assert st["shape_kinds"]["open_box"] == 3
    assert sum(st["illuminants"].values()) == 6
    lo, hi = SceneSamplerConfig().ambient_ratio_range
    assert lo * 0.999 <= st["ambient_ratio_to_projector"]["min"] <= st["ambient_ratio_to_projector"]["max"] <= hi * 1.001
    assert scene_statistics(dataset_scene_specs(tmp_path)) == st
    out = format_statistics(st)
    assert "scenes: 6" in out and "material_kinds" in out and "illuminants" in out
    # scene.yaml files without ground truth are not a dataset: the command says so and names the folder
    from synth.cli import build_parser

    with pytest.raises(ConfigError, match="no complete samples"):
        stats_cmd.run(build_parser().parse_args(["stats", str(tmp_path)]))


def test_the_order_of_a_mapping_does_not_change_the_scene():
    """object_families / ambient_setups are mappings: the same weights in another key order (as a
    hand-written YAML, a --set override or a re-read config.yaml may give them) draw the same
    scene from the same seed (found: a --set of an unrelated key reordered them and changed
    every sampled scene)."""
    from synth.scene.sampler import sample_scene
    from synth.scene.config import SceneSamplerConfig

    a = SceneSamplerConfig(object_families={"primitive": 3.0, "blob": 1.0, "thin": 1.0, "container": 1.0, "box_stack": 1.0},
                           ambient_setups={"constant": 2.0, "window": 1.0, "area": 1.0, "spot": 1.0})
    b = SceneSamplerConfig(object_families={"box_stack": 1.0, "container": 1.0, "thin": 1.0, "blob": 1.0, "primitive": 3.0},
                           ambient_setups={"spot": 1.0, "area": 1.0, "window": 1.0, "constant": 2.0})
    for seed in (1, 2, 3):
        assert sample_scene(a, seed).model_dump() == sample_scene(b, seed).model_dump()
