"""USD point-instancer cache: writer layout, metadata, atomicity, and that every check catches its fault."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt

from dropsph_warp.io import usd_cache
from dropsph_warp.io.usd_cache import UsdCacheWriter
from dropsph_warp.io.usd_checks import read_frames, read_metadata, validate_cache

FPS = 24.0
RADIUS = 0.005
N0 = 200
FRAMES = list(range(1, 21))
REMOVED_AT = 10  # from this frame on, the first 3 particles are gone
GRAVITY = np.array([0.0, -9.81, 0.0])
METADATA = {
    "scene": "droplet_impact",
    "dt": 1.0e-4,
    "steps": 20000,
    "two_d": False,
    "gravity": [0.0, -9.81, 0.0],
    "bodies": ["drop", "film"],
    "fluid": {"rho0": 998.2, "nu": 1.0e-6, "sigma": 0.0728, "solver": {"name": "isph", "tol": 1e-8, "iters": 200}},
    "domain": {"lower": [-0.1, 0.0, -0.1], "upper": [0.1, 0.2, 0.1]},
    "seed": 2**40,
}


def ballistic(frame: int):
    """Exact state at ``frame`` of particles thrown from a lattice-ish cloud under gravity."""
    rng = np.random.default_rng(1234)
    x0 = rng.uniform(-0.01, 0.01, size=(N0, 3)) + np.array([0.0, 0.1, 0.0])
    v0 = rng.normal(scale=0.5, size=(N0, 3))
    t = frame / FPS
    ids = np.arange(1000, 1000 + N0, dtype=np.int64)
    pos = x0 + v0 * t + 0.5 * GRAVITY * t * t
    vel = v0 + GRAVITY * t
    keep = slice(3, None) if frame >= REMOVED_AT else slice(None)
    return pos[keep], vel[keep], ids[keep]


def primvars_for(n: int, frame: int):
    return {
        "density": np.full(n, 998.2) + 0.01 * frame,
        "pressure": np.linspace(0.0, 100.0, n, dtype=np.float32),
        "free_surface": (np.arange(n) % 3 == 0),
    }


def write_cache(path, frames=FRAMES, **kwargs):
    kwargs.setdefault("scene_metadata", METADATA)
    with UsdCacheWriter(path, FPS, RADIUS, **kwargs) as w:
        for f in frames:
            pos, vel, ids = ballistic(f)
            w.add_frame(f, pos, vel, ids, **primvars_for(len(ids), f))
    return path


@pytest.fixture(params=["usdc", "usda"])
def cache(request, tmp_path):
    solids = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, 6), [0.0], np.linspace(-0.05, 0.05, 6)), -1).reshape(-1, 3)
    return write_cache(tmp_path / "out" / f"drop.{request.param}", solid_positions=solids)


def corrupt(src, tmp_path, edit):
    """Copy ``src``, apply ``edit(stage)`` with pxr, save, and return the copy's validation problems."""
    dst = tmp_path / f"corrupt{src.suffix}"
    shutil.copy(src, dst)
    stage = Usd.Stage.Open(str(dst))
    edit(stage)
    stage.GetRootLayer().Save()
    del stage
    return validate_cache(dst)


def inst(stage) -> UsdGeom.PointInstancer:
    return UsdGeom.PointInstancer.Get(stage, "/Sim/Droplets")


# ------------------------------------------------------------------------------------------- valid cache
def test_valid_cache_passes_all_checks(cache):
    assert cache.is_file()
    assert validate_cache(cache) == []


