// Cardinal / Hermite splines (seed 0 eq. 1; see spline.h).
#include "engine/guidewire/spline.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/error.h"

namespace endo::guidewire {

SplinePoint cardinal_segment(const SplinePoint& pm1, const SplinePoint& p0, const SplinePoint& p1,
                             const SplinePoint& p2, double s, double u) {
  // seed 0 eq. 1 weights (VERIFICATION.md B)
  const double u2 = u * u, u3 = u2 * u;
  return (-s * u + 2 * s * u2 - s * u3) * pm1 + (1 + (s - 3) * u2 + (2 - s) * u3) * p0 +
         (s * u + (3 - 2 * s) * u2 + (s - 2) * u3) * p1 + (-s * u2 + s * u3) * p2;
}

SplinePoint hermite_segment(const SplinePoint& p0, const SplinePoint& m0, const SplinePoint& p1,
                            const SplinePoint& m1, double u) {
  const double u2 = u * u, u3 = u2 * u;
  return (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1;
}

SplinePoint HermiteSpline::at(double tau) const {
  const int n = segments();
  tau = std::clamp(tau, 0.0, static_cast<double>(n));
  int k = std::min(static_cast<int>(std::floor(tau)), n - 1);
  const double u = tau - k;
  const size_t kk = static_cast<size_t>(k);
  return hermite_segment(points[kk], tangents[kk], points[kk + 1], tangents[kk + 1], u);
}

HermiteSpline make_cardinal_spline(std::span<const SplinePoint> pts, double tension) {
  if (pts.size() < 2) throw endo::InputError("cardinal spline: points", std::to_string(pts.size()) + " points", "at least 2");
  if (!std::isfinite(tension)) throw endo::InputError("cardinal spline: tension", "NaN/inf", "a finite tension");
  const double s = 0.5 * (1.0 - tension);
  HermiteSpline sp;
  sp.points.assign(pts.begin(), pts.end());
  const size_t K = pts.size();
  sp.tangents.resize(K);
  for (size_t k = 0; k < K; ++k) {
    const SplinePoint prev = k == 0 ? SplinePoint(2 * pts[0] - pts[1]) : pts[k - 1];
    const SplinePoint next = k + 1 == K ? SplinePoint(2 * pts[K - 1] - pts[K - 2]) : pts[k + 1];
    sp.tangents[k] = s * (next - prev);  // m_k = s (p_{k+1} − p_{k−1})
  }
  return sp;
}

HermiteSpline make_hermite_spline(std::span<const SplinePoint> pts, std::span<const SplinePoint> dirs) {
  if (pts.size() < 2 || dirs.size() != pts.size())
    throw endo::InputError("hermite spline", std::to_string(pts.size()) + " points, " + std::to_string(dirs.size()) + " directions",
                           "at least 2 points and one direction per point");
  HermiteSpline sp;
  sp.points.assign(pts.begin(), pts.end());
  const size_t K = pts.size();
  sp.tangents.resize(K);
  for (size_t k = 0; k < K; ++k) {
    const double n = dirs[k].norm();
    if (!(n > 0.0) || !std::isfinite(n))
      throw endo::InputError("hermite spline: direction " + std::to_string(k), "zero or NaN", "a non-zero direction");
    const double chord = k + 1 < K ? (pts[k + 1] - pts[k]).norm() : (pts[k] - pts[k - 1]).norm();
    sp.tangents[k] = chord * dirs[k] / n;
  }
  return sp;
}

void resample_by_arclength(const HermiteSpline& sp, std::span<SplinePoint> out, int samples_per_segment) {
  const int nseg = sp.segments();
  const int M = std::max(1, samples_per_segment) * nseg;
  std::vector<double> cum(static_cast<size_t>(M) + 1, 0.0);
  SplinePoint prev = sp.at(0.0);
  for (int j = 1; j <= M; ++j) {
    const SplinePoint p = sp.at(static_cast<double>(j) * nseg / M);
    cum[static_cast<size_t>(j)] = cum[static_cast<size_t>(j) - 1] + (p - prev).norm();
    prev = p;
  }
  const size_t n = out.size();
  for (size_t i = 0; i < n; ++i) {
    const double target = n == 1 ? 0.0 : cum.back() * static_cast<double>(i) / static_cast<double>(n - 1);
    const size_t j = static_cast<size_t>(std::upper_bound(cum.begin(), cum.end(), target) - cum.begin());
    const size_t a = std::clamp<size_t>(j, 1, static_cast<size_t>(M)) - 1;
    const double span = cum[a + 1] - cum[a];
    const double frac = span > 0.0 ? std::clamp((target - cum[a]) / span, 0.0, 1.0) : 0.0;
    out[i] = sp.at((static_cast<double>(a) + frac) * nseg / M);
  }
  if (n >= 1) out[0] = sp.points.front();
  if (n >= 2) out[n - 1] = sp.points.back();
}

}  // namespace endo::guidewire
