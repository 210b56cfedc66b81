"""Write the procedural meshes of the packaged scenes (run from the repository root:
``python scenes/assets/make_assets.py``; ``tests/test_mesh_colliders_scene.py`` checks the committed files
match).

leaf.obj: a leaf-shaped open sheet in metres, 13 mm long (x), up to 8 mm wide (z), curved into a trough
across its width (y = z^2 / (2 R_c), R_c = 12 mm, so its rim rises ~0.7 mm), face normals up (+y, the
wet side). 49 x 17 vertices, 1536 triangles.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
LENGTH = 13.0e-3  # m
HALF_WIDTH = 4.0e-3  # m
TROUGH_RADIUS = 12.0e-3  # m
NX, NZ = 49, 17


def leaf_obj() -> str:
    """The OBJ text of the leaf (vertices to 0.1 um)."""
    xs = np.linspace(-0.5 * LENGTH, 0.5 * LENGTH, NX)
    half = HALF_WIDTH * np.sqrt(np.clip(1.0 - (xs / (0.5 * LENGTH + 0.5e-3)) ** 2, 0.0, None))
    lines = ["# dropsph-warp leaf: open sheet, metres, normals +y (scenes/assets/make_assets.py)"]
    for x, w in zip(xs, half, strict=True):
        for s in np.linspace(-1.0, 1.0, NZ):
            z = s * w
            lines.append(f"v {x:.7f} {z * z / (2.0 * TROUGH_RADIUS):.7f} {z:.7f}")
    for i in range(NX - 1):
        for k in range(NZ - 1):
            a = i * NZ + k + 1  # OBJ indices are 1-based
            b, c, d = a + NZ, a + NZ + 1, a + 1
            # counter-clockwise seen from +y: (x, z) -> (x + dx, z) -> (x + dx, z + dz) winds to -y, so reverse
            lines.append(f"f {a} {d} {c}")
            lines.append(f"f {a} {c} {b}")
    return "\n".join(lines) + "\n"


ASSETS = {"leaf.obj": leaf_obj}


def main(check: bool = False) -> int:
    stale = []
    for name, make in ASSETS.items():
        text = make()
        path = HERE / name
        if check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
            print(f"wrote {path}")
    if stale:
        print("stale: " + ", ".join(stale))
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main(check="--check" in sys.argv))