def test_layout(cache):
    stage = Usd.Stage.Open(str(cache))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Sim")
    sim = stage.GetPrimAtPath("/Sim")
    assert sim.GetTypeName() == "Xform"
    assert Usd.ModelAPI(sim).GetKind() == Kind.Tokens.component
    pi = inst(stage)
    assert pi
    assert pi.GetPrototypesRel().GetTargets() == [Sdf.Path("/Sim/Droplets/Prototypes/Particle")]
    sphere = UsdGeom.Sphere.Get(stage, "/Sim/Droplets/Prototypes/Particle")
    assert sphere and sphere.GetRadiusAttr().Get() == pytest.approx(RADIUS)
    ext = np.array(sphere.GetExtentAttr().Get())
    np.testing.assert_allclose(ext, [[-RADIUS] * 3, [RADIUS] * 3], rtol=1e-6)
    # Prototypes under an "over": skipped by default traversals, still instanced; visibility/purpose untouched
    protos = stage.GetPrimAtPath("/Sim/Droplets/Prototypes")
    assert protos.GetSpecifier() == Sdf.SpecifierOver
    assert "/Sim/Droplets/Prototypes/Particle" not in {str(p.GetPath()) for p in stage.Traverse()}
    for prim in (protos, sphere.GetPrim()):
        assert not UsdGeom.Imageable(prim).GetVisibilityAttr().HasAuthoredValue()
        assert not UsdGeom.Imageable(prim).GetPurposeAttr().HasAuthoredValue()
    # the instancer's bound of its instances agrees with the authored extent
    for f in (FRAMES[0], FRAMES[-1]):
        computed = np.array(pi.ComputeExtentAtTime(f, f))
        authored = np.array(pi.GetExtentAttr().Get(f))
        np.testing.assert_allclose(authored, computed, atol=1e-6)
    # every per-frame attribute is time-sampled at every frame
    for attr in (pi.GetPositionsAttr(), pi.GetVelocitiesAttr(), pi.GetIdsAttr(), pi.GetProtoIndicesAttr()):
        assert attr.GetTimeSamples() == [float(f) for f in FRAMES]
    api = UsdGeom.PrimvarsAPI(pi.GetPrim())
    for name, type_name in (("density", "float[]"), ("pressure", "float[]"), ("free_surface", "bool[]")):
        pv = api.GetPrimvar(name)
        assert pv.GetInterpolation() == UsdGeom.Tokens.vertex
        assert str(pv.GetTypeName()) == type_name
    solids = UsdGeom.Points.Get(stage, "/Sim/Solids")
    assert solids and len(solids.GetPointsAttr().Get()) == 36
    assert list(solids.GetWidthsAttr().Get()) == pytest.approx([2 * RADIUS])
    assert solids.GetPointsAttr().GetNumTimeSamples() == 0


