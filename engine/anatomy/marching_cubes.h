// Marching cubes: iso-surface of a scalar field on an image grid, as a closed,
// consistently oriented, welded triangle surface.
//
// Method (Lorensen & Cline 1987, with the face ambiguities resolved by the
// asymptotic decider of Nielson & Hamann 1991). No 256-case table: per cube the
// iso-segments of its six faces are built (marching squares on each face), the
// pairing on an ambiguous face being chosen by the sign of the face's bilinear
// saddle value; the directed segments chain into closed loops, and each loop is
// triangulated as a disk. Because a face's segments depend only on that face's
// four corner values, the two cubes sharing a face agree on it, and every edge
// of the output lies in exactly two facets (watertight 2-manifold). The cube
// interior is not analysed (Chernyaev's internal ambiguity, cases 4/6/7/10/12/13):
// each loop becomes its own disk, i.e. tunnels through a single cube are not made.
//
// Conventions:
//   - inside is value > iso (NaN counts as outside); facets are CCW seen from
//     outside, so normals point from inside (value > iso) to outside (value <= iso),
//     also when the image direction matrix is a reflection (det < 0);
//   - vertices are in physical space: ImageGeometry::index_to_physical of the
//     continuous index of each vertex;
//   - the grid is padded conceptually with one layer of "outside" voxels, so a
//     region touching the image border is closed there. A vertex on an edge to a
//     padding voxel sits half a voxel out, i.e. on the border of the image extent;
//   - a vertex on a grid edge is at the linear-interpolation zero crossing, with
//     the edge parameter clamped to [0.01, 0.99] so that a corner value equal to
//     (or within rounding of) the iso value never yields a zero-area facet. This
//     moves such a vertex by at most 0.01 voxel along the edge;
//   - each crossed grid edge yields one vertex, shared by all facets around it
//     (the output is welded). Loops of 3 vertices give one facet, loops of 4 two
//     facets (split by the diagonal that does not lie on a cube face), longer
//     loops a fan around an added vertex at the loop's centroid.
#pragma once

#include "engine/anatomy/image.h"
#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

// Iso-surface {value == iso} of a float field, oriented outward (towards value < iso).
// Throws InputError if the voxel count does not match the geometry's size.
TriangleMesh marching_cubes(const Image<float>& field, float iso);

// Boundary of a binary mask: voxels != 0 are inside (value 1), others 0, iso 0.5.
// Vertices fall on edge midpoints. For a smoother surface, pass a float field
// (e.g. a smoothed mask or a signed distance) to the overload above.
TriangleMesh marching_cubes(const Mask& mask);

// Value of the bilinear interpolant of a face at its saddle point (Nielson &
// Hamann 1991, eq. for the asymptotic decider): corners v00, v10, v01, v11 at
// (0,0), (1,0), (0,1), (1,1) of the face, values relative to the iso value:
//   (v00·v11 − v10·v01) / (v00 + v11 − v10 − v01).
// On an ambiguous face (v00, v11 on one side, v10, v01 on the other) a positive
// saddle value means the positive corners connect across the face, negative
// that the negative corners connect. Returns NaN where the interpolant has no
// saddle (denominator 0: the bilinear form degenerates to a linear one).
double face_saddle_value(double v00, double v10, double v01, double v11);

}  // namespace endo::anatomy
