#include "engine/anatomy/centerline_lookup.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "engine/error.h"

namespace endo::anatomy {

double CenterlineLookup::squared_distance(const Segment& s, const Eigen::Vector3d& x, double& t) {
  // Closest point of a segment: t = clamp((x − a)·(b − a)/|b − a|², 0, 1).
  const Eigen::Vector3d ax = x - s.a;
  double u = ax.dot(s.ab) * s.inv_len2;
  u = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
  t = u;
  return (ax - u * s.ab).squaredNorm();
}

CenterlineLookup::CenterlineLookup(const CenterlineGraph& graph, const CenterlineLookupParams& params) {
  double max_radius = 0.0;
  double total_len = 0.0;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (std::size_t b = 0; b < graph.branches.size(); ++b) {
    const auto& pts = graph.branches[b].points;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!pts[i].position.allFinite())
        throw InputError("CenterlineLookup: branch " + std::to_string(b) + " point " + std::to_string(i),
                         "a non-finite position", "finite coordinates (m)");
      lo = lo.cwiseMin(pts[i].position);
      hi = hi.cwiseMax(pts[i].position);
      if (std::isfinite(pts[i].radius)) max_radius = std::max(max_radius, pts[i].radius);
    }
    const std::size_t nseg = pts.size() >= 2 ? pts.size() - 1 : pts.size();
    for (std::size_t i = 0; i < nseg; ++i) {
      const CenterlinePoint& p = pts[i];
      const CenterlinePoint& q = pts.size() >= 2 ? pts[i + 1] : pts[i];
      Segment s;
      s.a = p.position;
      s.ab = q.position - p.position;
      const double l2 = s.ab.squaredNorm();
      s.inv_len2 = l2 > 0.0 ? 1.0 / l2 : 0.0;
      s.r0 = p.radius;
      s.r1 = q.radius;
      s.c0 = p.curvature;
      s.c1 = q.curvature;
      s.tangent = l2 > 0.0 ? Eigen::Vector3d(s.ab / std::sqrt(l2)) : Eigen::Vector3d::UnitZ();
      s.branch = static_cast<int>(b);
      s.index = static_cast<int>(i);
      total_len += std::sqrt(l2);
      segments_.push_back(s);
    }
  }
  if (segments_.empty())
    throw InputError("CenterlineLookup: centerline", "a graph with no points", "at least one branch with a point");
  if (segments_.size() > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max()))
    throw InputError("CenterlineLookup: centerline", std::to_string(segments_.size()) + " segments", "fewer than 2^31");

  // Grid over the bounds grown by the margin.
  const double extent0 = (hi - lo).maxCoeff();
  const double margin = std::max(params.margin_radii * max_radius, 1e-3 * std::max(extent0, 1e-12));
  lo.array() -= margin;
  hi.array() += margin;
  const Eigen::Vector3d ext = hi - lo;
  const int max_cells = std::max(1, params.max_cells);
  double cell = params.cell_size;
  if (!(cell > 0.0)) {
    cell = 2.0 * total_len / static_cast<double>(segments_.size());
    const double min_for_budget = std::cbrt(ext.prod() / static_cast<double>(max_cells));
    cell = std::max(cell, min_for_budget);
    if (!(cell > 0.0)) cell = std::max(ext.maxCoeff(), 1e-12);
  }
  for (;;) {
    for (int a = 0; a < 3; ++a) dims_[a] = std::max(1, static_cast<int>(std::ceil(ext[a] / cell)));
    const double count = static_cast<double>(dims_[0]) * dims_[1] * dims_[2];
    if (count <= static_cast<double>(max_cells)) break;
    cell *= 1.1;
  }
  cell_ = cell;
  inv_cell_ = 1.0 / cell;
  grid_origin_ = lo;
  const double half_diag = 0.5 * std::sqrt(3.0) * cell_;
  const std::size_t ncells = static_cast<std::size_t>(dims_[0]) * dims_[1] * dims_[2];
  const std::size_t nseg = segments_.size();

  // Candidate lists per block of B³ cells (B = coarse_block), by the cells' own test: for a
  // block with centre M and half-diagonal H, the segments with dist(M, s) ≤ Δ + 2H, Δ =
  // min_s dist(M, s). A cell C of the block (centre m, half-diagonal h) lies inside the
  // block's box, so |m − M| ≤ H − h, and
  //  - the segment s* nearest m is in the block's list:
  //      dist(M, s*) ≤ δ + |m − M| ≤ Δ + 2|m − M| ≤ Δ + 2H   (δ ≤ Δ + |m − M|);
  //  - so is every segment of C's list (dist(m, s) ≤ δ + 2h):
  //      dist(M, s) ≤ δ + 2h + |m − M| ≤ Δ + 2h + 2|m − M| ≤ Δ + 2H.
  // Scanning the block's list (increasing ids) therefore gives C the same distances, the
  // same δ and the same list as scanning every segment. Blocks on the far faces reach past
  // the grid; their boxes still contain their cells. The block bound carries a relative
  // slack far above rounding (it only lengthens a block's list).
  const int B = std::max(1, params.coarse_block);
  std::array<int, 3> bdims{};
  for (int a = 0; a < 3; ++a) bdims[a] = (dims_[a] + B - 1) / B;
  const std::size_t nblocks = static_cast<std::size_t>(bdims[0]) * bdims[1] * bdims[2];
  std::vector<std::size_t> block_begin(nblocks + 1, 0);
  std::vector<std::int32_t> block_segments;
  std::vector<double> d2(nseg);
  if (B > 1) {  // (B = 1: every cell scans every segment)
    const double block_half_diag = half_diag * B;
    for (int k = 0; k < bdims[2]; ++k)
      for (int j = 0; j < bdims[1]; ++j)
        for (int i = 0; i < bdims[0]; ++i) {
          const Eigen::Vector3d m = grid_origin_ + (cell_ * B) * Eigen::Vector3d(i + 0.5, j + 0.5, k + 0.5);
          double best = std::numeric_limits<double>::infinity();
          for (std::size_t s = 0; s < nseg; ++s) {
            double t;
            d2[s] = squared_distance(segments_[s], m, t);
            best = std::min(best, d2[s]);
          }
          const double bound = (std::sqrt(best) + 2.0 * block_half_diag) * (1.0 + 1e-6) + 1e-9 * cell_;
          const double bound2 = bound * bound;
          for (std::size_t s = 0; s < nseg; ++s)
            if (d2[s] <= bound2) block_segments.push_back(static_cast<std::int32_t>(s));
          const std::size_t b = static_cast<std::size_t>(i) + bdims[0] * (static_cast<std::size_t>(j) + bdims[1] * static_cast<std::size_t>(k));
          block_begin[b + 1] = block_segments.size();
        }
  }

  cell_begin_.assign(ncells + 1, 0);
  std::vector<std::int32_t> scan;  // the candidates of the cell's block
  std::vector<double> scan_d2;
  scan.reserve(nseg);
  scan_d2.reserve(nseg);
  for (int k = 0; k < dims_[2]; ++k)
    for (int j = 0; j < dims_[1]; ++j)
      for (int i = 0; i < dims_[0]; ++i) {
        scan.clear();
        if (B == 1) {
          for (std::size_t s = 0; s < nseg; ++s) scan.push_back(static_cast<std::int32_t>(s));
        } else {
          const std::size_t b = static_cast<std::size_t>(i / B) +
                                bdims[0] * (static_cast<std::size_t>(j / B) + bdims[1] * static_cast<std::size_t>(k / B));
          scan.assign(block_segments.begin() + static_cast<std::ptrdiff_t>(block_begin[b]),
                      block_segments.begin() + static_cast<std::ptrdiff_t>(block_begin[b + 1]));
        }
        const Eigen::Vector3d m = grid_origin_ + cell_ * Eigen::Vector3d(i + 0.5, j + 0.5, k + 0.5);
        double best = std::numeric_limits<double>::infinity();
        scan_d2.resize(scan.size());
        for (std::size_t q = 0; q < scan.size(); ++q) {
          double t;
          scan_d2[q] = squared_distance(segments_[static_cast<std::size_t>(scan[q])], m, t);
          best = std::min(best, scan_d2[q]);
        }
        // dist(m, s) ≤ δ + 2 h_C, with a relative slack for rounding (only grows the list).
        const double bound = (std::sqrt(best) + 2.0 * half_diag) * (1.0 + 1e-9) + 1e-12 * cell_;
        const double bound2 = bound * bound;
        for (std::size_t q = 0; q < scan.size(); ++q)
          if (scan_d2[q] <= bound2) cell_segments_.push_back(scan[q]);
        const std::size_t c = static_cast<std::size_t>(i) + dims_[0] * (static_cast<std::size_t>(j) + dims_[1] * static_cast<std::size_t>(k));
        if (cell_segments_.size() > std::numeric_limits<std::uint32_t>::max())
          throw InputError("CenterlineLookup: grid", "more than 2^32 candidate entries", "a coarser cell_size");
        cell_begin_[c + 1] = static_cast<std::uint32_t>(cell_segments_.size());
      }
}