def test_read_frames_round_trip(cache):
    frames = read_frames(cache)
    assert [fr["frame"] for fr in frames] == FRAMES
    for fr in frames:
        pos, vel, ids = ballistic(fr["frame"])
        n = len(ids)
        assert n == (N0 - 3 if fr["frame"] >= REMOVED_AT else N0)
        assert fr["positions"].shape == (n, 3) and fr["positions"].dtype == np.float32
        np.testing.assert_allclose(fr["positions"], pos, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(fr["velocities"], vel, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(fr["ids"], ids)
        np.testing.assert_array_equal(fr["proto_indices"], np.zeros(n, np.int32))
        lo, hi = fr["extent"]
        assert (lo <= pos.min(0) - RADIUS + 1e-7).all() and (hi >= pos.max(0) + RADIUS - 1e-7).all()
        np.testing.assert_allclose(fr["extent"], [pos.min(0) - RADIUS, pos.max(0) + RADIUS], atol=1e-6)
        expect = primvars_for(n, fr["frame"])
        assert set(fr["primvars"]) == set(expect)
        np.testing.assert_allclose(fr["primvars"]["density"], expect["density"], rtol=1e-6)
        np.testing.assert_allclose(fr["primvars"]["pressure"], expect["pressure"], rtol=1e-6)
        assert fr["primvars"]["free_surface"].dtype == np.bool_
        np.testing.assert_array_equal(fr["primvars"]["free_surface"], expect["free_surface"])


def test_stage_metadata_round_trip(cache):
    stage = Usd.Stage.Open(str(cache))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert stage.GetStartTimeCode() == FRAMES[0] and stage.GetEndTimeCode() == FRAMES[-1]
    meta = read_metadata(cache)
    assert meta["customLayerData"] == METADATA
    assert meta["upAxis"] == "Y" and meta["defaultPrim"] == "Sim"
    assert (meta["startTimeCode"], meta["endTimeCode"]) == (FRAMES[0], FRAMES[-1])
    raw = stage.GetRootLayer().customLayerData
    assert isinstance(raw["gravity"], Vt.DoubleArray) and isinstance(raw["bodies"], Vt.StringArray)
    assert raw["fluid"]["solver"]["iters"] == 200 and raw["seed"] == 2**40


def test_up_axis_z_and_usd_extension_is_crate(tmp_path):
    path = write_cache(tmp_path / "z.usd", frames=FRAMES[:3], up_axis="Z", scene_metadata=None)
    assert path.read_bytes()[:8] == b"PXR-USDC"
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetRootLayer().customLayerData == {}
    assert validate_cache(path) == []


def test_usda_is_text(tmp_path):
    path = write_cache(tmp_path / "t.usda", frames=FRAMES[:2])
    assert path.read_text().startswith("#usda 1.0")


def test_all_particles_removed_frame_is_valid(tmp_path):
    path = tmp_path / "empty_end.usdc"
    with UsdCacheWriter(path, FPS, RADIUS, primvars=()) as w:
        for f in (1, 2):
            pos, vel, ids = ballistic(f)
            w.add_frame(f, pos, vel, ids)
        w.add_frame(3, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))
    assert validate_cache(path) == []
    assert read_frames(path)[-1]["positions"].shape == (0, 3)


def test_float32_and_float64_inputs_agree(tmp_path):
    pos, vel, ids = ballistic(1)
    paths = []
    for dtype in (np.float32, np.float64):
        path = tmp_path / f"{np.dtype(dtype).name}.usdc"
        with UsdCacheWriter(path, FPS, RADIUS) as w:
            w.add_frame(1, pos.astype(dtype), vel.astype(dtype), ids.astype(np.int32), density=np.ones(len(ids), dtype))
        paths.append(path)
    a, b = (read_frames(p)[0] for p in paths)
    np.testing.assert_array_equal(a["positions"], b["positions"])
    np.testing.assert_array_equal(a["primvars"]["density"], b["primvars"]["density"])


def test_custom_primvar_names_and_int_free_surface(tmp_path):
    path = tmp_path / "custom.usda"
    with UsdCacheWriter(path, FPS, RADIUS, primvars=("free_surface", "vorticity", "neighbours")) as w:
        for f in (1, 2):
            pos, vel, ids = ballistic(f)
            n = len(ids)
            w.add_frame(
                f,
                pos,
                vel,
                ids,
                free_surface=np.ones(n, np.int8),
                vorticity=np.tile(np.arange(3), (n, 1)),
                neighbours=np.full(n, 30),
            )
    assert validate_cache(path) == []
    pvs = read_frames(path)[0]["primvars"]
    assert pvs["free_surface"].dtype == np.int32
    assert pvs["vorticity"].shape == (N0, 3) and pvs["vorticity"].dtype == np.float32
    assert pvs["neighbours"].dtype == np.int32


# ------------------------------------------------------------------------------------- each check catches its fault
def _set(stage, attr_name, frame, fn):
    attr = inst(stage).GetPrim().GetAttribute(attr_name)
    value = attr.Get(frame)
    attr.Set(fn(value), frame)


def _dup_id(stage):
    _set(stage, "ids", 5, lambda v: Vt.Int64Array([v[0], v[0], *list(v)[2:]]))


def _bad_proto_index(stage):
    _set(stage, "protoIndices", 7, lambda v: Vt.IntArray([1, *list(v)[1:]]))


def _negative_proto_index(stage):
    _set(stage, "protoIndices", 7, lambda v: Vt.IntArray([*list(v)[:-1], -1]))


def _small_extent(stage):
    _set(stage, "extent", 12, lambda v: Vt.Vec3fArray([v[0] + Gf.Vec3f(0.5 * RADIUS), v[1]]))


def _no_pad_extent(stage):
    # the bounds of the bare points, without the particle radius
    pos = np.array(inst(stage).GetPositionsAttr().Get(3))
    _set(stage, "extent", 3, lambda v: Vt.Vec3fArray.FromNumpy(np.stack([pos.min(0), pos.max(0)])))


def _short_velocities(stage):
    _set(stage, "velocities", 4, lambda v: v[:-1])


def _short_ids(stage):
    _set(stage, "ids", 15, lambda v: v[:-2])


def _short_positions(stage):
    _set(stage, "positions", 15, lambda v: v[:-1])


def _short_primvar(stage):
    _set(stage, "primvars:density", 9, lambda v: v[:-1])


def _stale_primvar(stage):
    # a primvar whose sample at the frame where N drops is missing holds the longer previous value
    inst(stage).GetPrim().GetAttribute("primvars:pressure").ClearAtTime(REMOVED_AT)


def _velocities_per_time_code(stage):
    attr = inst(stage).GetVelocitiesAttr()
    for f in FRAMES:
        attr.Set(Vt.Vec3fArray.FromNumpy(np.array(attr.Get(f)) / FPS), f)


def _velocities_reversed(stage):
    _set(stage, "velocities", 8, lambda v: Vt.Vec3fArray.FromNumpy(-np.array(v)))


def _meters_per_unit(stage):
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.centimeters)


