// The vessel centerline as a graph of branches (seed 0 II.B).
//
// Used both for the phantom generator's ground truth and for the centerline
// extracted from a segmentation or a surface. Units: metres, 1/m.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace endo::anatomy {

struct CenterlinePoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // m
  double radius = 0.0;     // maximal inscribed radius r_p, m
  double curvature = 0.0;  // c_p, 1/m
  double torsion = 0.0;    // 1/m
  double arclength = 0.0;  // m from the start of its branch
};

struct CenterlineBranch {
  std::string name;                     // "aorta", "left_renal", …; may be empty when extracted
  std::vector<CenterlinePoint> points;  // ordered proximal (towards the entry) to distal
  int parent = -1;                      // branch it leaves; -1 for a root (it starts at the entry)
  int parent_point = -1;                // index of the point on the parent where it leaves
};

struct CenterlineGraph {
  std::vector<CenterlineBranch> branches;
};

}  // namespace endo::anatomy
