// Broad phase: the per-branch OBB space boxes (seed 1 II.B) against brute force.
#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "engine/contact/broad_phase.h"
#include "engine/contact/fcl_lumen.h"
#include "engine/error.h"
#include "tests/contact/contact_fixtures.h"

namespace endo::contact {
namespace {

// Branch label: octant of the facet centroid (8 groups).
std::vector<int> octant_labels(const anatomy::TriangleMesh& m) {
  std::vector<int> labels;
  for (const anatomy::Facet& f : m.facets) {
    const Vec3 c = (m.vertices[f[0]] + m.vertices[f[1]] + m.vertices[f[2]]) / 3.0;
    labels.push_back((c.x() > 0) + 2 * (c.y() > 0) + 4 * (c.z() > 0));
  }
  return labels;
}

TEST(BroadPhase, StructureHoldsEveryFacetOnceInSmallLeaves) {
  const anatomy::TriangleMesh m = anatomy::fixtures::icosphere(3, 0.01);
  for (int leaf : {1, 4, 8, 32}) {
    const SpaceBoxes b = build_space_boxes(m.vertices, m.facets, octant_labels(m), leaf);
    EXPECT_EQ(b.branch_roots.size(), 8u);
    std::vector<int> seen(m.facets.size(), 0);
    for (const SpaceBoxNode& n : b.nodes) {
      if (n.child[0] >= 0) continue;
      EXPECT_LE(n.count, leaf);
      for (int i = n.first; i < n.first + n.count; ++i) {
        const int f = b.facet_order[i];
        ++seen[f];
        for (int v : m.facets[f]) EXPECT_EQ(obb_squared_distance(n.box, m.vertices[v]), 0.0);
      }
    }
    for (int s : seen) EXPECT_EQ(s, 1);
  }
}

// A capped 3 mm tube, 30 mm long, in two branches (z above / below its middle),
// with its box tree (leaf size 6): the nearest-facet tests' lumen.
struct TubeBoxes {
  anatomy::TriangleMesh m = testing::capped_tube(12, 20, 3e-3, 3e-2);
  anatomy::Topology topo = anatomy::build_topology(m);
  SpaceBoxes b = [this] {
    std::vector<int> labels;
    for (const anatomy::Facet& f : m.facets) labels.push_back(m.vertices[f[0]].z() > 1.5e-2 ? 1 : 0);
    return build_space_boxes(m.vertices, m.facets, labels, 6);
  }();
};

TEST(BroadPhase, NearestFacetIsExact) {
  const TubeBoxes t;
  const anatomy::TriangleMesh& m = t.m;
  const anatomy::Topology& topo = t.topo;
  const SpaceBoxes& b = t.b;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 3000; ++i) {
    const Vec3 p(6e-3 * u(rng), 6e-3 * u(rng), 1.5e-2 + 2e-2 * u(rng));
    const NearestFacet nf = nearest_facet(b, topo, m.vertices, p);
    ASSERT_TRUE(nf.ok);
    const double brute = testing::brute_distance(m, p);
    ASSERT_NEAR(nf.distance, brute, 1e-15) << i;
    ASSERT_NEAR((nf.point - p).norm(), nf.distance, 1e-15);
    const auto c = closest_point_on_triangle(p, m.vertices[m.facets[nf.facet][0]], m.vertices[m.facets[nf.facet][1]],
                                             m.vertices[m.facets[nf.facet][2]]);
    ASSERT_NEAR((c.point - p).norm(), brute, 1e-15);
  }
}

// A hint (the free proxy's last nearest facet, proxy.h) only starts the
// search bound: the distance is bit for bit the one without it, whichever
// facet is hinted (near, far, or invalid), and the facet named is at that
// distance.
TEST(BroadPhase, NearestFacetHintChangesNoDistance) {
  const TubeBoxes t;
  const anatomy::TriangleMesh& m = t.m;
  const anatomy::Topology& topo = t.topo;
  const SpaceBoxes& b = t.b;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> facet(-2, static_cast<int>(m.facets.size()) + 1);
  for (int i = 0; i < 3000; ++i) {
    const Vec3 p(6e-3 * u(rng), 6e-3 * u(rng), 1.5e-2 + 2e-2 * u(rng));
    const NearestFacet plain = nearest_facet(b, topo, m.vertices, p);
    ASSERT_TRUE(plain.ok);
    const Vec3 q = p + Vec3(1e-4 * u(rng), 1e-4 * u(rng), 1e-4 * u(rng));
    // The nearest facet of a nearby point (the proxy's case) and a random one.
    for (const int hint : {nearest_facet(b, topo, m.vertices, q).facet, facet(rng)}) {
      const NearestFacet h = nearest_facet(b, topo, m.vertices, p, hint);
      ASSERT_TRUE(h.ok);
      ASSERT_EQ(h.distance, plain.distance) << i << " hint " << hint;
      const auto c = closest_point_on_triangle(p, m.vertices[m.facets[h.facet][0]], m.vertices[m.facets[h.facet][1]],
                                               m.vertices[m.facets[h.facet][2]]);
      ASSERT_EQ(std::sqrt((c.point - p).squaredNorm()), plain.distance) << i;
    }
  }
}

TEST(BroadPhase, FirstEnteringCrossingMatchesBruteForce) {
  const anatomy::TriangleMesh m = anatomy::fixtures::icosphere(2, 1.0);
  const anatomy::Topology topo = anatomy::build_topology(m);
  const SpaceBoxes b = build_space_boxes(m.vertices, m.facets, octant_labels(m), 4);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int hits = 0;
  for (int i = 0; i < 5000; ++i) {
    const Vec3 s0(0.9 * u(rng), 0.9 * u(rng), 0.9 * u(rng));
    const Vec3 s1 = 1.6 * Vec3(u(rng), u(rng), u(rng));
    double best = INFINITY;
    for (const anatomy::Facet& f : m.facets) {
      const Vec3 &a = m.vertices[f[0]], &bb = m.vertices[f[1]], &c = m.vertices[f[2]];
      if ((bb - a).cross(c - a).dot(s1 - s0) <= 0) continue;
      double t;
      if (segment_triangle(s0, s1, a, bb, c, 0.0, &t, nullptr)) best = std::min(best, t);
    }
    const SegmentHit h = first_entering_crossing(b, topo, m.vertices, s0, s1);
    ASSERT_TRUE(h.ok);
    if (std::isinf(best)) {
      ASSERT_EQ(h.facet, -1) << i;
    } else {
      ++hits;
      ASSERT_GE(h.facet, 0) << i;
      ASSERT_NEAR(h.t, best, 1e-8);  // near an edge the neighbour may report it (1e-9 margin)
      ASSERT_NEAR((h.point - (s0 + best * (s1 - s0))).norm(), 0.0, 1e-9);
    }
  }
  EXPECT_GT(hits, 1000);
}

TEST(BroadPhase, FacetsInBoxCoverBruteForce) {
  const anatomy::TriangleMesh m = anatomy::fixtures::icosphere(3, 1.0);
  const SpaceBoxes b = build_space_boxes(m.vertices, m.facets, octant_labels(m), 8);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<int> out;
  for (int i = 0; i < 300; ++i) {
    Obb q;
    q.center = Vec3(u(rng), u(rng), u(rng));
    q.axes = Eigen::AngleAxisd(3 * u(rng), Vec3(u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
    q.half_extents = 0.2 * Vec3(u(rng) + 1.1, u(rng) + 1.1, u(rng) + 1.1);
    facets_in_box(b, q, out);
    EXPECT_TRUE(std::is_sorted(out.begin(), out.end()));
    // Every facet with a vertex inside the query box is reported.
    for (size_t f = 0; f < m.facets.size(); ++f) {
      bool inside = false;
      for (int v : m.facets[f]) inside |= obb_squared_distance(q, m.vertices[v]) == 0.0;
      if (inside) {
        ASSERT_TRUE(std::binary_search(out.begin(), out.end(), static_cast<int>(f))) << i << " " << f;
      }
    }
  }
}

TEST(BroadPhase, FclOBBRSSDistanceAgreesWithBruteForceAndBoxes) {
  // FCL's BVHModel<OBBRSS> (REFERENCES.md) and our space boxes give the same
  // nearest distance as brute force on random points off the surface.
  const anatomy::TriangleMesh m = testing::capped_tube(10, 18, 3e-3, 2e-2);
  const anatomy::Topology topo = anatomy::build_topology(m);
  const SpaceBoxes b = build_space_boxes(m.vertices, m.facets, std::vector<int>(m.facets.size(), 0), 8);
  const FclLumen fcl_lumen(m.vertices, m.facets);
  std::mt19937_64 rng(6);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double worst = 0.0;
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 p(5e-3 * u(rng), 5e-3 * u(rng), 1e-2 + 1.3e-2 * u(rng));
    const double brute = testing::brute_distance(m, p);
    if (brute < 1e-6) continue;
    const FclLumen::Nearest f = fcl_lumen.nearest(p);
    ASSERT_TRUE(f.ok) << i;
    const NearestFacet nf = nearest_facet(b, topo, m.vertices, p);
    worst = std::max(worst, std::abs(f.distance - brute));
    ASSERT_NEAR(f.distance, brute, 1e-9) << i;  // metres, scale 2 cm
    ASSERT_NEAR(nf.distance, brute, 1e-15);
    // FCL's facet is a nearest facet.
    const auto c = closest_point_on_triangle(p, m.vertices[m.facets[f.facet][0]], m.vertices[m.facets[f.facet][1]],
                                             m.vertices[m.facets[f.facet][2]]);
    ASSERT_NEAR((c.point - p).norm(), brute, 1e-9);
    ++checked;
  }
  EXPECT_GT(checked, 1900);
  std::printf("FCL OBBRSS nearest distance: max |error| %.3g m over %d points\n", worst, checked);
}

TEST(BroadPhase, RejectsBadInput) {
  const anatomy::TriangleMesh m = anatomy::fixtures::icosphere(1, 1.0);
  EXPECT_THROW(build_space_boxes(m.vertices, m.facets, std::vector<int>(3, 0)), endo::InputError);
  EXPECT_THROW(build_space_boxes(m.vertices, m.facets, std::vector<int>(m.facets.size(), -1)), endo::InputError);
  EXPECT_THROW(build_space_boxes(m.vertices, m.facets, std::vector<int>(m.facets.size(), 0), 0), endo::InputError);
  EXPECT_THROW(build_space_boxes(m.vertices, {}, {}), endo::InputError);
}

}  // namespace
}  // namespace endo::contact