def _tcps_mismatch(stage):
    stage.SetFramesPerSecond(30.0)


def _no_default_prim(stage):
    stage.ClearDefaultPrim()


def _no_up_axis(stage):
    stage.ClearMetadata("upAxis")


def _bad_end_time(stage):
    stage.SetEndTimeCode(FRAMES[-1] + 5)


def _dangling_prototype(stage):
    inst(stage).GetPrototypesRel().SetTargets(["/Sim/Droplets/Prototypes/Missing"])


def _nan_position(stage):
    _set(stage, "positions", 2, lambda v: Vt.Vec3fArray([Gf.Vec3f(float("nan")), *list(v)[1:]]))


FAULTS = {
    "duplicate id": (_dup_id, "@ frame 5: ids are not unique"),
    "protoIndex out of range": (_bad_proto_index, "@ frame 7: 1 protoIndices outside [0, 1)"),
    "negative protoIndex": (_negative_proto_index, "@ frame 7: 1 protoIndices outside [0, 1)"),
    "extent too small": (_small_extent, "@ frame 12: extent"),
    "extent without radius pad": (_no_pad_extent, "@ frame 3: extent"),
    "short velocities": (_short_velocities, "@ frame 4: velocities has 199 entries, positions 200"),
    "short ids": (_short_ids, "@ frame 15: ids has 195 entries, positions 197"),
    "short positions": (_short_positions, "@ frame 15: protoIndices has 197 entries, positions 196"),
    "short primvar": (_short_primvar, "@ frame 9: primvars:density (vertex) has 199 values, expected 200"),
    "stale primvar": (_stale_primvar, f"@ frame {REMOVED_AT}: primvars:pressure (vertex) has 200 values, expected 197"),
    "velocities per time code": (_velocities_per_time_code, "velocities disagree with the motion"),
    "velocities reversed": (_velocities_reversed, "@ frame 7 -> frame 8: velocities disagree"),
    "metersPerUnit": (_meters_per_unit, "metersPerUnit is 0.01"),
    "tcps != fps": (_tcps_mismatch, "timeCodesPerSecond (24) != framesPerSecond (30)"),
    "no defaultPrim": (_no_default_prim, "defaultPrim is not set"),
    "no upAxis": (_no_up_axis, "upAxis is not authored"),
    "endTimeCode": (_bad_end_time, "endTimeCode 25 != last positions sample 20"),
    "dangling prototype": (_dangling_prototype, "prototype target /Sim/Droplets/Prototypes/Missing does not exist"),
    "non-finite position": (_nan_position, "@ frame 2: positions contain non-finite values"),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_check_catches_fault(fault, cache, tmp_path):
    edit, expected = FAULTS[fault]
    problems = corrupt(cache, tmp_path, edit)
    assert any(expected in p for p in problems), (expected, problems)


def test_usd_validation_errors_are_reported(cache, tmp_path):
    problems = corrupt(cache, tmp_path, _no_default_prim)
    assert any("usdValidation:StageMetadataChecker.MissingDefaultPrim" in p for p in problems), problems
    problems = corrupt(cache, tmp_path, _no_up_axis)
    assert any("usdGeomValidators:StageMetadataChecker.MissingUpAxisMetadata" in p for p in problems), problems


def test_velocity_problems_are_summarised(cache, tmp_path):
    problems = corrupt(cache, tmp_path, _velocities_per_time_code)
    assert len(problems) == 6, problems  # 5 frame pairs one by one, then one summary line
    assert "median |dx/dt| / |v| = 24" in problems[0]
    assert "and 14 more frame pairs" in problems[-1]


def test_unedited_copy_stays_valid(cache, tmp_path):
    assert corrupt(cache, tmp_path, lambda stage: None) == []


def test_velocity_check_only_flags_the_bad_pair_and_can_be_disabled(cache, tmp_path):
    problems = corrupt(cache, tmp_path, _velocities_reversed)
    assert len([p for p in problems if "velocities disagree" in p]) == 2  # pairs 7->8 and 8->9
    dst = tmp_path / f"corrupt{cache.suffix}"
    assert validate_cache(dst, velocity_rtol=None) == []


def test_velocity_check_matches_by_id_across_removal(tmp_path):
    # removal of particles from the *middle* of the arrays: index matching would fail, id matching must not
    path = tmp_path / "shuffle.usdc"
    with UsdCacheWriter(path, FPS, RADIUS, primvars=()) as w:
        for f in FRAMES[:6]:
            pos, vel, ids = ballistic(f)
            keep = np.ones(len(ids), bool)
            if f >= 3:
                keep[50:60] = False
            order = np.random.default_rng(f).permutation(int(keep.sum()))  # arrays reordered every frame
            w.add_frame(f, pos[keep][order], vel[keep][order], ids[keep][order])
    assert validate_cache(path) == []


def test_missing_file_is_a_problem_not_an_exception(tmp_path):
    problems = validate_cache(tmp_path / "nope.usdc")
    assert len(problems) == 1 and "cannot open" in problems[0]


# ------------------------------------------------------------------------------------------- atomicity
def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir() if ".tmp-" in p.name) if directory.exists() else []


