#include <gtest/gtest.h>

#include <cmath>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {
namespace {

// A unit cube, outward-oriented: area 6, volume 1.
TriangleMesh unit_cube() {
  TriangleMesh m;
  for (int k = 0; k < 8; ++k) m.vertices.emplace_back(k & 1, (k >> 1) & 1, (k >> 2) & 1);
  m.facets = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
              {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

TEST(Mesh, CubeAreaAndVolume) {
  const TriangleMesh m = unit_cube();
  EXPECT_NEAR(surface_area(m), 6.0, 1e-12);
  EXPECT_NEAR(enclosed_volume(m), 1.0, 1e-12);
}

TEST(Mesh, CubeVertexNormalsPointOutAlongDiagonals) {
  const TriangleMesh m = unit_cube();
  const auto normals = vertex_normals(m);
  const Vec3 centre(0.5, 0.5, 0.5);
  for (size_t v = 0; v < m.vertices.size(); ++v) {
    const Vec3 expected = (m.vertices[v] - centre).normalized();
    EXPECT_NEAR(normals[v].dot(expected), 1.0, 1e-12) << "vertex " << v;
  }
}

}  // namespace
}  // namespace endo::anatomy
