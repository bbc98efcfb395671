// Cardinal and Hermite splines through tracked points (seed 0 II.C eq. 1), and
// resampling of a spline onto rod nodes by arclength (for the tracking work).
//
// Cardinal spline with tension t, s = (1 − t)/2 (s = ½: Catmull–Rom). On the segment
// from p_k to p_{k+1}, at u ∈ [0, 1] (VERIFICATION.md B):
//   P(u) = (−s u + 2s u² − s u³) p_{k−1} + (1 + (s−3) u² + (2−s) u³) p_k
//        + (s u + (3−2s) u² + (s−2) u³) p_{k+1} + (−s u² + s u³) p_{k+2},
// i.e. the cubic Hermite curve with tangents m_k = s (p_{k+1} − p_{k−1}).
// Ends use phantom points p_{−1} = 2 p_0 − p_1 and p_K = 2 p_{K−1} − p_{K−2}.
// Hermite variant (5-DOF sensors give a position and a direction per sensor):
//   P(u) = h00 p_k + h10 m_k + h01 p_{k+1} + h11 m_{k+1},
//   h00 = 2u³ − 3u² + 1, h10 = u³ − 2u² + u, h01 = −2u³ + 3u², h11 = u³ − u²,
// with tangents m_k in units of the segment parameter (a unit direction d_k becomes
// m_k = |p_{k+1} − p_k| d_k when made by hermite_tangents_from_directions).
#pragma once

#include <Eigen/Core>
#include <span>
#include <vector>

namespace endo::guidewire {

using SplinePoint = Eigen::Vector3d;

// One cardinal segment from its four control points.
SplinePoint cardinal_segment(const SplinePoint& pm1, const SplinePoint& p0, const SplinePoint& p1,
                             const SplinePoint& p2, double s, double u);

// Cubic Hermite segment.
SplinePoint hermite_segment(const SplinePoint& p0, const SplinePoint& m0, const SplinePoint& p1,
                            const SplinePoint& m1, double u);

// A curve through K ≥ 2 points with a tangent per point.
struct HermiteSpline {
  std::vector<SplinePoint> points;
  std::vector<SplinePoint> tangents;
  int segments() const { return static_cast<int>(points.size()) - 1; }
  // Global parameter τ ∈ [0, K−1]: segment ⌊τ⌋, local u = τ − ⌊τ⌋.
  SplinePoint at(double tau) const;
};

// Cardinal spline through `points` (K ≥ 2) with tension t (s = (1 − t)/2).
HermiteSpline make_cardinal_spline(std::span<const SplinePoint> points, double tension);
// Hermite spline through `points` with unit directions, scaled by the adjacent chords.
HermiteSpline make_hermite_spline(std::span<const SplinePoint> points, std::span<const SplinePoint> directions);

// n ≥ 2 points at equal arclength along the spline (first = p_0, last = p_{K−1}); the
// arclength is tabulated with `samples_per_segment` chords per segment and inverted by
// linear interpolation in the table, then evaluated on the curve.
void resample_by_arclength(const HermiteSpline& spline, std::span<SplinePoint> out, int samples_per_segment = 64);

}  // namespace endo::guidewire
