"""Scene specs and meshes: YAML round trips, seeded sampling, geometry invariants, errors."""

from __future__ import annotations

from pathlib import Path

import re

import numpy as np
import pytest
import yaml

from synth.scene import meshes
from synth.errors import ConfigError
from synth.scene.analytic import plane_scene, translation_matrix
from synth.scene.sampler import sample_scene, write_example_scenes
from synth.scene.config import SceneSamplerConfig
from synth.scene.spec import AmbientSpec, MaterialSpec, SceneSpec, ShapeSpec, SpectrumSpec, load_scene, save_scene, scene_from_dict, scene_to_yaml

SCENES = Path(__file__).resolve().parents[1] / "scenes"
CFG = SceneSamplerConfig()
SEEDS = list(range(12))
TAN_X, TAN_Y, BASELINE_M = 960 / 2048, 600 / 2048, 0.165


@pytest.fixture(scope="module")
def sampled() -> dict[int, SceneSpec]:
    return {s: sample_scene(CFG, s) for s in SEEDS}


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("seed", [0, 3])
def test_yaml_round_trip_exact(tmp_path, sampled, seed):
    spec = sampled[seed]
    p = save_scene(spec, tmp_path / "a.yaml")
    loaded = load_scene(p)
    assert loaded == spec
    q = save_scene(loaded, tmp_path / "b.yaml")
    assert p.read_bytes() == q.read_bytes()
    text = p.read_text()
    assert "!!python" not in text
    assert yaml.safe_load(text) == spec.model_dump(mode="json")


@pytest.mark.parametrize("name", ["plane_1m", "plane_0p75m", "example_000", "example_001"])
def test_shipped_scenes_load_and_resave_byte_identically(tmp_path, name):
    path = SCENES / f"{name}.yaml"
    spec = load_scene(path)
    assert save_scene(spec, tmp_path / "x.yaml").read_bytes() == path.read_bytes()


def test_shipped_scenes_regenerate_from_code(tmp_path):
    for p in write_example_scenes(tmp_path):
        assert p.read_bytes() == (SCENES / p.name).read_bytes(), p.name


# ---------------------------------------------------------------- sampling


def test_sampling_is_deterministic_and_seed_dependent(sampled):
    assert sample_scene(CFG, 0) == sampled[0]
    assert scene_to_yaml(sample_scene(CFG, 1)) == scene_to_yaml(sampled[1])
    texts = {scene_to_yaml(s) for s in sampled.values()}
    assert len(texts) == len(sampled)


def test_sampled_scene_structure(sampled):
    for seed, spec in sampled.items():
        assert spec.seed == seed
        roles = [s.role for s in spec.shapes]
        objects = [s for s in spec.shapes if s.role == "object"]
        assert CFG.min_objects <= len(objects) <= CFG.max_objects
        assert roles.count("background") == 2  # wall + floor
        assert {s.name for s in spec.shapes} >= {"wall", "floor"}
        assert spec.ambient.illuminant in CFG.ambient_illuminants
        # the ambient level is set from the ambient/projector ratio (synth.scene.lights)
        lo, hi = CFG.ambient_ratio_range
        assert lo * 0.999 <= spec.ambient.ratio_to_projector <= hi * 1.001
        assert spec.ambient.radiance_w_m2_sr_nm > 0 and spec.ambient.is_on()
        for s in spec.shapes:
            assert all(0.0 <= v <= 1.0 for v in s.material.reflectance.value)
            assert s.material.label.split(",")[0].split(":")[0] in ("random", "colorchecker", "munsell", "metal")


def _floor_y(spec: SceneSpec) -> float:
    (floor,) = [s for s in spec.shapes if s.name == "floor"]
    return floor.to_world[1][3]


def test_objects_inside_depth_range_frustum_and_above_floor(sampled):
    for spec in sampled.values():
        floor_y = _floor_y(spec)
        for s in spec.shapes:
            if s.role != "object":
                continue
            v = meshes.shape_to_world_mesh(s).vertices
            x, y, z = v.T
            assert z.min() >= 0.5 - 1e-9 and z.max() <= 1.5 + 1e-9, s.name
            # projection inside both cameras' images (left at origin, right at +baseline)
            assert np.all(np.abs(x / z) <= TAN_X), s.name
            assert np.all(np.abs((x - BASELINE_M) / z) <= TAN_X), s.name
            assert np.all(np.abs(y / z) <= TAN_Y), s.name
            assert y.max() <= floor_y + 1e-9, s.name  # y down: not below the floor


