// Issue 2 acceptance: centerline of each phantom's truth segmentation, from the
// phantom's entry point, against the phantom's analytic centerline — every true
// branch found, centerline within 0.5 voxel of the truth, radii within 5 %.
//
// Excluded, as the truth itself documents: the junction zones (within the
// parent's radius plus twice the child's radius of a child's start: the true
// child curve starts on the parent's axis inside the parent's lumen, where the
// medial axis of the union cannot follow it and the union's inscribed radius is
// the parent's), and the last 1.5 radii before a capped end (the extracted
// medial axis ends where the inscribed ball meets the hemispherical cap, about
// half a radius before the cap's centre) and the first 2 radii of an extracted
// branch near its ends.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "engine/anatomy/centerline.h"
#include "engine/anatomy/centerline_lookup.h"
#include "engine/anatomy/phantom.h"

namespace endo::anatomy {
namespace {

using V = Eigen::Vector3d;

struct Zone {
  V centre;
  double radius;
};

void check_phantom(PhantomKind kind) {
  PhantomParams p;
  p.kind = kind;
  p.spacing = V::Constant(1e-3);  // reduced size: 1 mm voxels
  p.supersampling = 1;            // only the truth mask is used
  p.noise_sigma_hu = 0.0;
  p = cropped_phantom_params(p);
  const Phantom ph = make_phantom(p);
  const double h = p.spacing.maxCoeff();
  const CenterlineGraph& truth = ph.truth_centerline;
  const CenterlineGraph g = extract_centerline(ph.truth_mask, ph.entry_point);

  // Topology: every true branch, plus one extra piece of a parent for every
  // child that leaves it before its end (our branches end at junctions).
  std::size_t splits = 0;
  std::vector<Zone> junctions;
  for (const auto& b : truth.branches)
    if (b.parent >= 0) {
      const auto& par = truth.branches[static_cast<std::size_t>(b.parent)];
      if (b.parent_point != static_cast<int>(par.points.size()) - 1) ++splits;
      const auto& jp = par.points[static_cast<std::size_t>(b.parent_point)];
      junctions.push_back({jp.position, jp.radius + 2.0 * b.points.front().radius});
    }
  EXPECT_EQ(g.branches.size(), truth.branches.size() + splits) << phantom_kind_name(kind);
  EXPECT_EQ(g.branches[0].parent, -1);
  EXPECT_LT((g.branches[0].points.front().position - ph.entry_point).norm(), 0.5 * h);
  for (std::size_t b = 1; b < g.branches.size(); ++b) {
    const int par = g.branches[b].parent;
    ASSERT_GE(par, 0);
    ASSERT_LT(par, static_cast<int>(b));
    EXPECT_EQ(g.branches[b].parent_point, static_cast<int>(g.branches[static_cast<std::size_t>(par)].points.size()) - 1);
  }
  auto in_junction = [&](const V& x) {
    for (const Zone& z : junctions)
      if ((x - z.centre).norm() < z.radius) return true;
    return false;
  };

  // Every true branch found: its points lie within 0.5 voxel of the extraction.
  const CenterlineLookup extracted(g);
  for (const auto& b : truth.branches) {
    const double L = b.points.back().arclength;
    int checked = 0;
    double worst = 0.0;
    for (const auto& q : b.points) {
      if (q.arclength > L - 1.5 * q.radius || in_junction(q.position)) continue;
      worst = std::max(worst, extracted.nearest(q.position).distance);
      ++checked;
    }
    EXPECT_GE(checked, static_cast<int>(b.points.size()) / 4) << b.name;  // short arch branches lose ~70 % to the junction zone
    EXPECT_LE(worst, 0.5 * h) << phantom_kind_name(kind) << " true branch " << b.name << " not found";
    std::printf("%s %s: truth within %.3f voxel of the extraction\n", phantom_kind_name(kind), b.name.c_str(), worst / h);
  }
  // The extracted centerline lies within 0.5 voxel of the truth; radii within 5 %.
  const CenterlineLookup truth_lookup(truth);
  for (std::size_t bi = 0; bi < g.branches.size(); ++bi) {
    const auto& b = g.branches[bi];
    const double L = b.points.back().arclength;
    double worst = 0.0, worst_r = 0.0;
    for (const auto& q : b.points) {
      if (q.arclength < 2.0 * q.radius || q.arclength > L - 2.0 * q.radius || in_junction(q.position)) continue;
      const auto t = truth_lookup.nearest(q.position);
      worst = std::max(worst, t.distance);
      worst_r = std::max(worst_r, std::abs(q.radius - t.radius) / t.radius);
    }
    EXPECT_LE(worst, 0.5 * h) << phantom_kind_name(kind) << " extracted branch " << bi;
    EXPECT_LE(worst_r, 0.05) << phantom_kind_name(kind) << " extracted branch " << bi;
    std::printf("%s extracted branch %zu: %.3f voxel from the truth, radius within %.2f %%\n", phantom_kind_name(kind), bi,
                worst / h, 100.0 * worst_r);
  }
}

TEST(PhantomCenterline, Renal) { check_phantom(PhantomKind::Renal); }
TEST(PhantomCenterline, AorticArch) { check_phantom(PhantomKind::AorticArch); }

}  // namespace
}  // namespace endo::anatomy