def test_exception_inside_with_writes_nothing(tmp_path):
    path = tmp_path / "sub" / "fail.usdc"
    with pytest.raises(RuntimeError, match="boom"), UsdCacheWriter(path, FPS, RADIUS) as w:
        pos, vel, ids = ballistic(1)
        w.add_frame(1, pos, vel, ids, density=np.ones(len(ids)))
        raise RuntimeError("boom")
    assert not path.exists()
    assert _leftovers(path.parent) == []
    with pytest.raises(RuntimeError, match="closed"):
        w.add_frame(2, pos, vel, ids)


@pytest.mark.parametrize("ext", ["usdc", "usda"])
def test_failed_write_does_not_clobber_existing_target(tmp_path, ext):
    path = write_cache(tmp_path / f"shot.{ext}", frames=FRAMES[:4])
    before = path.read_bytes()
    # 1) exception inside the with block
    with pytest.raises(KeyError), UsdCacheWriter(path, FPS, RADIUS) as w:
        pos, vel, ids = ballistic(1)
        w.add_frame(1, pos * 2, vel, ids)
        raise KeyError("sim crashed")
    assert path.read_bytes() == before
    # 2) invalid input inside the with block
    with pytest.raises(ValueError, match="unique"), UsdCacheWriter(path, FPS, RADIUS) as w:
        pos, vel, ids = ballistic(1)
        w.add_frame(1, pos, vel, np.zeros_like(ids))
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []
    assert validate_cache(path) == []