def test_objects_do_not_overlap(sampled):
    for spec in sampled.values():
        spheres = []
        for s in spec.shapes:
            if s.role == "object":
                centre = np.array([row[3] for row in s.to_world[:3]])
                v = meshes.shape_to_world_mesh(s).vertices
                spheres.append((centre, np.linalg.norm(v - centre, axis=1).max()))
        for i in range(len(spheres)):
            for j in range(i + 1, len(spheres)):
                (ca, ra), (cb, rb) = spheres[i], spheres[j]
                assert np.linalg.norm(ca - cb) >= ra + rb  # bounding spheres disjoint


def test_background_faces_cameras_and_covers_views(sampled):
    spec = sampled[0]
    wall = meshes.shape_to_world_mesh(next(s for s in spec.shapes if s.name == "wall"))
    floor = meshes.shape_to_world_mesh(next(s for s in spec.shapes if s.name == "floor"))
    np.testing.assert_allclose(wall.face_normals, [[0, 0, -1]] * 2, atol=1e-12)
    np.testing.assert_allclose(floor.face_normals, [[0, -1, 0]] * 2, atol=1e-12)
    z = wall.vertices[0, 2]
    assert wall.vertices[:, 0].min() < -TAN_X * z
    assert wall.vertices[:, 0].max() > BASELINE_M + TAN_X * z
    assert wall.vertices[:, 1].min() < -TAN_Y * z and wall.vertices[:, 1].max() > TAN_Y * z
    # the floor is visible in the lower part of the image at the wall, and reaches the wall
    assert 0 < floor.vertices[0, 1] < TAN_Y * z
    assert floor.vertices[:, 2].max() == pytest.approx(z)


def test_sampled_objects_are_closed_solids(sampled):
    for spec in sampled.values():
        for s in spec.shapes:
            if s.role == "object":
                m = meshes.shape_to_world_mesh(s)
                assert m.is_watertight and m.is_winding_consistent, s.name
                assert m.volume > 0, s.name
                assert len(m.faces) <= 20480


# ---------------------------------------------------------------- meshes


@pytest.mark.parametrize(
    "kind, params",
    [
        ("box", {"extents_m": [0.1, 0.2, 0.3]}),
        ("icosphere", {"radius_m": 0.1, "subdivisions": 3}),
        ("cylinder", {"radius_m": 0.05, "height_m": 0.2}),
        ("capsule", {"radius_m": 0.03, "height_m": 0.1}),
        ("torus", {"major_radius_m": 0.1, "minor_radius_m": 0.03}),
        ("blob", {"radius_m": 0.1, "amplitude": 0.3, "frequency": 2.5, "seed": 4}),
    ],
)
def test_closed_builders_watertight_outward(kind, params):
    assert kind in meshes.CLOSED_SHAPE_KINDS
    m = meshes.build_local_mesh(kind, params)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    # outward: normals point away from the centroid on average, per face
    c = m.vertices.mean(axis=0)
    out = np.einsum("ij,ij->i", m.face_normals, m.triangles_center - c)
    if kind != "torus":  # a torus' inner faces point towards its centre
        assert np.all(out > 0)
    assert len(m.faces) <= 20480


def test_box_and_sphere_closed_forms():
    box = meshes.build_local_mesh("box", {"extents_m": [0.1, 0.2, 0.3]})
    assert box.volume == pytest.approx(0.006)
    s = meshes.build_local_mesh("icosphere", {"radius_m": 0.1, "subdivisions": 4})
    assert s.volume == pytest.approx(4 / 3 * np.pi * 0.1**3, rel=0.01)


def test_blob_is_deterministic_and_seeded():
    p = {"radius_m": 0.1, "amplitude": 0.25, "frequency": 2.0, "seed": 1}
    a = meshes.build_local_mesh("blob", p)
    b = meshes.build_local_mesh("blob", dict(p))
    c = meshes.build_local_mesh("blob", {**p, "seed": 2})
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert not np.allclose(a.vertices, c.vertices)
    r = np.linalg.norm(a.vertices, axis=1)
    assert r.min() >= 0.1 * 0.75 - 1e-12 and r.max() <= 0.1 * 1.25 + 1e-12


