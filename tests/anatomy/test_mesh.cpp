#include <gtest/gtest.h>

#include <cmath>

#include "engine/anatomy/mesh.h"
#include "tests/anatomy/mesh_fixtures.h"

namespace endo::anatomy {
namespace {

using fixtures::unit_cube;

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
