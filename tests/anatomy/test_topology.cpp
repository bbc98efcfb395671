#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "engine/anatomy/mesh_check.h"
#include "engine/anatomy/topology.h"
#include "engine/error.h"
#include "mesh_fixtures.h"

namespace endo::anatomy {
namespace {

bool facet_has(const Facet& f, int v) { return f[0] == v || f[1] == v || f[2] == v; }

// Invariants that hold for any manifold, consistently oriented mesh.
void expect_invariants(const TriangleMesh& mesh, const Topology& topo) {
  const int nf = topo.facet_count();
  ASSERT_EQ(nf, static_cast<int>(mesh.facets.size()));
  // Edges: a < b, and the edge's facets contain both vertices.
  for (int e = 0; e < topo.edge_count(); ++e) {
    const auto [a, b] = topo.edge_vertices[static_cast<size_t>(e)];
    EXPECT_LT(a, b);
    for (int f : topo.edge_facets[static_cast<size_t>(e)]) {
      if (f < 0) continue;
      EXPECT_TRUE(facet_has(mesh.facets[static_cast<size_t>(f)], a) && facet_has(mesh.facets[static_cast<size_t>(f)], b));
      EXPECT_EQ(topo.edge_of_facet(f, a, b), e);
      EXPECT_EQ(topo.edge_of_facet(f, b, a), e);
    }
    EXPECT_EQ(topo.edge_between(a, b), e);
    EXPECT_EQ(topo.edge_between(b, a), e);
    EXPECT_EQ(topo.is_boundary_edge[static_cast<size_t>(e)] != 0, topo.edge_facets[static_cast<size_t>(e)][1] < 0);
    // f0 traverses a → b on an interior edge.
    if (topo.edge_facets[static_cast<size_t>(e)][1] >= 0) {
      const int f0 = topo.edge_facets[static_cast<size_t>(e)][0];
      const int k = topo.local_vertex(f0, a);
      EXPECT_EQ(mesh.facets[static_cast<size_t>(f0)][static_cast<size_t>((k + 1) % 3)], b);
    }
  }
  for (int f = 0; f < nf; ++f) {
    const Facet& t = mesh.facets[static_cast<size_t>(f)];
    for (int k = 0; k < 3; ++k) {
      const int e = topo.facet_edges[static_cast<size_t>(f)][static_cast<size_t>(k)];
      const int a = t[static_cast<size_t>(k)];
      const int b = t[static_cast<size_t>((k + 1) % 3)];
      // Edge k joins facet vertex k and k + 1.
      EXPECT_EQ(topo.edge_vertices[static_cast<size_t>(e)], (std::array<int, 2>{std::min(a, b), std::max(a, b)}));
      EXPECT_EQ(topo.opposite_vertex(f, e), t[static_cast<size_t>((k + 2) % 3)]);
      const int g = topo.facet_neighbors[static_cast<size_t>(f)][static_cast<size_t>(k)];
      EXPECT_EQ(topo.facet_across(f, e), g);
      if (g < 0) {
        EXPECT_TRUE(topo.is_boundary_edge[static_cast<size_t>(e)]);
        continue;
      }
      // Symmetric: f is g's neighbour across the same edge, and both vertices are in both facets.
      const int kg = topo.local_edge(g, e);
      ASSERT_GE(kg, 0);
      EXPECT_EQ(topo.facet_neighbors[static_cast<size_t>(g)][static_cast<size_t>(kg)], f);
      EXPECT_TRUE(facet_has(mesh.facets[static_cast<size_t>(g)], a) && facet_has(mesh.facets[static_cast<size_t>(g)], b));
    }
  }
  // Fans: consecutive facets share a spoke (an edge with the centre vertex), the
  // spoke between facet i and i + 1 is the second spoke of facet i, the fan holds
  // every incident facet once, and a closed fan closes.
  std::vector<int> incident(static_cast<size_t>(topo.vertex_count), 0);
  for (const Facet& t : mesh.facets) {
    for (int v : t) ++incident[static_cast<size_t>(v)];
  }
  for (int v = 0; v < topo.vertex_count; ++v) {
    const auto fan = topo.facets_of_vertex(v);
    const auto spokes = topo.edges_of_vertex(v);
    const auto ring = topo.neighbors_of_vertex(v);
    ASSERT_EQ(static_cast<int>(fan.size()), incident[static_cast<size_t>(v)]);
    const bool boundary = topo.is_boundary_vertex[static_cast<size_t>(v)] != 0;
    ASSERT_EQ(spokes.size(), fan.size() + (boundary ? 1u : 0u));
    ASSERT_EQ(ring.size(), spokes.size());
    std::vector<int> sorted(fan.begin(), fan.end());
    std::sort(sorted.begin(), sorted.end());
    EXPECT_EQ(std::adjacent_find(sorted.begin(), sorted.end()), sorted.end());
    for (size_t i = 0; i < spokes.size(); ++i) {
      const auto ev = topo.edge_vertices[static_cast<size_t>(spokes[i])];
      EXPECT_TRUE((ev[0] == v && ev[1] == ring[i]) || (ev[1] == v && ev[0] == ring[i]));
      // Spoke i is in fan facets i − 1 and i.
      if (i < fan.size()) {
        EXPECT_GE(topo.local_edge(fan[i], spokes[i]), 0);
      }
      if (i > 0) {
        EXPECT_GE(topo.local_edge(fan[i - 1], spokes[i]), 0);
      }
    }
    for (size_t i = 0; i + 1 < fan.size(); ++i) {
      const int shared = topo.edge_of_facet(fan[i], v, ring[i + 1]);
      EXPECT_GE(shared, 0);
      EXPECT_EQ(topo.facet_across(fan[i], shared), static_cast<int>(fan[i + 1]));
    }
    if (boundary) {
      EXPECT_TRUE(topo.is_boundary_edge[static_cast<size_t>(spokes.front())]);
      EXPECT_TRUE(topo.is_boundary_edge[static_cast<size_t>(spokes.back())]);
    } else if (!fan.empty()) {
      // Closed: the last facet's second spoke leads back to the first facet.
      EXPECT_EQ(topo.facet_across(fan.back(), spokes.front()), static_cast<int>(fan.front()));
      for (int s : spokes) EXPECT_FALSE(topo.is_boundary_edge[static_cast<size_t>(s)]);
    }
    // Rotational order is counter-clockwise around the outward normal: facet i is (v, ring[i], ring[i+1]).
    for (size_t i = 0; i < fan.size(); ++i) {
      const Facet& t = mesh.facets[static_cast<size_t>(fan[i])];
      const int k = topo.local_vertex(fan[i], v);
      EXPECT_EQ(t[static_cast<size_t>((k + 1) % 3)], ring[i]);
      EXPECT_EQ(t[static_cast<size_t>((k + 2) % 3)], ring[(i + 1) % ring.size()]);
    }
  }
}

TEST(Topology, ClosedIcosphere) {
  const TriangleMesh mesh = fixtures::icosphere(3);
  const Topology topo = build_topology(mesh);
  EXPECT_EQ(topo.vertex_count, 642);
  EXPECT_EQ(topo.facet_count(), 1280);
  EXPECT_EQ(topo.edge_count(), 1920);
  EXPECT_EQ(2 * topo.edge_count(), 3 * topo.facet_count());  // closed: every edge in two facets
  EXPECT_EQ(topo.vertex_count - topo.edge_count() + topo.facet_count(), 2);
  EXPECT_EQ(std::count(topo.is_boundary_vertex.begin(), topo.is_boundary_vertex.end(), 1), 0);
  // Valences of a subdivided icosahedron: 12 of five, the rest six.
  int fives = 0;
  for (int v = 0; v < topo.vertex_count; ++v) {
    const auto n = topo.facets_of_vertex(v).size();
    EXPECT_TRUE(n == 5 || n == 6);
    fives += n == 5 ? 1 : 0;
  }
  EXPECT_EQ(fives, 12);
  expect_invariants(mesh, topo);
}

TEST(Topology, OpenTubeBoundaryOnTheEnds) {
  const int rings = 7;
  const int segments = 16;
  const TriangleMesh mesh = fixtures::open_tube(rings, segments, 0.003, 0.02);
  const Topology topo = build_topology(mesh);
  EXPECT_EQ(topo.facet_count(), 2 * segments * (rings - 1));
  EXPECT_EQ(topo.edge_count(), segments * (3 * rings - 2));
  EXPECT_EQ(topo.vertex_count - topo.edge_count() + topo.facet_count(), 0);  // an annulus
  const int boundary_edges = static_cast<int>(std::count(topo.is_boundary_edge.begin(), topo.is_boundary_edge.end(), 1));
  EXPECT_EQ(boundary_edges, 2 * segments);
  EXPECT_EQ(2 * topo.edge_count() - boundary_edges, 3 * topo.facet_count());
  for (int v = 0; v < topo.vertex_count; ++v) {
    const int ring = v / segments;
    EXPECT_EQ(topo.is_boundary_vertex[static_cast<size_t>(v)] != 0, ring == 0 || ring == rings - 1) << "vertex " << v;
  }
  expect_invariants(mesh, topo);
}

TEST(Topology, RandomlyRelabelledMeshesKeepInvariants) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 10; ++trial) {
    TriangleMesh mesh = trial % 2 ? fixtures::icosphere(2) : fixtures::open_tube(5, 11, 1.0, 3.0);
    std::vector<int> perm(mesh.vertices.size());
    for (size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<int>(i);
    std::shuffle(perm.begin(), perm.end(), rng);
    TriangleMesh shuffled;
    shuffled.vertices.resize(mesh.vertices.size());
    for (size_t i = 0; i < perm.size(); ++i) shuffled.vertices[static_cast<size_t>(perm[i])] = mesh.vertices[i];
    for (Facet f : mesh.facets) {
      const int r = static_cast<int>(rng() % 3);  // rotate the corners: same orientation
      std::rotate(f.begin(), f.begin() + r, f.end());
      shuffled.facets.push_back({perm[static_cast<size_t>(f[0])], perm[static_cast<size_t>(f[1])], perm[static_cast<size_t>(f[2])]});
    }
    std::shuffle(shuffled.facets.begin(), shuffled.facets.end(), rng);
    const Topology topo = build_topology(shuffled);
    const MeshCheck check = check_mesh(shuffled);
    EXPECT_EQ(topo.edge_count(), check.edge_count);
    expect_invariants(shuffled, topo);
  }
}

TEST(Topology, EdgeBetweenNonAdjacentIsMinusOne) {
  const TriangleMesh mesh = fixtures::icosphere(1);
  const Topology topo = build_topology(mesh);
  int adjacent = 0;
  for (int a = 0; a < topo.vertex_count; ++a) {
    for (int b = 0; b < topo.vertex_count; ++b) {
      const int e = topo.edge_between(a, b);
      if (e >= 0) ++adjacent;
    }
  }
  EXPECT_EQ(adjacent, 2 * topo.edge_count());
  EXPECT_EQ(topo.edge_between(0, 0), -1);
  EXPECT_EQ(topo.edge_between(-1, 3), -1);
  // A vertex pair of which only one is in facet 0.
  const Facet& f0 = mesh.facets[0];
  int outside = 0;
  while (facet_has(f0, outside)) ++outside;
  EXPECT_EQ(topo.edge_of_facet(0, f0[0], outside), -1);
  EXPECT_EQ(topo.edge_of_facet(0, f0[0], f0[1]), topo.facet_edges[0][0]);
}

TEST(Topology, RefusesNonManifoldInconsistentPinchAndDegenerate) {
  TriangleMesh fin = fixtures::unit_cube();
  fin.vertices.emplace_back(0.5, -1.0, -1.0);
  fin.facets.push_back({0, 1, 8});
  EXPECT_THROW(build_topology(fin, "fin.stl"), InputError);
  try {
    build_topology(fin, "fin.stl");
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("fin.stl"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("non-manifold"), std::string::npos);
  }

  TriangleMesh flipped = fixtures::unit_cube();
  std::swap(flipped.facets[2][0], flipped.facets[2][1]);
  EXPECT_THROW(build_topology(flipped), InputError);

  // Two cubes sharing one corner: every edge is manifold but the corner is a pinch.
  TriangleMesh a = fixtures::unit_cube();
  TriangleMesh pinch = fixtures::merged(a, a);
  for (size_t v = 8; v < 16; ++v) pinch.vertices[v] = Vec3(1.0, 1.0, 1.0) + (Vec3(1.0, 1.0, 1.0) - pinch.vertices[v - 8]);
  for (size_t f = 12; f < 24; ++f) {
    for (int& v : pinch.facets[f]) {
      if (v == 8) v = 7;  // the mirrored corner 0 lands on corner 7
    }
    std::swap(pinch.facets[f][0], pinch.facets[f][1]);  // the point mirror flips orientation
  }
  EXPECT_EQ(check_mesh(pinch).non_manifold_edge_count, 0);
  EXPECT_EQ(check_mesh(pinch).inconsistent_edge_count, 0);
  EXPECT_THROW(build_topology(pinch), InputError);

  TriangleMesh degenerate = fixtures::unit_cube();
  degenerate.facets[0] = {0, 0, 1};
  EXPECT_THROW(build_topology(degenerate), InputError);
}

}  // namespace
}  // namespace endo::anatomy