def test_rectangle_normal_is_minus_z_locally():
    m = meshes.build_local_mesh("rectangle", {"width_m": 2.0, "height_m": 1.0})
    assert len(m.faces) == 2
    np.testing.assert_allclose(m.face_normals, [[0, 0, -1]] * 2)
    assert m.area == pytest.approx(2.0)


def test_shape_params_errors():
    with pytest.raises(ConfigError, match="radius_m"):
        meshes.build_local_mesh("icosphere", {"radius": 0.1})
    with pytest.raises(ConfigError, match="subdivisions"):
        meshes.build_local_mesh("icosphere", {"radius_m": 0.1, "subdivisions": 9})
    with pytest.raises(ConfigError, match="minor_radius_m"):
        meshes.build_local_mesh("torus", {"major_radius_m": 0.1, "minor_radius_m": 0.2})
    with pytest.raises(ConfigError, match="extents_m"):
        meshes.build_local_mesh("box", {"extents_m": [0.1, 0.2]})


def test_unknown_shape_kind_suggests_close_match():
    with pytest.raises(ConfigError, match="did you mean 'icosphere'"):
        meshes.SHAPE_BUILDERS.get_method("icosphre", key="kind")
    data = plane_scene(1.0).model_dump(mode="json")
    data["shapes"][0]["kind"] = "rectangel"
    with pytest.raises(ConfigError, match=r"shapes\.0\.kind.*did you mean 'rectangle'"):
        scene_from_dict(data)


# ---------------------------------------------------------------- analytic planes


@pytest.mark.parametrize("name, z", [("plane_1m", 1.0), ("plane_0p75m", 0.75)])
def test_plane_scene_exact_depth(name, z):
    spec = load_scene(SCENES / f"{name}.yaml")
    assert len(spec.shapes) == 1
    (s,) = spec.shapes
    assert s.kind == "rectangle" and s.material.kind == "diffuse"
    np.testing.assert_array_equal(s.material.reflectance.to_grid(), 0.8)
    m = meshes.shape_to_world_mesh(s)
    assert np.all(m.vertices[:, 2] == z)  # exactly
    np.testing.assert_allclose(m.face_normals, [[0, 0, -1]] * 2)
    # fills both cameras' views
    x, y = m.vertices[:, 0], m.vertices[:, 1]
    assert x.min() < -TAN_X * z and x.max() > BASELINE_M + TAN_X * z
    assert y.min() < -TAN_Y * z and y.max() > TAN_Y * z


# ---------------------------------------------------------------- validation errors


def test_bad_key_in_yaml_names_key_path(tmp_path):
    data = plane_scene(1.0).model_dump(mode="json")
    data["shapes"][0]["material"]["reflectanse"] = data["shapes"][0]["material"].pop("reflectance")
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ConfigError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert "shapes.0.material.reflectanse" in msg
    assert "did you mean 'reflectance'" in msg
    assert "shapes.0.material.reflectance: Field required" in msg