double CenterlineLookup::mean_candidates() const {
  return static_cast<double>(cell_segments_.size()) / static_cast<double>(cell_begin_.size() - 1);
}

CenterlineLookup::Nearest CenterlineLookup::make_result(int segment_id, double t, double dist2,
                                                         const Eigen::Vector3d& /*x*/) const {
  const Segment& s = segments_[static_cast<std::size_t>(segment_id)];
  Nearest n;
  n.branch = s.branch;
  n.segment = s.index;
  n.t = t;
  n.point = s.a + t * s.ab;
  n.distance = std::sqrt(dist2);
  n.radius = (1.0 - t) * s.r0 + t * s.r1;
  n.curvature = (1.0 - t) * s.c0 + t * s.c1;
  n.tangent = s.tangent;
  return n;
}

CenterlineLookup::Nearest CenterlineLookup::nearest_brute_force(const Eigen::Vector3d& x) const {
  int best_id = 0;
  double best_t = 0.0;
  double best = std::numeric_limits<double>::infinity();
  const int n = static_cast<int>(segments_.size());
  for (int s = 0; s < n; ++s) {
    double t;
    const double d2 = squared_distance(segments_[static_cast<std::size_t>(s)], x, t);
    if (d2 < best) {  // strict: the lowest id wins a tie
      best = d2;
      best_id = s;
      best_t = t;
    }
  }
  return make_result(best_id, best_t, best, x);
}

