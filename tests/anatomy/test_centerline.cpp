// Centerline extraction (seed 0 II.B) against analytic tubes — VERIFICATION.md C:
// position ≤ 0.5 h from the true curve, radius within 5 %, curvature (and the
// helix's torsion) within 5 % away from the ends.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <new>
#include <cmath>
#include <functional>
#include <numbers>
#include <random>

#include <Eigen/Dense>

#include "engine/anatomy/centerline.h"
#include "engine/anatomy/centerline_lookup.h"
#include "engine/error.h"

// The lookup's nearest() runs in the 1 ms step and must not allocate.
#include "tests/allocation_counter.h"

using endo::test_support::heap_allocations;

namespace endo::anatomy {
namespace {

using V = Eigen::Vector3d;
constexpr double kPi = std::numbers::pi;

// Voxel centre inside ⇔ inside(centre); grid covers [lo, hi].
Mask make_mask(const V& lo, const V& hi, const V& spacing, const std::function<bool(const V&)>& inside) {
  Mask m;
  m.geometry.spacing = spacing;
  m.geometry.origin = lo;
  for (int a = 0; a < 3; ++a) m.geometry.size[a] = static_cast<int>(std::ceil((hi[a] - lo[a]) / spacing[a])) + 1;
  m.voxels.assign(m.geometry.voxel_count(), 0);
  for (int k = 0; k < m.geometry.size[2]; ++k)
    for (int j = 0; j < m.geometry.size[1]; ++j)
      for (int i = 0; i < m.geometry.size[0]; ++i)
        m.at(i, j, k) = inside(m.geometry.index_to_physical(V(i, j, k))) ? 1 : 0;
  return m;
}

double segment_distance(const V& x, const V& a, const V& b) {
  const V ab = b - a;
  const double t = std::clamp((x - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (x - a - t * ab).norm();
}

// Distance from x to a densely sampled analytic curve c(t), t ∈ [t0, t1]
// (polyline of 20,000 pieces: chord error far below 1e-3 h here).
double curve_distance(const V& x, const std::function<V(double)>& c, double t0, double t1) {
  const int n = 20000;
  double best = 1e300;
  V prev = c(t0);
  for (int i = 1; i <= n; ++i) {
    const V cur = c(t0 + (t1 - t0) * i / n);
    best = std::min(best, segment_distance(x, prev, cur));
    prev = cur;
  }
  return best;
}

struct Errors {
  double position = 0.0, radius = 0.0, curvature = 0.0, torsion = 0.0;
  int checked = 0;
};

// Max errors over the points of branch b farther than `margin` (arclength) from both ends.
Errors branch_errors(const CenterlineBranch& br, double margin, const std::function<double(const V&)>& curve_dist,
                     double radius, double curvature, double torsion) {
  Errors e;
  const double L = br.points.back().arclength;
  for (const CenterlinePoint& p : br.points) {
    if (p.arclength < margin || p.arclength > L - margin) continue;
    e.position = std::max(e.position, curve_dist(p.position));
    e.radius = std::max(e.radius, std::abs(p.radius - radius) / radius);
    if (curvature > 0.0) e.curvature = std::max(e.curvature, std::abs(p.curvature - curvature) / curvature);
    if (torsion > 0.0) e.torsion = std::max(e.torsion, std::abs(p.torsion - torsion) / torsion);
    ++e.checked;
  }
  return e;
}

void expect_consistent_arclength(const CenterlineBranch& br) {
  ASSERT_FALSE(br.points.empty());
  EXPECT_EQ(br.points.front().arclength, 0.0);
  for (std::size_t i = 1; i < br.points.size(); ++i)
    EXPECT_NEAR(br.points[i].arclength - br.points[i - 1].arclength,
                (br.points[i].position - br.points[i - 1].position).norm(), 1e-12);
}

// ---------------------------------------------------------------- torus arc
// A 270° arc of a torus tube (major radius R, tube radius r) with hemispherical
// caps: κ = 1/R and τ = 0 along the whole centerline.
struct TorusArc {
  double R = 20e-3, r = 4e-3, arc = 1.5 * kPi, h = 0.5e-3;
  V centre(double t) const { return V(R * std::cos(t), R * std::sin(t), 0.0); }
  double dist_to_arc(const V& p) const {
    double th = std::atan2(p.y(), p.x());
    if (th < 0.0) th += 2.0 * kPi;
    if (th > arc) th = (th - arc < 2.0 * kPi - th) ? arc : 0.0;
    return (p - centre(th)).norm();
  }
  double dist_to_circle(const V& p) const { return std::hypot(std::hypot(p.x(), p.y()) - R, p.z()); }
  Mask mask() const {
    const double m = r + 2e-3;
    return make_mask(V(-R - m, -R - m, -m), V(R + m, R + m, m), V::Constant(h),
                     [&](const V& p) { return dist_to_arc(p) < r; });
  }
};

TEST(Centerline, TorusArcFromMask) {
  const TorusArc T;
  const CenterlineGraph g = extract_centerline(T.mask(), T.centre(0.0));
  ASSERT_EQ(g.branches.size(), 1u);
  const CenterlineBranch& b = g.branches[0];
  EXPECT_EQ(b.parent, -1);
  expect_consistent_arclength(b);
  // Starts at the entry, ends near the far cap (within about one radius: the
  // medial axis of a capped end stops where the inscribed ball meets the cap).
  EXPECT_LT((b.points.front().position - T.centre(0.0)).norm(), 0.5 * T.h);
  EXPECT_LT((b.points.back().position - T.centre(T.arc)).norm(), 1.5 * T.r);
  // Fixed step: half the voxel spacing by default (the last step rounds the length).
  const double step = b.points[1].arclength;
  EXPECT_NEAR(step, 0.5 * T.h, 0.05 * T.h);
  const Errors e = branch_errors(b, 2.5 * T.r, [&](const V& p) { return T.dist_to_circle(p); }, T.r, 1.0 / T.R, 0.0);
  EXPECT_GT(e.checked, 100);
  EXPECT_LE(e.position, 0.5 * T.h);
  EXPECT_LE(e.radius, 0.05);
  EXPECT_LE(e.curvature, 0.05);
  for (const auto& p : b.points)
    if (p.arclength > 2.5 * T.r && p.arclength < b.points.back().arclength - 2.5 * T.r) {
      EXPECT_LT(std::abs(p.torsion), 0.05 / T.R);  // planar: τ = 0 (relative to κ)
    }
}

// ---------------------------------------------------------------- helix
// Helix c(t) = (a cos t, a sin t, b t): κ = a/(a²+b²) = 0.08/mm, τ = b/(a²+b²) = 0.04/mm
// for a = 10 mm, b = 5 mm (VERIFICATION.md C).
TEST(Centerline, HelixCurvatureAndTorsion) {
  const double a = 10e-3, bb = 5e-3, r = 2.5e-3, h = 0.5e-3, turns = 1.25;
  const double t1 = 2.0 * kPi * turns;
  auto c = [&](double t) { return V(a * std::cos(t), a * std::sin(t), bb * t); };
  // Inside: distance to the helix below r (the nearest curve parameter is
  // found from the angle, then refined by Newton on |p − c(t)|²).
  auto dist = [&](const V& p) {
    double best = 1e300;
    const double th = std::atan2(p.y(), p.x());
    for (int w = -1; w <= static_cast<int>(turns) + 1; ++w) {
      double t = th + 2.0 * kPi * w;
      for (int it = 0; it < 8; ++it) {
        const V d = c(t) - p;
        const V c1(-a * std::sin(t), a * std::cos(t), bb), c2(-a * std::cos(t), -a * std::sin(t), 0.0);
        t -= d.dot(c1) / (c1.squaredNorm() + d.dot(c2));
      }
      t = std::clamp(t, 0.0, t1);
      best = std::min(best, (c(t) - p).norm());
    }
    return best;
  };
  const double m = r + 1.5e-3;
  const Mask mask = make_mask(V(-a - m, -a - m, -m), V(a + m, a + m, bb * t1 + m), V::Constant(h),
                              [&](const V& p) { return dist(p) < r; });
  ASSERT_LT(mask.voxels.size(), 400000u);
  const CenterlineGraph g = extract_centerline(mask, c(0.0));
  ASSERT_EQ(g.branches.size(), 1u);
  const double k = a / (a * a + bb * bb), tau = bb / (a * a + bb * bb);
  EXPECT_NEAR(k, 80.0, 1e-12);   // 0.08 /mm
  EXPECT_NEAR(tau, 40.0, 1e-12);  // 0.04 /mm
  const Errors e = branch_errors(g.branches[0], 3.0 * r, [&](const V& p) { return curve_distance(p, c, 0.0, t1); }, r, k, tau);
  EXPECT_GT(e.checked, 100);
  EXPECT_LE(e.position, 0.5 * h);
  EXPECT_LE(e.radius, 0.05);
  EXPECT_LE(e.curvature, 0.05);
  // Torsion (a third derivative) comes from a wider fit, σ_τ = 4 r
  // (CenterlineParams::torsion_smoothing_radii): "away from the ends" is two σ_τ.
  const Errors et = branch_errors(g.branches[0], 2.0 * 4.0 * r, [&](const V& p) { return curve_distance(p, c, 0.0, t1); },
                                  r, k, tau);
  EXPECT_GT(et.checked, 100);
  EXPECT_LE(et.torsion, 0.05);
  std::printf("helix: position %.3f h, radius %.2f %%, curvature %.2f %%, torsion %.2f %% (ends: %.2f %%)\n",
              e.position / h, 100 * e.radius, 100 * e.curvature, 100 * et.torsion, 100 * e.torsion);
}

// ---------------------------------------------------------------- cylinder
// A straight cylinder crossing the volume (open ends at the border), anisotropic
// voxels: inscribed radius r; d from the lookup = radial distance from the axis.
TEST(Centerline, StraightCylinderRadiusAndRadialDistance) {
  const double r = 3e-3;
  const V spacing(0.4e-3, 0.5e-3, 0.6e-3);
  const V axis_point(0.13e-3, -0.21e-3, 0.0);
  const double zlo = -15e-3, zhi = 15e-3;
  auto radial = [&](const V& p) { return std::hypot(p.x() - axis_point.x(), p.y() - axis_point.y()); };
  const Mask mask = make_mask(V(-r - 2e-3, -r - 2e-3, zlo), V(r + 2e-3, r + 2e-3, zhi), spacing,
                              [&](const V& p) { return radial(p) < r; });
  const V entry(axis_point.x(), axis_point.y(), zlo);
  const CenterlineGraph g = extract_centerline(mask, entry);
  ASSERT_EQ(g.branches.size(), 1u);
  const CenterlineBranch& b = g.branches[0];
  // An open end: the outlet is the border cross-section.
  const double z_end = mask.geometry.index_to_physical(V(0, 0, mask.geometry.size[2] - 1)).z();
  EXPECT_NEAR(b.points.back().position.z(), z_end, 1.0 * spacing.maxCoeff());
  EXPECT_NEAR(b.points.front().position.z(), zlo, 0.5 * spacing.maxCoeff());
  const double h = spacing.maxCoeff();
  const Errors e = branch_errors(b, 0.0, radial, r, 0.0, 0.0);
  EXPECT_LE(e.position, 0.5 * h);
  EXPECT_LE(e.radius, 0.05);
  for (const auto& p : b.points) EXPECT_LT(p.curvature, 0.05 / r);  // straight: κ ≈ 0
  // d = radial distance for points in the lumen (up to the centerline's offset from the axis).
  const CenterlineLookup lookup(g);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0), uz(zlo + 2 * r, zhi - 2 * r);
  int n = 0;
  while (n < 2000) {
    const V x(axis_point.x() + r * u(rng), axis_point.y() + r * u(rng), uz(rng));
    if (radial(x) >= r) continue;
    const auto q = lookup.nearest(x);
    EXPECT_NEAR(q.distance, radial(x), e.position + 1e-12);
    EXPECT_NEAR(q.radius, r, 0.05 * r);
    ++n;
  }
}

// ---------------------------------------------------------------- Y bifurcation
// Trunk along +z up to the junction O = 0, two arms at ±35° from the z axis:
// exactly three branches (root + two children of it).
TEST(Centerline, YBifurcationHasThreeBranches) {
  const double r0 = 3e-3, r1 = 2.5e-3, L0 = 20e-3, L1 = 20e-3, th = 35.0 * kPi / 180.0;
  const V o(0.1e-3, -0.07e-3, 0.0);
  const V start = o + V(0, 0, -L0);
  const V endA = o + L1 * V(std::sin(th), 0, std::cos(th)), endB = o + L1 * V(-std::sin(th), 0, std::cos(th));
  auto inside = [&](const V& p) {
    return segment_distance(p, start, o) < r0 || segment_distance(p, o, endA) < r1 || segment_distance(p, o, endB) < r1;
  };
  const double h = 0.5e-3, m = r0 + 1.5e-3;
  const Mask mask = make_mask(V(endB.x() - m, -m, start.z() - m), V(endA.x() + m, m, endA.z() + m), V::Constant(h), inside);
  const CenterlineGraph g = extract_centerline(mask, start);
  ASSERT_EQ(g.branches.size(), 3u);
  EXPECT_EQ(g.branches[0].parent, -1);
  const int last0 = static_cast<int>(g.branches[0].points.size()) - 1;
  int nA = 0, nB = 0;
  for (int c = 1; c <= 2; ++c) {
    const CenterlineBranch& br = g.branches[c];
    EXPECT_EQ(br.parent, 0);
    EXPECT_EQ(br.parent_point, last0);
    // Starts at the parent's junction point.
    EXPECT_LT((br.points.front().position - g.branches[0].points.back().position).norm(), 2.0 * h);
    const bool isA = br.points.back().position.x() > o.x();
    (isA ? nA : nB)++;
    const V end = isA ? endA : endB;
    EXPECT_LT((br.points.back().position - end).norm(), 1.5 * r1);
    // Away from the junction and the cap, on the arm's axis within 0.5 h; radius within 5 %.
    for (const auto& p : br.points) {
      if ((p.position - o).norm() < 3.0 * r0 || (p.position - end).norm() < 2.0 * r1) continue;
      EXPECT_LE(segment_distance(p.position, o, end), 0.5 * h);
      EXPECT_NEAR(p.radius, r1, 0.05 * r1);
    }
  }
  EXPECT_EQ(nA, 1);
  EXPECT_EQ(nB, 1);
  // The branch point lies on the trunk's axis line near O: the medial axis of
  // the union of the three tubes forks where the arms' inscribed balls separate,
  // at most the trunk radius from O.
  const V j = g.branches[0].points.back().position;
  EXPECT_LT((j - o).norm(), r0);
  // Trunk away from the junction and the entry cap: on its axis, radius r0.
  for (const auto& p : g.branches[0].points) {
    if (p.position.z() > o.z() - 2.0 * r0 || p.position.z() < start.z() + 2.0 * r0) continue;
    EXPECT_LE(segment_distance(p.position, start, o), 0.5 * h);
    EXPECT_NEAR(p.radius, r0, 0.05 * r0);
  }
}

// ---------------------------------------------------------------- from a surface
// An open 180° torus tube surface (cut ends, outward-oriented): the outlets are
// the open ends, and the centerline matches the analytic circle like the mask's.
TriangleMesh open_torus_tube(double R, double r, double arc, int n_arc, int n_ring) {
  TriangleMesh m;
  for (int i = 0; i <= n_arc; ++i) {
    const double t = arc * i / n_arc;
    const V c(R * std::cos(t), R * std::sin(t), 0.0), n(std::cos(t), std::sin(t), 0.0), bz(0, 0, 1);
    for (int j = 0; j < n_ring; ++j) {
      const double ph = 2.0 * kPi * j / n_ring;
      m.vertices.push_back(c + r * (std::cos(ph) * n + std::sin(ph) * bz));
    }
  }
  for (int i = 0; i < n_arc; ++i)
    for (int j = 0; j < n_ring; ++j) {
      const int a = i * n_ring + j, b = i * n_ring + (j + 1) % n_ring, c = a + n_ring, d = b + n_ring;
      m.facets.push_back({a, c, d});
      m.facets.push_back({a, d, b});
    }
  // Orient outward: the first facet's normal must point away from the tube axis.
  const Facet& f = m.facets[0];
  const V cen = (m.vertices[f[0]] + m.vertices[f[1]] + m.vertices[f[2]]) / 3.0;
  const V nrm = (m.vertices[f[1]] - m.vertices[f[0]]).cross(m.vertices[f[2]] - m.vertices[f[0]]);
  const double th = std::atan2(cen.y(), cen.x());
  if (nrm.dot(cen - V(R * std::cos(th), R * std::sin(th), 0.0)) < 0.0)
    for (Facet& q : m.facets) std::swap(q[1], q[2]);
  return m;
}

TEST(Centerline, OpenTubeSurfaceMatchesAnalyticAndMask) {
  const double R = 20e-3, r = 4e-3, arc = kPi;
  const TriangleMesh mesh = open_torus_tube(R, r, arc, 180, 64);
  CenterlineParams P;
  P.voxel_size = 0.5e-3;  // r/8, the default's rule
  const V entry(R, 0.0, 0.0);
  const CenterlineGraph g = extract_centerline(mesh, entry, P);
  ASSERT_EQ(g.branches.size(), 1u);
  const CenterlineBranch& b = g.branches[0];
  expect_consistent_arclength(b);
  // From one open end to the other: both ends on the cut planes (y = 0 at x = ±R).
  EXPECT_LT((b.points.front().position - entry).norm(), 1.5 * P.voxel_size);
  EXPECT_LT((b.points.back().position - V(-R, 0.0, 0.0)).norm(), 1.0 * P.voxel_size);
  EXPECT_NEAR(b.points.back().arclength, R * arc, 2.0 * P.voxel_size);
  // The polygonal tube's inscribed radius is r cos(π/64) (within 0.12 % of r).
  const TorusArc T;
  const Errors e = branch_errors(b, 2.0 * r, [&](const V& p) { return T.dist_to_circle(p); }, r, 1.0 / R, 0.0);
  EXPECT_GT(e.checked, 50);
  EXPECT_LE(e.position, 0.5 * P.voxel_size);
  EXPECT_LE(e.radius, 0.05);
  EXPECT_LE(e.curvature, 0.05);
  // The same centerline as from the analytically voxelised mask of the same tube.
  const double mg = r + 2e-3;
  const Mask mask = make_mask(V(-R - mg, -mg, -mg), V(R + mg, R + mg, mg), V::Constant(P.voxel_size), [&](const V& p) {
    return p.y() >= 0.0 && T.dist_to_circle(p) < r;
  });
  const CenterlineGraph gm = extract_centerline(mask, entry);
  ASSERT_EQ(gm.branches.size(), 1u);
  const CenterlineLookup lm(gm);
  for (const auto& p : b.points)
    if (p.arclength > 2.0 * r && p.arclength < b.points.back().arclength - 2.0 * r) {
      EXPECT_LE(lm.nearest(p.position).distance, 0.5 * P.voxel_size);
    }
  // Voxelisation itself: voxel centres are inside iff inside the polygonal tube
  // (checked away from the facets by more than the polygon's sagitta).
  ImageGeometry geo = mask.geometry;
  const Mask vox = voxelize_surface(mesh, geo);
  const double sag = r * (1.0 - std::cos(kPi / 64)) + R * (1.0 - std::cos(arc / 360));
  int mismatches = 0, checked = 0;
  for (int k = 0; k < geo.size[2]; ++k)
    for (int j = 0; j < geo.size[1]; ++j)
      for (int i = 0; i < geo.size[0]; ++i) {
        const V p = geo.index_to_physical(V(i, j, k));
        const double d = T.dist_to_circle(p);
        if (std::abs(d - r) < 2.0 * sag + 1e-6 || std::abs(p.y()) < 1e-6) continue;
        const bool truth = p.y() > 0.0 && d < r;
        mismatches += (vox.at(i, j, k) != 0) != truth;
        ++checked;
      }
  EXPECT_EQ(mismatches, 0);
  EXPECT_GT(checked, 100000);
}

// ---------------------------------------------------------------- errors
TEST(Centerline, EntryOutsideLumenNamesPointAndDistance) {
  const TorusArc T;
  const Mask m = T.mask();
  try {
    extract_centerline(m, V(0.0, 0.0, 0.0));
    FAIL() << "no throw";
  } catch (const InputError& e) {
    const std::string s = e.what();
    EXPECT_NE(s.find("entry"), std::string::npos) << s;
    EXPECT_NE(s.find("(0, 0, 0) mm"), std::string::npos) << s;
    // Distance from the torus centre to the lumen: R − r up to a voxel.
    EXPECT_NE(s.find("mm)"), std::string::npos) << s;
    const auto pos = s.find("centre is ");
    ASSERT_NE(pos, std::string::npos) << s;
    const double d_mm = std::stod(s.substr(pos + 10));
    EXPECT_NEAR(d_mm, (T.R - T.r) * 1e3, T.h * 1e3);
  }
}

TEST(Centerline, EmptyMaskAndBlobRejected) {
  Mask empty;
  EXPECT_THROW(extract_centerline(empty, V::Zero()), InputError);
  Mask zeros;
  zeros.geometry.size = {4, 4, 4};
  zeros.voxels.assign(64, 0);
  EXPECT_THROW(extract_centerline(zeros, V::Zero()), InputError);
  // A ball with the entry at its centre: no end other than the entry.
  const double R = 4e-3, h = 0.5e-3;
  const Mask ball = make_mask(V::Constant(-R - 1e-3), V::Constant(R + 1e-3), V::Constant(h),
                              [&](const V& p) { return p.norm() < R; });
  const V c = ball.geometry.index_to_physical(V(10, 10, 10));
  try {
    extract_centerline(ball, c);
    FAIL() << "no throw";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no vessel end"), std::string::npos) << e.what();
  }
}


// ---------------------------------------------------------------- nearest-centerline lookup
// A phantom-sized graph: 5 wiggly branches, ~2000 points, radii 2–12 mm.
CenterlineGraph random_graph(std::mt19937_64& rng, int branches, int points_per_branch) {
  CenterlineGraph g;
  std::uniform_real_distribution<double> u(-1.0, 1.0), ur(2e-3, 12e-3), uc(0.0, 100.0);
  V start(0, 0, 0);
  for (int b = 0; b < branches; ++b) {
    CenterlineBranch br;
    br.parent = b == 0 ? -1 : 0;
    V dir = V(u(rng), u(rng), u(rng)).normalized();
    V p = b == 0 ? start : g.branches[0].points[static_cast<std::size_t>(points_per_branch / (b + 1))].position;
    br.parent_point = b == 0 ? -1 : points_per_branch / (b + 1);
    double s = 0.0;
    for (int i = 0; i < points_per_branch; ++i) {
      CenterlinePoint cp;
      cp.position = p;
      cp.radius = ur(rng);
      cp.curvature = uc(rng);
      cp.arclength = s;
      br.points.push_back(cp);
      dir = (dir + 0.15 * V(u(rng), u(rng), u(rng))).normalized();
      p += 0.25e-3 * dir;
      s += 0.25e-3;
    }
    g.branches.push_back(br);
  }
  // A one-point branch (degenerate segment) too.
  CenterlineBranch lone;
  lone.points.resize(1);
  lone.points[0].position = V(0.02, -0.01, 0.005);
  lone.points[0].radius = 1e-3;
  g.branches.push_back(lone);
  return g;
}

TEST(CenterlineLookup, EqualsBruteForceOn10000RandomPoints) {
  std::mt19937_64 rng(99);
  const CenterlineGraph g = random_graph(rng, 5, 400);
  const CenterlineLookup lookup(g);
  EXPECT_EQ(lookup.segment_count(), 5u * 399u + 1u);
  V lo = V::Constant(1e9), hi = V::Constant(-1e9);
  for (const auto& b : g.branches)
    for (const auto& p : b.points) {
      lo = lo.cwiseMin(p.position);
      hi = hi.cwiseMax(p.position);
    }
  // Query box: the centerline bounds grown by 30 mm (beyond the grid's margin, so
  // some queries take the far-away path) — and half of the points near the centerline.
  std::uniform_real_distribution<double> u(0.0, 1.0), un(-1.0, 1.0);
  int near = 0;
  for (int n = 0; n < 10000; ++n) {
    V x;
    if (n % 2 == 0) {
      x = lo - V::Constant(30e-3) + (hi - lo + V::Constant(60e-3)).cwiseProduct(V(u(rng), u(rng), u(rng)));
    } else {
      const auto& b = g.branches[static_cast<std::size_t>(n % 5)];
      x = b.points[static_cast<std::size_t>(u(rng) * 399)].position + 12e-3 * V(un(rng), un(rng), un(rng));
      ++near;
    }
    const auto a = lookup.nearest(x);
    const auto e = lookup.nearest_brute_force(x);
    ASSERT_EQ(a.branch, e.branch) << n;
    ASSERT_EQ(a.segment, e.segment) << n;
    ASSERT_EQ(a.t, e.t);
    ASSERT_NEAR(a.distance, e.distance, 1e-12);
    ASSERT_EQ(a.point, e.point);
    ASSERT_EQ(a.radius, e.radius);
    ASSERT_EQ(a.curvature, e.curvature);
    // And brute force is right: distance to its point equals d, no point of any segment closer.
    EXPECT_NEAR((x - a.point).norm(), a.distance, 1e-15);
    for (const auto& b : g.branches)
      for (std::size_t i = 0; i < b.points.size(); ++i) ASSERT_GE((x - b.points[i].position).norm(), a.distance - 1e-15);
  }
  EXPECT_EQ(near, 5000);
}

TEST(CenterlineLookup, BlockedConstructionGivesTheSameCandidateLists) {
  // The construction scans a block's candidate list per cell instead of every segment
  // (coarse_block); the lists must be the ones of the full scan (coarse_block = 1): the
  // same total length, and the same answers bit for bit, inside and outside the grid.
  std::mt19937_64 rng(7);
  const CenterlineGraph g = random_graph(rng, 5, 400);
  CenterlineLookupParams full, blocked4, blocked7;
  full.coarse_block = 1;
  blocked4.coarse_block = 4;
  blocked7.coarse_block = 7;  // blocks that do not divide the grid
  for (CenterlineLookupParams* p : {&full, &blocked4, &blocked7}) p->max_cells = 1 << 14;  // a fast full scan
  const CenterlineLookup a(g, full), b(g, blocked4), c(g, blocked7);
  EXPECT_GT(a.mean_candidates(), 1.0);
  EXPECT_EQ(a.mean_candidates(), b.mean_candidates());
  EXPECT_EQ(a.mean_candidates(), c.mean_candidates());
  std::uniform_real_distribution<double> u(-0.12, 0.12);
  for (int n = 0; n < 20000; ++n) {
    const V x(u(rng), u(rng), u(rng));
    const auto ra = a.nearest(x), rb = b.nearest(x), rc = c.nearest(x);
    ASSERT_EQ(ra.branch, rb.branch) << n;
    ASSERT_EQ(ra.segment, rb.segment) << n;
    ASSERT_EQ(ra.t, rb.t) << n;
    ASSERT_EQ(ra.distance, rb.distance) << n;
    ASSERT_EQ(ra.segment, rc.segment) << n;
    ASSERT_EQ(ra.branch, rc.branch) << n;
    ASSERT_EQ(ra.distance, rc.distance) << n;
  }
}

TEST(CenterlineLookup, NearestDoesNotAllocate) {
  std::mt19937_64 rng(3);
  const CenterlineGraph g = random_graph(rng, 5, 400);
  const CenterlineLookup lookup(g);
  std::uniform_real_distribution<double> u(-0.08, 0.08);
  std::vector<V> q;
  for (int n = 0; n < 10000; ++n) q.emplace_back(u(rng), u(rng), u(rng));  // inside and outside the grid
  double sum = 0.0;
  const long before = heap_allocations();
  for (const V& x : q) sum += lookup.nearest(x).distance;
  EXPECT_EQ(heap_allocations() - before, 0);
  EXPECT_GT(sum, 0.0);
  // The counter works: a vector allocates.
  const long probe = heap_allocations();
  std::vector<int>* v = new std::vector<int>(10);
  const long after_probe = heap_allocations();
  delete v;
  EXPECT_GE(after_probe - probe, 1);
}

TEST(CenterlineLookup, InterpolatesRadiusCurvatureAndTangent) {
  CenterlineGraph g;
  g.branches.resize(1);
  CenterlinePoint p0, p1;
  p0.position = V(0, 0, 0);
  p1.position = V(0, 0, 0.01);
  p0.radius = 2e-3;
  p1.radius = 4e-3;
  p0.curvature = 10.0;
  p1.curvature = 30.0;
  g.branches[0].points = {p0, p1};
  const CenterlineLookup L(g);
  const auto q = L.nearest(V(1e-3, 0, 0.0025));
  EXPECT_EQ(q.segment, 0);
  EXPECT_NEAR(q.t, 0.25, 1e-15);
  EXPECT_NEAR(q.distance, 1e-3, 1e-15);
  EXPECT_NEAR(q.radius, 2.5e-3, 1e-15);
  EXPECT_NEAR(q.curvature, 15.0, 1e-12);
  EXPECT_NEAR(q.tangent.z(), 1.0, 1e-15);
  EXPECT_THROW(CenterlineLookup(CenterlineGraph{}), InputError);
}

}  // namespace
}  // namespace endo::anatomy
