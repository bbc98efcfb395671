// The contact stiffness block the step loads into the rod's implicit system
// (contact::contact_stiffness: k_eff n nᵀ plus contact_curvature_stiffness,
// step.h "Contact springs" and "Contact stiffness on edges and vertices")
// against a central finite difference of the contact force as a function of
// the node (HIP) position, K = −∂f/∂x, for vertex and edge constraint elements.
//
// Geometry with a known answer: the lumen is a cube [−L, L]³ (a convex box:
// seen from the wall side its 12 edges and 8 corners are convex), the wall a
// hand-made condensed wall of uniform point compliance a (every a_ij = a, so
// c(w) = a (Σw)² = a and k_w = 1/a on the whole surface: the envelope
// (tangential) terms of contact_response vanish) and uniform thickness t. A HIP
// behind a corner, in the corner's normal cone, keeps its SSP s on the corner;
// one behind an edge, in the edge's normal wedge, keeps it on the edge line.
// With p = |x − s|, n = (x − s)/p and F(p) the series coupling-spring/wall
// force (bisection of wall_response.h):
//   f = −F(p) n,   −∂f/∂x = F'(p) n nᵀ + (F/p) (I − n nᵀ)          (corner)
//                  −∂f/∂x = F'(p) n nᵀ + (F/p) (I − n nᵀ − e eᵀ)   (edge along e)
// with F'(p) = k_c k_t/(k_c + k_t), k_t = f_w'(δ*) (implicit function theorem
// on k_c (p − δ) = f_w(δ)). For the linear wall F = k_eff p: K = k_eff I at a
// corner and k_eff (I − e eᵀ) on an edge; the Fung law (β > 0) makes
// F' ≠ F/p, so the normal (tangent) and tangential (secant) parts differ.
//
// Tolerance (relative to the block's largest entry k): central difference
// with step h = 0.1 µm over penetrations p ≥ 0.2 mm,
//   truncation   h² |f'''| / 6: along n, F''' ~ F'/τ² with τ = t/β ≈ 0.17 mm,
//                (h/τ)²/6 ≤ 6e-8; across n, (h/p)²/2 ≤ 1.3e-7;
//   bisection    to 1e-13 of p: |ΔF| ≤ k · 1e-13 p / 2, over 2h: ≤ 1e-8;
//   rounding     ε |f| / h with |f| ≤ k p: 2.2e-16 · 2e-3 / 1e-7 ≤ 5e-12;
// about 2e-7 in all; asserted with a margin of 50: 1e-5 k. A wrong sign of
// the tangential term is off by 2 F/p, a wrong projector (the corner's on an
// edge, or none) by F/p along e or across n: at least 0.2 k in these set-ups,
// and the test checks that those variants would fail (measured: ≥ 0.8 k and
// ≥ 0.4 k, against a largest difference of 2.5e-8 k).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "engine/anatomy/topology.h"
#include "engine/contact/broad_phase.h"
#include "engine/contact/proxy.h"
#include "engine/contact/wall_response.h"
#include "tests/contact/contact_fixtures.h"