CenterlineLookup::Nearest CenterlineLookup::nearest(const Eigen::Vector3d& x) const {
  const Eigen::Vector3d u = (x - grid_origin_) * inv_cell_;
  // NaN fails every comparison and falls through to the scan.
  if (!(u[0] >= 0.0 && u[1] >= 0.0 && u[2] >= 0.0 && u[0] < dims_[0] && u[1] < dims_[1] && u[2] < dims_[2]))
    return nearest_brute_force(x);
  const std::size_t c = static_cast<std::size_t>(u[0]) +
                        dims_[0] * (static_cast<std::size_t>(u[1]) + dims_[1] * static_cast<std::size_t>(u[2]));
  const std::uint32_t b = cell_begin_[c], e = cell_begin_[c + 1];
  int best_id = 0;
  double best_t = 0.0;
  double best = std::numeric_limits<double>::infinity();
  // Candidates are stored in increasing id, so the strict test keeps the lowest id of a tie.
  for (std::uint32_t k = b; k < e; ++k) {
    const std::int32_t s = cell_segments_[k];
    double t;
    const double d2 = squared_distance(segments_[static_cast<std::size_t>(s)], x, t);
    if (d2 < best) {
      best = d2;
      best_id = s;
      best_t = t;
    }
  }
  return make_result(best_id, best_t, best, x);
}

}  // namespace endo::anatomy
