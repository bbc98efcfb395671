#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "engine/anatomy/mesh_check.h"
#include "tests/anatomy/mesh_fixtures.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

using fixtures::unit_cube;

// A torus of n × m quads split into triangles, consistently wound.
TriangleMesh torus(int n, int m, double big_r, double small_r) {
  TriangleMesh t;
  for (int i = 0; i < n; ++i) {
    const double u = 2.0 * std::numbers::pi * i / n;
    for (int j = 0; j < m; ++j) {
      const double v = 2.0 * std::numbers::pi * j / m;
      t.vertices.emplace_back((big_r + small_r * std::cos(v)) * std::cos(u),
                              (big_r + small_r * std::cos(v)) * std::sin(u), small_r * std::sin(v));
    }
  }
  auto id = [&](int i, int j) { return ((i + n) % n) * m + (j + m) % m; };
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < m; ++j) {
      t.facets.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      t.facets.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  }
  return t;
}

TEST(MeshCheck, CubeIsWatertightSphere) {
  const MeshCheck c = check_mesh(unit_cube());
  EXPECT_EQ(c.vertex_count, 8);
  EXPECT_EQ(c.edge_count, 18);
  EXPECT_EQ(c.facet_count, 12);
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_EQ(c.component_count, 1);
  EXPECT_EQ(c.boundary_edge_count, 0);
  EXPECT_EQ(c.non_manifold_edge_count, 0);
  EXPECT_EQ(c.inconsistent_edge_count, 0);
  EXPECT_EQ(c.degenerate_facet_count, 0);
  EXPECT_EQ(c.unreferenced_vertex_count, 0);
  EXPECT_TRUE(c.boundary_loops.empty());
  EXPECT_TRUE(c.watertight());
}

TEST(MeshCheck, CubeWithoutOneFacetHasOneTriangularBoundaryLoop) {
  TriangleMesh m = unit_cube();
  const Facet removed = m.facets[5];  // {1, 5, 4}
  m.facets.erase(m.facets.begin() + 5);
  const MeshCheck c = check_mesh(m);
  EXPECT_EQ(c.boundary_edge_count, 3);
  EXPECT_EQ(c.euler_characteristic, 1);  // a disc
  EXPECT_FALSE(c.watertight());
  ASSERT_EQ(c.boundary_loops.size(), 1u);
  std::vector<int> loop = c.boundary_loops[0];
  ASSERT_EQ(loop.size(), 3u);
  // The loop runs the remaining facets' way, i.e. the reverse of the removed facet.
  const auto it = std::find(loop.begin(), loop.end(), removed[0]);
  ASSERT_NE(it, loop.end());
  std::rotate(loop.begin(), it, loop.end());
  EXPECT_EQ(loop, (std::vector<int>{removed[0], removed[2], removed[1]}));
}

TEST(MeshCheck, FlippedFacetGivesThreeInconsistentEdges) {
  TriangleMesh m = unit_cube();
  std::swap(m.facets[3][0], m.facets[3][1]);
  const MeshCheck c = check_mesh(m);
  EXPECT_EQ(c.inconsistent_edge_count, 3);
  EXPECT_EQ(c.boundary_edge_count, 0);
  EXPECT_EQ(c.euler_characteristic, 2);
  EXPECT_FALSE(c.watertight());
}

TEST(MeshCheck, FinIsNonManifold) {
  TriangleMesh m = unit_cube();
  m.vertices.emplace_back(0.5, -1.0, -1.0);
  m.facets.push_back({0, 1, 8});  // edge 0–1 is now in three facets
  const MeshCheck c = check_mesh(m);
  EXPECT_EQ(c.non_manifold_edge_count, 1);
  EXPECT_EQ(c.non_manifold_edges, (std::vector<int>{0, 1}));
  EXPECT_EQ(c.boundary_edge_count, 2);  // 1–8 and 8–0: an open chain, not a loop
  EXPECT_TRUE(c.boundary_loops.empty());
  EXPECT_EQ(c.component_count, 1);
  EXPECT_FALSE(c.watertight());
}

TEST(MeshCheck, TorusHasEulerCharacteristicZero) {
  const MeshCheck c = check_mesh(torus(12, 8, 3.0, 1.0));
  EXPECT_EQ(c.vertex_count, 96);
  EXPECT_EQ(c.facet_count, 192);
  EXPECT_EQ(c.edge_count, 288);
  EXPECT_EQ(c.euler_characteristic, 0);
  EXPECT_TRUE(c.watertight());
}

TEST(MeshCheck, DegenerateAndUnreferencedAndComponents) {
  TriangleMesh m = unit_cube();
  TriangleMesh second = unit_cube();
  const int offset = static_cast<int>(m.vertices.size());
  for (const Vec3& p : second.vertices) m.vertices.push_back(p + Vec3(3.0, 0.0, 0.0));
  for (const Facet& t : second.facets) m.facets.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
  MeshCheck c = check_mesh(m);
  EXPECT_EQ(c.component_count, 2);
  EXPECT_EQ(c.euler_characteristic, 4);
  EXPECT_TRUE(c.watertight());

  m.vertices.emplace_back(10.0, 10.0, 10.0);  // unreferenced
  c = check_mesh(m);
  EXPECT_EQ(c.unreferenced_vertex_count, 1);
  EXPECT_EQ(c.euler_characteristic, 4);  // over referenced vertices only

  TriangleMesh d = unit_cube();
  d.facets.push_back({0, 0, 1});                   // repeated vertex
  d.vertices.emplace_back(0.5, 0.0, 0.0);          // on edge 0–1: zero area with 0 and 1
  d.facets.push_back({0, 1, 8});
  c = check_mesh(d);
  EXPECT_EQ(c.degenerate_facet_count, 2);
  EXPECT_FALSE(c.watertight());
}

TEST(MeshCheck, DegenerateThresholdIsRelativeToScale) {
  // The same cube at 1 mm and at 1 km: a sliver of relative area 1e-14 is degenerate at both scales.
  for (double scale : {1e-3, 1e3}) {
    TriangleMesh m = unit_cube();
    for (Vec3& p : m.vertices) p *= scale;
    m.vertices.push_back(Vec3(0.5, 1e-14, 0.0) * scale);
    m.facets.push_back({0, 1, 8});
    m.vertices.push_back(Vec3(0.5, 1e-3, 0.0) * scale);
    m.facets.push_back({0, 1, 9});  // relative area 5e-4: not degenerate
    EXPECT_EQ(check_mesh(m).degenerate_facet_count, 1) << "scale " << scale;
  }
}

TEST(MeshCheck, OutOfRangeIndexIsInputError) {
  TriangleMesh m = unit_cube();
  m.facets.push_back({0, 1, 42});
  EXPECT_THROW(check_mesh(m), InputError);
}

TEST(MeshCheck, EmptyMesh) {
  const MeshCheck c = check_mesh(TriangleMesh{});
  EXPECT_EQ(c.facet_count, 0);
  EXPECT_EQ(c.euler_characteristic, 0);
  EXPECT_FALSE(c.watertight());
}

}  // namespace
}  // namespace endo::anatomy