def test_failure_during_replace_removes_temp_and_keeps_target(tmp_path, monkeypatch):
    path = write_cache(tmp_path / "shot.usdc", frames=FRAMES[:3])
    before = path.read_bytes()
    seen = []

    def failing_replace(src, dst):
        seen.append(src)
        assert src.exists() and src.name.endswith(".usdc") and ".tmp-" in src.name
        raise OSError("disk full")

    monkeypatch.setattr(usd_cache.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        write_cache(path, frames=FRAMES[:5])
    assert seen and not seen[0].exists()
    assert path.read_bytes() == before
    assert _leftovers(tmp_path) == []


def test_success_leaves_no_temp_and_creates_parents(tmp_path):
    path = tmp_path / "a" / "b" / "c" / "shot.usda"
    w = UsdCacheWriter(path, FPS, RADIUS)
    pos, vel, ids = ballistic(1)
    w.add_frame(1, pos, vel, ids)
    assert not path.parent.exists()  # nothing touches the disk before close()
    assert w.close() == path
    assert w.close() == path  # idempotent
    assert path.is_file() and _leftovers(path.parent) == []
    assert validate_cache(path) == []


def test_overwrite_replaces_previous_cache(tmp_path):
    path = write_cache(tmp_path / "shot.usdc", frames=FRAMES[:3])
    assert len(read_frames(path)) == 3
    write_cache(path, frames=FRAMES[:6])
    assert len(read_frames(path)) == 6  # not served stale from Sdf's layer registry
    assert validate_cache(path) == []


def test_close_without_frames_raises_and_writes_nothing(tmp_path):
    path = tmp_path / "none.usdc"
    with pytest.raises(ValueError, match="no frames"), UsdCacheWriter(path, FPS, RADIUS):
        pass
    assert not path.exists() and _leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------- input validation
def _good():
    pos, vel, ids = ballistic(1)
    return {"positions": pos, "velocities": vel, "ids": ids, **primvars_for(len(ids), 1)}


BAD_FRAMES = {
    "positions (N, 2)": (lambda d: d.update(positions=d["positions"][:, :2]), "positions must have shape"),
    "positions 1-D": (lambda d: d.update(positions=d["positions"].ravel()), "positions must have shape"),
    "nan position": (lambda d: d["positions"].__setitem__((4, 1), np.nan), "non-finite"),
    "inf velocity": (lambda d: d["velocities"].__setitem__((4, 1), np.inf), "non-finite"),
    "float32 overflow": (lambda d: d["positions"].__setitem__((0, 0), 1e39), "non-finite"),
    "velocities short": (lambda d: d.update(velocities=d["velocities"][:-1]), "velocities has 199 rows"),
    "ids short": (lambda d: d.update(ids=d["ids"][:-1]), r"ids must have shape \(200,\)"),
    "ids duplicated": (lambda d: d["ids"].__setitem__(1, d["ids"][0]), "ids must be unique"),
    "ids float": (lambda d: d.update(ids=d["ids"].astype(float)), "ids must be integers"),
    "primvar short": (lambda d: d.update(density=d["density"][:-1]), "primvar 'density' must have shape"),
    "primvar nan": (lambda d: d["pressure"].__setitem__(3, np.nan), "primvar 'pressure' has 1 non-finite"),
    "primvar unknown": (lambda d: d.update(temperature=np.zeros(200)), r"unknown primvar\(s\) \['temperature'\]"),
    "primvar strings": (lambda d: d.update(density=np.array(["a"] * 200)), "must be bool, integer or float"),
}


@pytest.mark.parametrize("case", list(BAD_FRAMES))
def test_add_frame_rejects_bad_input_without_side_effects(case, tmp_path):
    mutate, message = BAD_FRAMES[case]
    path = tmp_path / "v.usda"
    w = UsdCacheWriter(path, FPS, RADIUS)
    data = _good()
    mutate(data)
    with pytest.raises(ValueError, match=message):
        w.add_frame(1, **data)
    assert not path.exists()
    # nothing was authored: the writer goes on to produce a valid cache
    for f in (1, 2):
        pos, vel, ids = ballistic(f)
        w.add_frame(f, pos, vel, ids, **primvars_for(len(ids), f))
    w.close()
    assert validate_cache(path) == []
    assert [fr["frame"] for fr in read_frames(path)] == [1, 2]


def test_add_frame_rejects_inconsistent_sequences(tmp_path):
    w = UsdCacheWriter(tmp_path / "s.usdc", FPS, RADIUS)
    pos, vel, ids = ballistic(2)
    w.add_frame(2, pos, vel, ids, density=np.ones(len(ids)), free_surface=np.ones(len(ids), bool))
    with pytest.raises(ValueError, match="strictly increasing"):
        w.add_frame(2, pos, vel, ids, density=np.ones(len(ids)), free_surface=np.ones(len(ids), bool))
    with pytest.raises(ValueError, match="strictly increasing"):
        w.add_frame(1, pos, vel, ids, density=np.ones(len(ids)), free_surface=np.ones(len(ids), bool))
    with pytest.raises(ValueError, match="same primvars"):
        w.add_frame(3, pos, vel, ids, density=np.ones(len(ids)))
    with pytest.raises(ValueError, match="is bool"):
        w.add_frame(3, pos, vel, ids, density=np.ones(len(ids)), free_surface=np.full(len(ids), 0.5))
    with pytest.raises(ValueError, match="frame must be an integer"):
        w.add_frame(3.0, pos, vel, ids, density=np.ones(len(ids)), free_surface=np.ones(len(ids), bool))
    w.add_frame(3, pos, vel, ids, density=np.ones(len(ids), np.int32), free_surface=np.ones(len(ids), np.int64))
    assert w.frames == [2, 3]
    w.discard()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"path": "x.abc"}, "must end in one of"),
        ({"fps": 0}, "fps must be positive"),
        ({"particle_radius": -1.0}, "particle_radius must be positive"),
        ({"up_axis": "X"}, "up_axis must be"),
        ({"primvars": ("ok", "bad name")}, "not a valid USD"),
        ({"scene_metadata": {"a": None}}, r"scene_metadata\['a'\] has unsupported type NoneType"),
        ({"scene_metadata": {"bodies": [{"r": 1}]}}, "use a nested dict"),
        ({"scene_metadata": {"mixed": [1, "a"]}}, "lists must hold"),
        ({"scene_metadata": {3: 1}}, "must be a non-empty str"),
        ({"solid_positions": np.zeros((4, 2))}, "solid_positions must have shape"),
        ({"solid_radius": 0.1}, "solid_radius given without solid_positions"),
    ],
)
def test_constructor_rejects_bad_arguments(kwargs, message, tmp_path):
    args = {"path": tmp_path / "c.usdc", "fps": FPS, "particle_radius": RADIUS, **kwargs}
    with pytest.raises(ValueError, match=message):
        UsdCacheWriter(args.pop("path"), args.pop("fps"), args.pop("particle_radius"), **args)


def test_vector_metadata_round_trip(tmp_path):
    meta = {"corners": [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]], "flags": [True, False], "empty": {}, "path": tmp_path}
    path = tmp_path / "m.usda"
    with UsdCacheWriter(path, FPS, RADIUS, scene_metadata=meta) as w:
        pos, vel, ids = ballistic(1)
        w.add_frame(1, pos, vel, ids)
    got = read_metadata(path)["customLayerData"]
    assert got == {
        "corners": [(0.0, 0.0, 0.0), (1.0, 2.0, 3.0)],
        "flags": [True, False],
        "empty": {},
        "path": str(tmp_path),
    }
