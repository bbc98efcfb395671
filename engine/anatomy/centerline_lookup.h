// Nearest centerline point for the 1 ms step (seed 0 II.B: p, r_p, c_p, d).
//
// Built once from a CenterlineGraph: every pair of consecutive points of a
// branch is a segment (a one-point branch is a degenerate segment). nearest(x)
// returns the exact nearest point over ALL segments (ties broken by the lowest
// global segment id, so the answer equals a brute-force scan bit for bit),
// accelerated by a uniform grid of candidate lists:
//
//   For a cell C with centre m and half-diagonal h_C, let δ = min_s dist(m, s).
//   For any x in C the nearest distance is ≤ |x − m| + δ ≤ δ + h_C, and a
//   segment s can only be nearest if dist(x, s) ≤ δ + h_C, which needs
//   dist(m, s) ≤ δ + 2 h_C (triangle inequality). The cell stores exactly the
//   segments passing this conservative test, so one cell's list is complete.
//   The construction scans a block's list for each of its cells instead of
//   every segment (CenterlineLookupParams::coarse_block; the same lists).
//
// A query outside the grid (which covers the centerline's bounds grown by twice
// the largest radius) scans all segments. nearest() allocates nothing, does
// not throw and is deterministic.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "engine/anatomy/centerline_graph.h"

namespace endo::anatomy {

struct CenterlineLookupParams {
  // Grid cell edge, m; 0 picks max(2 × mean segment length, the edge that
  // gives at most max_cells cells).
  double cell_size = 0.0;
  int max_cells = 1 << 17;
  // Grid margin beyond the centerline bounds as a multiple of the largest radius.
  double margin_radii = 2.0;
  // Construction only: blocks of coarse_block³ cells first get a candidate
  // list by the same test (block centre, block half-diagonal), and each cell
  // of a block scans only its block's list (the lists are then the same as a
  // scan of every segment; see the .cpp). 1 scans every segment per cell.
  int coarse_block = 4;
};

class CenterlineLookup {
 public:
  struct Nearest {
    int branch = -1;
    int segment = -1;  // index i of the segment from point i to point i + 1 of the branch
    double t = 0.0;    // parameter along the segment in [0, 1]
    Eigen::Vector3d point = Eigen::Vector3d::Zero();    // projected point p, m
    double distance = 0.0;                              // d = |x − p|, m
    double radius = 0.0;                                // r_p, linear in t
    double curvature = 0.0;                             // c_p, 1/m, linear in t
    Eigen::Vector3d tangent = Eigen::Vector3d::UnitZ();  // unit segment direction (proximal → distal)
  };

  // Throws endo::InputError for a graph without points or with non-finite positions.
  explicit CenterlineLookup(const CenterlineGraph& graph, const CenterlineLookupParams& params = {});

  Nearest nearest(const Eigen::Vector3d& x) const;
  // The same answer by scanning every segment (for tests and far-away queries).
  Nearest nearest_brute_force(const Eigen::Vector3d& x) const;

  std::size_t segment_count() const { return segments_.size(); }
  // Mean candidate-list length over the grid cells (a cost indicator).
  double mean_candidates() const;

 private:
  struct Segment {
    Eigen::Vector3d a;
    Eigen::Vector3d ab;   // b − a
    double inv_len2;      // 1/|ab|², 0 for a degenerate segment
    double r0, r1, c0, c1;
    Eigen::Vector3d tangent;
    int branch, index;
  };
  // Squared distance from x to segment s and its parameter.
  static double squared_distance(const Segment& s, const Eigen::Vector3d& x, double& t);
  Nearest make_result(int segment_id, double t, double dist2, const Eigen::Vector3d& x) const;

  std::vector<Segment> segments_;
  Eigen::Vector3d grid_origin_ = Eigen::Vector3d::Zero();  // corner of cell (0,0,0)
  double cell_ = 1.0;
  double inv_cell_ = 1.0;
  std::array<int, 3> dims_{0, 0, 0};
  std::vector<std::uint32_t> cell_begin_;   // CSR offsets, dims product + 1
  std::vector<std::int32_t> cell_segments_;  // candidate segment ids
};

}  // namespace endo::anatomy
