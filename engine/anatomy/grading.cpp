#include "engine/anatomy/grading.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>

#include "engine/error.h"

namespace endo::anatomy {

const char* grade_name(Grade grade) {
  switch (grade) {
    case Grade::Safe: return "safe";
    case Grade::Warning: return "warning";
    case Grade::Dangerous: return "dangerous";
    case Grade::Outside: return "outside";
  }
  return "unknown";
}

double grading_curvature(double r_p, double c_p) { return r_p > 0.0 ? std::min(c_p, 1.0 / r_p) : c_p; }

// Seed 0 eq. 4, with the curvature clamped to the canal-surface bound 1/r_p.
GradeThresholds grade_thresholds(const GradingWeights& weights, double r_p, double c_p_measured) {
  const double c_p = grading_curvature(r_p, c_p_measured);
  GradeThresholds t;
  t.safe = (weights.w_s * c_p + 1.0) * r_p / 3.0;
  t.warning = (weights.w_d * c_p + 2.0) * r_p / 3.0;
  t.wall = r_p;
  return t;
}

Grade grade(const GradingWeights& weights, double d, double r_p, double c_p) {
  const GradeThresholds t = grade_thresholds(weights, r_p, c_p);
  if (d < t.safe) return Grade::Safe;
  if (d < t.warning) return Grade::Warning;
  if (d < t.wall) return Grade::Dangerous;
  return Grade::Outside;
}

// Ordering 0 < safe < warning < r_p, with r_p > 0 and c = min(c_p, 1/r_p) ≥ 0, divided by r_p/3:
//   (i)   0 < w_s c + 1                   ⇔  w_s c > −1            (safe band not empty)
//   (ii)  w_s c + 1 < w_d c + 2           ⇔  (w_d − w_s) c > −1    (warning band not empty)
//   (iii) w_d c + 2 < 3                   ⇔  w_d c < 1             (dangerous band not empty)
// Each is linear in c, so over a branch it could be checked at the extreme
// curvatures only; we check every point to report the one that breaks it.
void validate_grading_weights(const GradingWeights& weights, const CenterlineGraph& centerline) {
  const std::string where = "grading weights";
  if (!std::isfinite(weights.w_s))
    throw InputError(where + ": field 'w_s'", "w_s = " + std::to_string(weights.w_s), "a finite length (m)");
  if (!std::isfinite(weights.w_d))
    throw InputError(where + ": field 'w_d'", "w_d = " + std::to_string(weights.w_d), "a finite length (m)");
  auto describe = [&](std::size_t b, std::size_t i, double c) {
    std::ostringstream os;
    os.precision(6);
    const auto& br = centerline.branches[b];
    os << "at branch " << b;
    if (!br.name.empty()) os << " '" << br.name << "'";
    os << " point " << i << " (curvature c_p = " << c << " 1/m, radius r_p = " << br.points[i].radius << " m)";
    return os.str();
  };
  for (std::size_t b = 0; b < centerline.branches.size(); ++b) {
    const auto& pts = centerline.branches[b].points;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const double c = grading_curvature(pts[i].radius, pts[i].curvature);
      const double safe = weights.w_s * c + 1.0;     // safe threshold / (r_p/3)
      const double warning = weights.w_d * c + 2.0;  // warning threshold / (r_p/3)
      std::ostringstream ws, wd;
      ws.precision(6);
      wd.precision(6);
      ws << "w_s = " << weights.w_s << " m";
      wd << "w_d = " << weights.w_d << " m";
      if (!(safe > 0.0))
        throw InputError(where + ": field 'w_s'",
                         ws.str() + " gives w_s·c_p + 1 = " + std::to_string(safe) + " ≤ 0 " + describe(b, i, c),
                         "w_s·c_p + 1 > 0 at every centerline point (safe threshold > 0)");
      if (!(safe < warning))
        throw InputError(where + ": field 'w_d'",
                         wd.str() + " with " + ws.str() + " gives w_d·c_p + 2 = " + std::to_string(warning) +
                             " ≤ w_s·c_p + 1 = " + std::to_string(safe) + " " + describe(b, i, c),
                         "(w_d − w_s)·c_p > −1 at every centerline point (warning threshold above the safe one)");
      if (!(warning < 3.0))
        throw InputError(where + ": field 'w_d'",
                         wd.str() + " gives w_d·c_p + 2 = " + std::to_string(warning) + " ≥ 3 " + describe(b, i, c),
                         "w_d·c_p < 1 at every centerline point (warning threshold below r_p)");
    }
  }
}

}  // namespace endo::anatomy