namespace endo::contact {
namespace {

constexpr double kL = 5e-3;          // m, half side of the cube lumen
constexpr double kCompliance = 1.0 / 300.0;  // m/N: k_w = 300 N/m everywhere
constexpr double kThickness = 1e-3;  // m
constexpr double kCoupling = 1000.0;  // N/m, k_c
constexpr double kH = 1e-7;          // m, finite-difference step
constexpr double kRelTol = 1e-5;     // see the header
const BisectionParams kPrecise{1e-13, 64};

struct Box {
  anatomy::TriangleMesh lumen;
  anatomy::Topology topology;
  SpaceBoxes boxes;
  CondensedWall wall;
};

const Box& box() {
  static const Box b = [] {
    Box x;
    x.lumen = testing::box(Vec3::Constant(-kL), Vec3::Constant(kL));
    x.topology = anatomy::build_topology(x.lumen, "cube");
    x.boxes = build_space_boxes(x.lumen.vertices, x.lumen.facets, std::vector<int>(x.lumen.facets.size(), 0));
    const size_t nv = x.lumen.vertices.size(), ne = x.topology.edge_vertices.size();
    CondensedWall& w = x.wall;
    w.lumen_vertex_count = static_cast<int>(nv);
    w.vertex_position = x.lumen.vertices;
    w.vertex_compliance.assign(nv, kCompliance * Mat3::Identity());
    w.edge_compliance.assign(ne, kCompliance * Mat3::Identity());
    w.thickness.assign(nv, kThickness);
    for (const Vec3& v : x.lumen.vertices) w.vertex_normal.push_back(v.normalized());  // the corner's pseudonormal
    w.vertex_normal_compliance.assign(nv, kCompliance);
    w.edge_normal_compliance.assign(ne, kCompliance);
    return x;
  }();
  return b;
}

// The proxy of a HIP at x, placed from scratch (nearest surface point).
Proxy proxy_at(const Vec3& x) {
  const Box& b = box();
  Proxy p;
  EXPECT_TRUE(place_proxy(b.topology, b.lumen.vertices, b.boxes, p, x));
  return p;
}

Vec3 force_at(const Proxy& p, const WallLaw& law, WallContact& wc) {
  const Box& b = box();
  return contact_response(b.wall, b.topology, p, kCoupling, law, kPrecise, wc, &b.lumen.vertices);
}

struct Sample {
  Vec3 x;
  ElementKind kind;
  Vec3 edge_axis;  // unit direction of the box edge (Edge samples)
};

// A HIP behind a random corner (in its normal cone, ≥ 11° from the cone's
// faces) or a random edge (in its normal wedge, ≥ 8.6° from its faces, away
// from the edge's ends), at a penetration in [0.2, 2] mm.
Sample random_sample(std::mt19937_64& rng, ElementKind kind) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::uniform_int_distribution<int> coin(0, 1), axis3(0, 2);
  const double p = 0.2e-3 + 1.8e-3 * u(rng);
  Vec3 sign;
  for (int i = 0; i < 3; ++i) sign[i] = coin(rng) ? 1.0 : -1.0;
  if (kind == ElementKind::Vertex) {
    const Vec3 corner = kL * sign;
    const Vec3 n = Vec3(0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng), 0.2 + 0.8 * u(rng)).normalized().cwiseProduct(sign);
    return {corner + p * n, kind, Vec3::Zero()};
  }
  const int a = axis3(rng);
  Vec3 e = Vec3::Zero();
  e[a] = 1.0;
  Vec3 on_edge = kL * sign;
  on_edge[a] = kL * (-0.6 + 1.2 * u(rng));
  const int b = (a + 1) % 3, c = (a + 2) % 3;
  const double theta = 0.15 + (0.5 * std::numbers::pi - 0.3) * u(rng);
  Vec3 n = Vec3::Zero();
  n[b] = std::cos(theta) * sign[b];
  n[c] = std::sin(theta) * sign[c];
  return {on_edge + p * n, kind, e};
}

double max_abs(const Mat3& m) { return m.cwiseAbs().maxCoeff(); }