def test_bad_value_and_file_errors(tmp_path):
    data = plane_scene(1.0).model_dump(mode="json")
    data["ambient"]["illuminant"] = "D66"
    with pytest.raises(ConfigError, match=r"ambient\.illuminant.*D65"):
        scene_from_dict(data)
    data = plane_scene(1.0).model_dump(mode="json")
    data["shapes"][0]["material"]["reflectance"]["value"] = [0.8, 1.5]
    with pytest.raises(ConfigError, match=r"shapes\.0\.material\.reflectance"):
        scene_from_dict(data)
    with pytest.raises(ConfigError, match="does not exist"):
        load_scene(tmp_path / "nope.yaml")
    (tmp_path / "broken.yaml").write_text("shapes: [\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_scene(tmp_path / "broken.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_scene(tmp_path / "list.yaml")


def test_spectrum_and_transform_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        SpectrumSpec(wavelength_nm=[500.0, 400.0], value=[0.1, 0.2])
    with pytest.raises(ValueError, match="must match"):
        SpectrumSpec(wavelength_nm=[400.0, 500.0], value=[0.1])
    mat = MaterialSpec(kind="diffuse", reflectance=SpectrumSpec.flat(0.5))
    shear = translation_matrix(0, 0, 1)
    shear[0][1] = 0.5
    with pytest.raises(ValueError, match="rigid"):
        ShapeSpec(name="a", kind="rectangle", params={"width_m": 1.0, "height_m": 1.0},
                  to_world=shear, material=mat)
    mirror = translation_matrix(0, 0, 1)
    mirror[0][0] = -1.0
    with pytest.raises(ValueError, match="determinant"):
        ShapeSpec(name="a", kind="rectangle", params={"width_m": 1.0, "height_m": 1.0},
                  to_world=mirror, material=mat)
    with pytest.raises(ValueError, match="duplicate"):
        s = ShapeSpec(name="a", kind="rectangle", params={"width_m": 1.0, "height_m": 1.0},
                      to_world=translation_matrix(0, 0, 1), material=mat)
        SceneSpec(seed=0, shapes=[s, s], ambient=AmbientSpec(radiance_w_m2_sr_nm=0.0))


def test_sampler_config_ranges_name_the_key():
    with pytest.raises(ValueError, match="wall_z_m"):
        SceneSamplerConfig(wall_z_m=(1.2, 1.4))
    with pytest.raises(ValueError, match="z_range_m"):
        SceneSamplerConfig(z_range_m=(1.5, 0.5))
    with pytest.raises(ValueError, match="min_objects"):
        SceneSamplerConfig(min_objects=5, max_objects=2)
    with pytest.raises(ValueError, match="object_kinds.0.*did you mean 'torus'"):
        SceneSamplerConfig(object_kinds=["tours"])
    with pytest.raises(ValueError, match="closed solid"):
        SceneSamplerConfig(object_kinds=["rectangle"])


def test_table_and_no_support_variants():
    for support in ("table", "none"):
        cfg = SceneSamplerConfig(support=support)
        spec = sample_scene(cfg, 3)
        names = [s.name for s in spec.shapes]
        assert ("table" in names) == (support == "table")
        assert "floor" not in names
        for s in spec.shapes:
            if s.role == "object":
                z = meshes.shape_to_world_mesh(s).vertices[:, 2]
                assert 0.5 - 1e-9 <= z.min() and z.max() <= 1.5 + 1e-9


def test_ambient_spectrum_scaled_at_560():
    amb = AmbientSpec(illuminant="A", radiance_w_m2_sr_nm=1e-3)
    wl, v = amb.spectrum()
    assert v[wl == 560][0] == pytest.approx(1e-3)


@pytest.mark.parametrize("key, home", [("baseline_m", "rig.baseline_m"), ("pattern_mean_drive", "the pattern (pattern.a"),
                                       ("projector_power_w", "rig.projector.power_w"), ("camera_qe", "rig.camera_qe"),
                                       ("tan_half_fov_x", "rig.camera")])
def test_rig_facts_set_in_the_scene_section_name_their_home(key, home):
    """The sampler reads the rig's facts from the rig (a SceneRig view); a config that still sets
    one under scene: is refused with the key and where it lives now, never silently overwritten."""
    from synth.config import load_config
    from synth.scene.config import RIG_VIEW_KEYS

    assert key in RIG_VIEW_KEYS
    with pytest.raises(ConfigError, match=rf"scene\.{key}: this key moved: use {re.escape(home)}"):
        load_config(None, [f"scene.{key}=0.2"])


def test_the_sampler_sees_the_rig_it_is_given():
    """Objects stay inside both views of the rig the sampler is given: a narrower field of view
    (a longer lens) keeps every object vertex inside the narrower frustum."""
    from synth.rig.config import RigConfig
    from synth.rig.geometry import build_rig
    from synth.scene.config import SceneRig
    from synth.scene.meshes import shape_to_world_mesh

    rig = build_rig(RigConfig.model_validate({"camera": {"focal_length_mm": 25.0}}), 1280, 720)
    view = SceneRig.from_rig(rig, (0.5, 0.5, 0.5), "camera_qe_imx249_approx", "projector_led_approx")
    assert view.tan_half_fov_x == pytest.approx(0.5 * 1920 * 5.86e-3 / 25.0, rel=1e-9)
    spec = sample_scene(CFG, 4, view)
    for shape in spec.shapes:
        if shape.role != "object":
            continue
        v = shape_to_world_mesh(shape).vertices
        for cx in (0.0, rig.baseline_m):  # both cameras
            assert np.all(np.abs(v[:, 0] - cx) <= view.tan_half_fov_x * v[:, 2] + 1e-9)
        assert np.all(np.abs(v[:, 1]) <= view.tan_half_fov_y * v[:, 2] + 1e-9)
