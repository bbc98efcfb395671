// Cardinal spline (seed 0 eq. 1) known answers (VERIFICATION.md B), the Hermite variant
// and arclength resampling.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "engine/guidewire/spline.h"

using namespace endo::guidewire;

namespace {
constexpr double kPi = 3.14159265358979323846;
}

TEST(Spline, ParabolaMidpoint) {
  // points of y = x² at x = −1, 0, 1, 2: P(½) = (0.5, 0.25) for s = ½, (0.5, 0.375) for s = ¼
  const SplinePoint p[4] = {{-1, 1, 0}, {0, 0, 0}, {1, 1, 0}, {2, 4, 0}};
  const SplinePoint a = cardinal_segment(p[0], p[1], p[2], p[3], 0.5, 0.5);
  EXPECT_NEAR(a.x(), 0.5, 1e-15);
  EXPECT_NEAR(a.y(), 0.25, 1e-15);
  const SplinePoint b = cardinal_segment(p[0], p[1], p[2], p[3], 0.25, 0.5);
  EXPECT_NEAR(b.x(), 0.5, 1e-15);
  EXPECT_NEAR(b.y(), 0.375, 1e-15);
  // the same through the spline object: tension t = 1 − 2s
  const HermiteSpline sp = make_cardinal_spline(p, 1.0 - 2 * 0.25);
  EXPECT_NEAR((sp.at(1.5) - b).norm(), 0.0, 1e-15);
  // interpolates the points
  for (int k = 0; k < 4; ++k) EXPECT_NEAR((sp.at(k) - p[k]).norm(), 0.0, 1e-15);
}

TEST(Spline, CircleMidpointRadialError) {
  // samples on a circle every 10°, 20°, 30°, 45°, Catmull–Rom: radial error at the midpoint
  const double R = 0.013;  // unit-agnostic: errors scale with R
  const double deg[] = {10, 20, 30, 45};
  const double expect[] = {-2.169e-5, -3.445e-4, -1.722e-3, -8.471e-3};
  for (int c = 0; c < 4; ++c) {
    const double a = deg[c] * kPi / 180;
    std::vector<SplinePoint> pts;
    for (int k = 0; k < 8; ++k) pts.emplace_back(R * std::cos(k * a), R * std::sin(k * a), 0.0);
    const HermiteSpline sp = make_cardinal_spline(pts, 0.0);
    const double err = (sp.at(3.5).norm() - R) / R;
    EXPECT_NEAR(err / expect[c], 1.0, 5e-4) << deg[c];
  }
}

TEST(Spline, HermiteReproducesCubicsAndTheCardinal) {
  // cubic Hermite is exact for cubics given exact derivatives: y = x³, x = 0 … 3
  std::vector<SplinePoint> p, d;
  for (int k = 0; k < 4; ++k) {
    p.emplace_back(k, k * k * k, 0);
    d.emplace_back(1, 3.0 * k * k, 0);
  }
  HermiteSpline h;
  h.points = p;
  for (auto& t : d) h.tangents.push_back(t);  // tangents per unit x step = per segment parameter
  for (double x : {0.25, 1.5, 2.7}) {
    const SplinePoint q = h.at(x);
    EXPECT_NEAR(q.x(), x, 1e-13);
    EXPECT_NEAR(q.y(), x * x * x, 1e-12);
  }
  // from unit directions: tangents scaled by chords (unit steps here → same cubic in x)
  const HermiteSpline hd = make_hermite_spline(p, d);
  EXPECT_NEAR((hd.at(0.0) - p[0]).norm(), 0.0, 1e-15);
  EXPECT_NEAR((hd.at(3.0) - p[3]).norm(), 0.0, 1e-15);
  // cardinal = Hermite with m_k = s (p_{k+1} − p_{k−1})
  const HermiteSpline c = make_cardinal_spline(p, 0.2);
  const double s = 0.4;
  EXPECT_NEAR((c.at(1.3) - cardinal_segment(p[0], p[1], p[2], p[3], s, 0.3)).norm(), 0.0, 1e-12);
}

TEST(Spline, ResampleByArclength) {
  // a quarter circle sampled every 15°, resampled onto 41 nodes: equal spacing, on the curve
  const double R = 0.02;
  std::vector<SplinePoint> pts;
  for (int k = 0; k <= 6; ++k) pts.emplace_back(R * std::cos(k * kPi / 12), R * std::sin(k * kPi / 12), 0.0);
  const HermiteSpline sp = make_cardinal_spline(pts, 0.0);
  std::vector<SplinePoint> out(41);
  resample_by_arclength(sp, out, 256);
  EXPECT_EQ(out.front(), pts.front());
  EXPECT_EQ(out.back(), pts.back());
  double lmin = 1e9, lmax = 0;
  for (size_t i = 0; i + 1 < out.size(); ++i) {
    const double l = (out[i + 1] - out[i]).norm();
    lmin = std::min(lmin, l);
    lmax = std::max(lmax, l);
  }
  EXPECT_LT((lmax - lmin) / lmax, 5e-4);
  // spacing ≈ arc length / 40 (chord of a 2.25° arc)
  EXPECT_NEAR(lmax / (2 * R * std::sin(kPi / 2 / 40 / 2)), 1.0, 2e-3);
  // on the interior segments (15° … 75°) the curve is within the Catmull–Rom error at
  // 15° (≈ 1.1e-4 R, from the a⁴ scaling of VERIFICATION B); the end segments use the
  // phantom points and deviate more (≈ 5e-3 R)
  for (const auto& q : out) {
    const double ang = std::atan2(q.y(), q.x());
    if (ang > kPi / 12 && ang < 5 * kPi / 12) {
      EXPECT_NEAR(q.norm() / R, 1.0, 2e-4);
    }
    EXPECT_NEAR(q.norm() / R, 1.0, 1e-2);
  }
}
