// Seed 0 eq. 4 grading: hand-computed thresholds, rejected weights, random agreement.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "engine/anatomy/grading.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

// r_p = 3 mm, c_p = 50 /m (bend radius 20 mm), w_s = 4 mm, w_d = 8 mm:
// safe < (0.2 + 1)·1 mm = 1.2 mm, warning < (0.4 + 2)·1 mm = 2.4 mm, dangerous < 3 mm.
TEST(Grading, HandComputedThresholds) {
  const GradingWeights w{4e-3, 8e-3};
  const double r = 3e-3, c = 50.0;
  const GradeThresholds t = grade_thresholds(w, r, c);
  EXPECT_NEAR(t.safe, 1.2e-3, 1e-15);
  EXPECT_NEAR(t.warning, 2.4e-3, 1e-15);
  EXPECT_EQ(t.wall, 3e-3);
  EXPECT_EQ(grade(w, 0.0, r, c), Grade::Safe);
  EXPECT_EQ(grade(w, 1.19e-3, r, c), Grade::Safe);
  EXPECT_EQ(grade(w, 1.21e-3, r, c), Grade::Warning);
  EXPECT_EQ(grade(w, 2.39e-3, r, c), Grade::Warning);
  EXPECT_EQ(grade(w, 2.41e-3, r, c), Grade::Dangerous);
  EXPECT_EQ(grade(w, 2.99e-3, r, c), Grade::Dangerous);
  EXPECT_EQ(grade(w, 3.0e-3, r, c), Grade::Outside);  // d < r_p is dangerous; r_p itself is the wall
  EXPECT_EQ(grade(w, std::nan(""), r, c), Grade::Outside);
  // Straight vessel (c = 0): the bands are exact thirds whatever the weights.
  const GradeThresholds t0 = grade_thresholds(w, 6e-3, 0.0);
  EXPECT_EQ(t0.safe, 2e-3);
  EXPECT_EQ(t0.warning, 4e-3);
  // A negative weight narrows the safe band in bends: w_s = −10 mm, c = 50 /m → ½ r/3.
  EXPECT_NEAR(grade_thresholds({-10e-3, 0.0}, r, c).safe, 0.5e-3, 1e-15);
  EXPECT_STREQ(grade_name(Grade::Dangerous), "dangerous");
}

CenterlineGraph graph_with_curvatures(const std::vector<double>& c) {
  CenterlineGraph g;
  g.branches.resize(2);
  g.branches[0].name = "aorta";
  g.branches[0].points.resize(3);
  g.branches[1].name = "left_renal";
  for (double k : c) {
    CenterlinePoint p;
    p.radius = 3e-3;
    p.curvature = k;
    g.branches[1].points.push_back(p);
  }
  for (auto& p : g.branches[0].points) p.radius = 10e-3;
  return g;
}

void expect_rejected(const GradingWeights& w, const CenterlineGraph& g, const std::string& field,
                     const std::string& point_text, const std::string& curvature_text) {
  try {
    validate_grading_weights(w, g);
    FAIL() << "accepted w_s = " << w.w_s << ", w_d = " << w.w_d;
  } catch (const InputError& e) {
    const std::string s = e.what();
    EXPECT_NE(s.find("field '" + field + "'"), std::string::npos) << s;
    EXPECT_NE(s.find(point_text), std::string::npos) << s;
    EXPECT_NE(s.find(curvature_text), std::string::npos) << s;
  }
}

TEST(Grading, OrderingViolationsRejectedNamingFieldPointAndCurvature) {
  const CenterlineGraph g = graph_with_curvatures({0.0, 10.0, 50.0, 20.0});
  EXPECT_NO_THROW(validate_grading_weights({4e-3, 8e-3}, g));   // 1.2 < 2.4 < 3 at c = 50
  EXPECT_NO_THROW(validate_grading_weights({-19e-3, 19e-3}, g));  // limits −1/c, 1/c = ∓20 mm at c = 50
  // (i) w_s c + 1 ≤ 0: w_s = −30 mm at c = 50 /m gives −0.5.
  expect_rejected({-30e-3, 0.0}, g, "w_s", "branch 1 'left_renal' point 2", "curvature c_p = 50 1/m");
  // (iii) w_d c + 2 ≥ 3: w_d = 25 mm at c = 50 /m gives 3.25.
  expect_rejected({0.0, 25e-3}, g, "w_d", "branch 1 'left_renal' point 2", "curvature c_p = 50 1/m");
  // (ii) w_s c + 1 ≥ w_d c + 2: w_s = 15 mm, w_d = −10 mm at c = 50 /m: 1.75 ≥ 1.5.
  expect_rejected({15e-3, -10e-3}, g, "w_d", "point 2", "curvature c_p = 50 1/m");
  // (iii) w_d = 60 mm: fine at point 1 (c = 10 /m: 0.6 < 1), broken at point 2 (c = 50 /m: 3 ≥ 1).
  expect_rejected({0.0, 60e-3}, g, "w_d", "point 2", "c_p = 50");
  // Non-finite weights.
  expect_rejected({std::nan(""), 0.0}, g, "w_s", "", "");
  expect_rejected({0.0, INFINITY}, g, "w_d", "", "");
}

