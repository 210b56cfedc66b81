"""Runs inside Blender's Python (the ``bpy`` package, its own virtual environment): imports a dropsph-warp USD
cache with ``bpy.ops.wm.usd_import``, records what Blender sees at the asked frames, renders one frame.

    python import_cache.py CACHE.usd OUT_DIR FRAME [FRAME ...]

Writes ``OUT_DIR/frame_<f>.npy`` (the instance positions in Blender's world, metres, Z up; for a
``UsdGeomPoints`` cache ``OUT_DIR/points_<f>.npy`` holds the point-cloud positions instead), ``OUT_DIR/report.json``
(instance counts, mesh vertex and face counts, the objects and their types) and ``OUT_DIR/render.png`` (Cycles on
the CPU at 96x72, the last asked frame). Numpy here is Blender's (1.26), so nothing of dropsph-warp is imported.
"""

import json
import sys
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector


def main(cache: str, out: str, frames: list[int]) -> None:
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.wm.usd_import(filepath=cache)
    scene = bpy.context.scene
    report = {
        "import": sorted(result),
        "objects": {ob.name: ob.type for ob in bpy.data.objects},
        "frame_range": [scene.frame_start, scene.frame_end],
        "frames": {},
    }
    for f in frames:
        scene.frame_set(f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        positions, meshes = [], {}
        for inst in depsgraph.object_instances:
            if inst.is_instance:
                positions.append(tuple(inst.matrix_world.translation))
            elif inst.object.type == "MESH" and inst.object.name != "Particle":
                mesh = inst.object.data
                meshes[inst.object.name] = {"vertices": len(mesh.vertices), "faces": len(mesh.polygons)}
            elif inst.object.type == "POINTCLOUD":
                cloud = inst.object.data
                meshes[inst.object.name] = {"points": len(cloud.points)}
                if inst.object.name == "Droplets" and len(cloud.points):
                    # a UsdGeomPoints cache: the points themselves, in world space
                    co = np.empty(3 * len(cloud.points))
                    cloud.attributes["position"].data.foreach_get("vector", co)
                    m = np.array(inst.object.matrix_world)
                    pts = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
                    np.save(out_dir / f"points_{f}.npy", pts)
        np.save(out_dir / f"frame_{f}.npy", np.array(positions, dtype=np.float64).reshape(-1, 3))
        report["frames"][str(f)] = {"instances": len(positions), "geometry": meshes}

    # one small render of the last frame: a camera framing the liquid, a sun, Cycles on the CPU
    pts = np.load(out_dir / f"frame_{frames[-1]}.npy")
    centre = Vector(pts.mean(axis=0)) if len(pts) else Vector((0.0, 0.0, 0.0))
    size = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.01
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = centre + Vector((1.2, -1.6, 1.0)) * size * 1.6
    cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.clip_start, cam.data.clip_end = 1e-3 * size, 100.0 * size  # millimetre scene: the 0.1 m default clips it
    scene.camera = cam
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", type="SUN"))
    sun.rotation_euler = (0.6, 0.2, 0.5)
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (0.8, 0.8, 0.85)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 96, 72, 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(out_dir / "render.png")
    bpy.ops.render.render(write_still=True)
    report["render"] = str(out_dir / "render.png")
    (out_dir / "report.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], [int(f) for f in sys.argv[3:]])
