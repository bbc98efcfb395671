// Triangle surfaces of the vessel lumen.
//
// Units: SI (metres) inside the engine; importers convert at load. Algorithms
// are unit-agnostic and take tolerances relative to the mesh's scale.
//
// Orientation convention: facets are counter-clockwise seen from outside the
// lumen, so facet normals point out of the lumen into the wall (outward for a
// closed vessel). The wall is extruded along +normal.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace endo::anatomy {

using Vec3 = Eigen::Vector3d;
using Facet = std::array<int, 3>;

struct TriangleMesh {
  std::vector<Vec3> vertices;
  std::vector<Facet> facets;
};

// Unit normal of facet f (zero vector for a degenerate facet).
Vec3 facet_normal(const TriangleMesh& mesh, int f);
double facet_area(const TriangleMesh& mesh, int f);
double surface_area(const TriangleMesh& mesh);
// Signed volume by the divergence theorem: positive for a closed mesh with
// outward normals; for an open mesh it depends on the origin.
double enclosed_volume(const TriangleMesh& mesh);
// Angle-weighted unit vertex normals (Thürmer & Wüthrich 1998).
std::vector<Vec3> vertex_normals(const TriangleMesh& mesh);
// Axis-aligned bounds {min, max}; both zero for an empty mesh.
std::array<Vec3, 2> bounds(const TriangleMesh& mesh);

}  // namespace endo::anatomy