// Random cases: the grade agrees with eq. 4 written as inequalities on the
// normalised distance ρ = 3d/r_p, and is non-decreasing in d for valid weights.
TEST(Grading, RandomCasesAgreeWithInequalities) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> ur(0.5e-3, 15e-3), uc(0.0, 200.0), uu(0.0, 1.0), uw(-20e-3, 20e-3);
  int counts[4] = {0, 0, 0, 0};
  for (int n = 0; n < 200000; ++n) {
    const double r = ur(rng), c = uc(rng);
    const GradingWeights w{uw(rng), uw(rng)};
    const double d = 1.2 * r * uu(rng);
    const double rho = 3.0 * d / r;
    const double ce = std::min(c, 1.0 / r);  // the canal-surface clamp (grading.h)
    const double a = w.w_s * ce + 1.0, b = w.w_d * ce + 2.0;
    Grade expect;
    if (0.0 <= d && rho < a * (1.0 - 1e-14)) {
      expect = Grade::Safe;
    } else if (rho >= a * (1.0 + 1e-14) && rho < b * (1.0 - 1e-14)) {
      expect = Grade::Warning;
    } else if (rho >= std::max(a, b) * (1.0 + 1e-14) && d < r * (1.0 - 1e-14)) {
      expect = Grade::Dangerous;
    } else if (d >= r * (1.0 + 1e-14) && rho >= std::max(a, b)) {
      expect = Grade::Outside;
    } else {
      continue;  // within rounding of a threshold, or an ordering the validator rejects
    }
    // For unordered weights the bands are empty where they overlap: only check ordered ones.
    if (!(a > 0.0 && a < b && b < 3.0)) continue;
    const Grade got = grade(w, d, r, c);
    ASSERT_EQ(static_cast<int>(got), static_cast<int>(expect)) << "d " << d << " r " << r << " c " << c;
    ++counts[static_cast<int>(got)];
    // Monotone in d.
    EXPECT_LE(static_cast<int>(grade(w, 0.5 * d, r, c)), static_cast<int>(got));
  }
  for (int k = 0; k < 4; ++k) EXPECT_GT(counts[k], 1000) << "grade " << k;
}

// Curvature enters eq. 4 clamped to 1/r_p (a tube cannot bend tighter than its
// radius): at a junction kink the thresholds are those of c = 1/r_p, and any
// weights below the smallest radius validate however large the measured c_p.
TEST(Grading, CurvatureIsClampedToTheCanalSurfaceBound) {
  const double r = 3e-3;
  const GradingWeights w{1e-3, 2e-3};
  const GradeThresholds kink = grade_thresholds(w, r, 5000.0);
  const GradeThresholds bound = grade_thresholds(w, r, 1.0 / r);
  EXPECT_DOUBLE_EQ(kink.safe, bound.safe);
  EXPECT_DOUBLE_EQ(kink.warning, bound.warning);
  EXPECT_DOUBLE_EQ(bound.safe, (1e-3 / r + 1.0) * r / 3.0);    // 4/3 mm
  EXPECT_DOUBLE_EQ(bound.warning, (2e-3 / r + 2.0) * r / 3.0);  // 8/3 mm
  EXPECT_DOUBLE_EQ(grading_curvature(r, 50.0), 50.0);
  CenterlineGraph g;
  g.branches.resize(1);
  g.branches[0].points.resize(3);
  for (int i = 0; i < 3; ++i) {
    g.branches[0].points[static_cast<size_t>(i)].radius = r;
    g.branches[0].points[static_cast<size_t>(i)].curvature = 1e4 * i;  // 0, 10/mm, 20/mm
  }
  EXPECT_NO_THROW(validate_grading_weights({2.9e-3, 2.9e-3}, g));
  EXPECT_THROW(validate_grading_weights({0.0, 3.0e-3}, g), InputError);  // w_d = r_p: warning reaches the wall
}

}  // namespace
}  // namespace endo::anatomy
