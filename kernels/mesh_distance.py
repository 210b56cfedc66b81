"""Signed distance of points to a triangle mesh (``wp.Mesh``), for sampling mesh solids.

- Closed (watertight) meshes: the sign is the mesh's winding number (inside where it exceeds 1/2),
  robust to sliver triangles and concave edges where the closest-feature normal can mislead.
- Open meshes (a leaf, a sheet): there is no inside; the solid side is the one the face normals point
  away from, so the sign is that of (x - x_c) . n_f with x_c the closest point and n_f its face normal.
  ``lateral`` is the part of x - x_c along the surface: large only past the sheet's rim.

The distance is |x - x_c| [m]; ``normal`` is the unit face normal at x_c (outward / into the fluid);
``closest_face`` the face of x_c (-1: nothing within ``max_dist``), for a float64 recomputation on the host.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def mesh_signed_distance(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    max_dist: float,
    closed: int,
    # outputs
    signed_distance: wp.array(dtype=float),
    normal: wp.array(dtype=wp.vec3),
    lateral: wp.array(dtype=float),
    closest_face: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    p = points[i]
    signed_distance[i] = 1.0e30  # "farther than max_dist"
    normal[i] = wp.vec3(0.0)
    lateral[i] = 0.0
    closest_face[i] = -1
    q = wp.mesh_query_point_no_sign(mesh, p, max_dist)
    if not q.result:
        return
    closest_face[i] = q.face
    cp = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
    n = wp.mesh_eval_face_normal(mesh, q.face)
    d = p - cp
    dist = wp.length(d)
    s = float(1.0)
    if closed != 0:
        w = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist, 2.0, 0.5)
        if w.sign < 0.0:
            s = -1.0
    elif wp.dot(d, n) < 0.0:
        s = -1.0
    signed_distance[i] = s * dist
    normal[i] = n
    lateral[i] = wp.length(d - wp.dot(d, n) * n)