void check_stiffness(ElementKind kind, const WallLaw& law, std::uint64_t seed) {
  const Box& b = box();
  std::mt19937_64 rng(seed);
  double worst = 0.0;            // max |K − K_fd| / k over the samples
  double worst_tangential = 0.0;  // the tangential part alone against contact_curvature_stiffness
  double min_wrong_sign = INFINITY, min_wrong_projector = INFINITY;
  double secant_over_tangent_min = INFINITY, secant_over_tangent_max = 0.0;
  const int samples = 300;
  for (int i = 0; i < samples; ++i) {
    const Sample smp = random_sample(rng, kind);
    const Proxy p = proxy_at(smp.x);
    ASSERT_EQ(p.kind, kind) << "sample " << i;
    ASSERT_GT(p.penetration, 0.0);
    WallContact wc;
    const Vec3 f = force_at(p, law, wc);
    ASSERT_TRUE(wc.converged);
    const Mat3 K = contact_stiffness(b.wall, b.topology, p, wc, f, kCoupling, law, b.lumen.vertices);
    const Mat3 Kt = contact_curvature_stiffness(b.topology, b.lumen.vertices, p, f);

    // The known tangential term: (F/p)(I − n nᵀ), on an edge − (F/p) e eᵀ too.
    const Vec3& n = p.normal;
    const double F = -f.dot(n), secant = F / p.penetration;
    Mat3 P = Mat3::Identity() - n * n.transpose();
    if (kind == ElementKind::Edge) P -= smp.edge_axis * smp.edge_axis.transpose();
    EXPECT_LE(max_abs(Kt - secant * P), 1e-12 * secant) << "sample " << i;

    // Central difference of f, column by column: K e_j = −∂f/∂x_j.
    Mat3 Kfd;
    for (int j = 0; j < 3; ++j) {
      Vec3 dx = Vec3::Zero();
      dx[j] = kH;
      const Proxy pp = proxy_at(smp.x + dx), pm = proxy_at(smp.x - dx);
      ASSERT_EQ(pp.kind, kind);
      ASSERT_EQ(pm.kind, kind);
      ASSERT_EQ(pp.element, p.element);  // same corner / edge: f is smooth across the difference
      ASSERT_EQ(pm.element, p.element);
      WallContact wp, wm;
      Kfd.col(j) = -(force_at(pp, law, wp) - force_at(pm, law, wm)) / (2.0 * kH);
    }
    const double k = max_abs(K);
    worst = std::max(worst, max_abs(K - Kfd) / k);
    // The tangential part of the difference, P_n K_fd P_n with P_n = I − n nᵀ,
    // is the curvature term alone (the normal part k_eff n nᵀ drops out).
    const Mat3 Pn = Mat3::Identity() - n * n.transpose();
    worst_tangential = std::max(worst_tangential, max_abs(Pn * Kfd * Pn - Kt) / k);
    // What a wrong sign or a wrong projector would give.
    const Mat3 Kn = K - Kt;  // k_eff n nᵀ
    min_wrong_sign = std::min(min_wrong_sign, max_abs(Kn - Kt - Kfd) / k);
    // (the corner's projector on an edge; on a corner an edge's, for some unit t ⟂ n)
    const Vec3 t = n.unitOrthogonal();
    const Mat3 wrong_projector =
        kind == ElementKind::Edge ? Mat3(secant * Pn) : Mat3(secant * (Pn - t * t.transpose()));
    min_wrong_projector = std::min(min_wrong_projector, max_abs(Kn + wrong_projector - Kfd) / k);
    min_wrong_projector = std::min(min_wrong_projector, max_abs(Kn - Kfd) / k);  // no tangential term
    const double tangent = n.dot(Kn * n);
    secant_over_tangent_min = std::min(secant_over_tangent_min, secant / tangent);
    secant_over_tangent_max = std::max(secant_over_tangent_max, secant / tangent);
  }
  EXPECT_LE(worst, kRelTol);
  EXPECT_LE(worst_tangential, kRelTol);
  // The variants the test must reject are far outside the tolerance.
  EXPECT_GT(min_wrong_sign, 1e3 * kRelTol);
  EXPECT_GT(min_wrong_projector, 1e3 * kRelTol);
  // Linear wall: F = k_eff p, the secant is the tangent; Fung: the secant is
  // below the tangent (f_w convex; 0.71–0.80 of it here), so the test tells
  // the two apart (a secant–tangent mix-up is off by > 0.1 k ≫ the tolerance).
  if (law.beta == 0.0) {
    EXPECT_NEAR(secant_over_tangent_min, 1.0, 1e-9);
    EXPECT_NEAR(secant_over_tangent_max, 1.0, 1e-9);
  } else {
    EXPECT_LT(secant_over_tangent_max, 0.9);
  }
  std::printf("%s, beta %g: %d samples, max |K − K_fd| / k = %.2e (tangential part %.2e); wrong sign ≥ %.2f k, "
              "wrong projector ≥ %.2f k; F/p over F' in [%.3f, %.3f]\n",
              kind == ElementKind::Edge ? "edge" : "vertex", law.beta, samples, worst, worst_tangential, min_wrong_sign,
              min_wrong_projector, secant_over_tangent_min, secant_over_tangent_max);
}

TEST(ContactStiffness, VertexLinearWallMatchesFiniteDifference) { check_stiffness(ElementKind::Vertex, WallLaw{0.0}, 11); }
TEST(ContactStiffness, EdgeLinearWallMatchesFiniteDifference) { check_stiffness(ElementKind::Edge, WallLaw{0.0}, 12); }
TEST(ContactStiffness, VertexFungWallMatchesFiniteDifference) { check_stiffness(ElementKind::Vertex, WallLaw{6.0}, 13); }
TEST(ContactStiffness, EdgeFungWallMatchesFiniteDifference) { check_stiffness(ElementKind::Edge, WallLaw{6.0}, 14); }

// A facet element has no tangential term (its SSP follows the HIP), and a
// free proxy or one without penetration none at all.
TEST(ContactStiffness, FacetAndFreeHaveNoCurvatureTerm) {
  const Box& b = box();
  const Proxy p = proxy_at(Vec3(kL + 1e-3, 1e-3, -2e-3));
  ASSERT_EQ(p.kind, ElementKind::Facet);
  WallContact wc;
  const Vec3 f = force_at(p, WallLaw{}, wc);
  ASSERT_GT(f.norm(), 0.0);
  EXPECT_EQ(max_abs(contact_curvature_stiffness(b.topology, b.lumen.vertices, p, f)), 0.0);
  const Proxy q = proxy_at(Vec3(1e-3, 0.0, 0.0));
  ASSERT_EQ(q.kind, ElementKind::Free);
  EXPECT_EQ(max_abs(contact_curvature_stiffness(b.topology, b.lumen.vertices, q, f)), 0.0);
}

}  // namespace
}  // namespace endo::contact
