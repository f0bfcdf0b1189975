"""Triangle meshes of the primitive shapes the lean renderer draws (numpy only, no GL, no Drake).

Each mesh is in the shape's own frame G with Drake's conventions (a Box centred at the origin
with sizes along x, y, z; a Cylinder centred at the origin with its axis along z), outward
normals and counter-clockwise triangles seen from outside. The texture coordinates reproduce
the ones Drake's ``RenderEngineVtk`` gives the same shapes, so a texture lands on the same
part of a face in both engines:

- Box: the image fills each face once; the face frame (u along ``Fx``, v along ``Fy``) of
  each face is Drake's (``+x``: ``y, z``; ``-x``: ``-y, z``; ``+y``: ``-x, z``; ``-y``:
  ``x, z``; ``+z``: ``x, y``; ``-z``: ``x, -y``), ``(u, v) = (0, 0)`` at the face's
  ``(-Fx, -Fy)`` corner.
- Cylinder: VTK's cylinder source as Drake orients it: ``segments`` facets with smooth
  normals, ``u = |2 i / segments - 1|`` around the axis (vertex ``i`` at the angle
  ``theta = 2 pi i / segments`` from ``-y`` towards ``-x``), ``v`` from 0 at the bottom to 1 at
  the top; the caps take their (x, y) position in metres as (u, -v) (VTK's convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Facets around a cylinder (VTK's cylinder resolution in Drake).
CYLINDER_SEGMENTS = 50

# For each face of a box: (axis of Fx, sign, axis of Fy, sign, axis of the normal Fz, sign).
_BOX_FACES = (
    (1, 1, 2, 1, 0, 1),  # +x
    (1, -1, 2, 1, 0, -1),  # -x
    (0, -1, 2, 1, 1, 1),  # +y
    (0, 1, 2, 1, 1, -1),  # -y
    (0, 1, 1, 1, 2, 1),  # +z
    (0, 1, 1, -1, 2, -1),  # -z
)


@dataclass(frozen=True)
class TriangleMesh:
    """Vertex arrays of a mesh: ``positions`` (N, 3) m, ``normals`` (N, 3) unit, ``uvs``
    (N, 2) texture coordinates, ``triangles`` (M, 3) vertex indices, counter-clockwise seen
    from the side the normals point to."""

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    triangles: np.ndarray

    def interleaved(self) -> np.ndarray:
        """(N, 8) float32 rows ``[x, y, z, nx, ny, nz, u, v]`` (one vertex buffer)."""
        return np.ascontiguousarray(
            np.hstack((self.positions, self.normals, self.uvs)), dtype=np.float32
        )


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
    return value


def _ccw(positions: np.ndarray, normals: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """``triangles`` reordered where needed so that each is counter-clockwise about its normal."""
    a, b, c = (positions[triangles[:, k]] for k in range(3))
    facing = np.einsum("ij,ij->i", np.cross(b - a, c - a), normals[triangles].sum(axis=1))
    out = triangles.copy()
    flip = facing < 0.0
    out[flip] = out[flip][:, ::-1]
    return out


def box_mesh(width: float, depth: float, height: float) -> TriangleMesh:
    """A box of sizes ``width`` x ``depth`` x ``height`` m along x, y, z (24 vertices)."""
    size = np.array(
        [_positive("width", width), _positive("depth", depth), _positive("height", height)]
    )
    positions, normals, uvs, triangles = [], [], [], []
    for fx, sx, fy, sy, fz, sz in _BOX_FACES:
        Fx, Fy, Fz = np.zeros(3), np.zeros(3), np.zeros(3)
        Fx[fx], Fy[fy], Fz[fz] = sx, sy, sz
        centre = 0.5 * size[fz] * Fz
        first = len(positions)
        for x, y in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            positions.append(centre + x * 0.5 * size[fx] * Fx + y * 0.5 * size[fy] * Fy)
            normals.append(Fz)
            uvs.append((0.5 * (x + 1), 0.5 * (y + 1)))
        triangles += [(first, first + 1, first + 2), (first, first + 2, first + 3)]
    positions, normals = np.array(positions), np.array(normals)
    triangles = _ccw(positions, normals, np.array(triangles, dtype=np.uint32))
    return TriangleMesh(positions, normals, np.array(uvs, dtype=float), triangles)


def cylinder_mesh(radius: float, length: float, segments: int = CYLINDER_SEGMENTS) -> TriangleMesh:
    """A capped cylinder of ``radius`` and ``length`` m, axis along z (see the module)."""
    radius, length = _positive("radius", radius), _positive("length", length)
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 3:
        raise ValueError(f"segments must be an integer >= 3; got {segments!r}")
    i = np.arange(segments)
    theta = 2.0 * np.pi * i / segments
    ring = np.column_stack((np.sin(theta), -np.cos(theta), np.zeros(segments)))
    half = 0.5 * length
    bottom = radius * ring + [0.0, 0.0, -half]
    top = radius * ring + [0.0, 0.0, half]
    u = np.abs(2.0 * i / segments - 1.0)
    nxt = (i + 1) % segments
    # Side: vertices 0..n-1 bottom, n..2n-1 top.
    side_pos = np.vstack((bottom, top))
    side_nrm = np.vstack((ring, ring))
    side_uv = np.vstack(
        (np.column_stack((u, np.zeros(segments))), np.column_stack((u, np.ones(segments))))
    )
    side_tri = np.vstack(
        (
            np.column_stack((i, nxt, nxt + segments)),
            np.column_stack((i, nxt + segments, i + segments)),
        )
    )
    # Caps: a centre vertex plus the ring, flat normals.
    cap_pos, cap_nrm, cap_uv, cap_tri = [], [], [], []
    base = 2 * segments
    for z, nz, ring_pos in ((-half, -1.0, bottom), (half, 1.0, top)):
        pos = np.vstack(([0.0, 0.0, z], ring_pos))
        cap_pos.append(pos)
        cap_nrm.append(np.tile([0.0, 0.0, nz], (segments + 1, 1)))
        cap_uv.append(np.column_stack((pos[:, 0], -pos[:, 1])))
        cap_tri.append(np.column_stack((np.full(segments, base), base + 1 + i, base + 1 + nxt)))
        base += segments + 1
    positions = np.vstack([side_pos] + cap_pos)
    normals = np.vstack([side_nrm] + cap_nrm)
    uvs = np.vstack([side_uv] + cap_uv)
    triangles = _ccw(positions, normals, np.vstack([side_tri] + cap_tri).astype(np.uint32))
    return TriangleMesh(positions, normals, uvs, triangles)
