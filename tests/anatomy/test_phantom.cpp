// Synthetic CTA phantoms: analytic ground truth, tissue levels, determinism,
// parameter validation (issue 2 item 2).
#include "engine/anatomy/phantom.h"

#include <cmath>
#include <map>
#include <memory>
#include <set>

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "engine/error.h"

namespace endo::anatomy {
namespace {

using Vec3 = Eigen::Vector3d;
constexpr double kMm = 1e-3;
constexpr double kPi = 3.14159265358979323846;

PhantomParams reduced(PhantomKind kind, double spacing_mm) {
  PhantomParams p;
  p.kind = kind;
  p.spacing = Vec3::Constant(spacing_mm * kMm);
  return cropped_phantom_params(p);
}

// One reduced phantom per kind, built once for the whole file.
const Phantom& phantom(PhantomKind kind) {
  static std::map<PhantomKind, std::unique_ptr<Phantom>> cache;
  auto& slot = cache[kind];
  if (!slot) slot = std::make_unique<Phantom>(make_phantom(reduced(kind, 1.0)));
  return *slot;
}

const CenterlineBranch& branch(const Phantom& ph, const std::string& name) {
  for (const auto& b : ph.truth_centerline.branches)
    if (b.name == name) return b;
  throw std::runtime_error("no branch " + name);
}

std::array<int, 3> nearest_voxel(const ImageGeometry& g, const Vec3& p) {
  const Vec3 c = g.physical_to_index(p);
  return {int(std::lround(c.x())), int(std::lround(c.y())), int(std::lround(c.z()))};
}

// VERIFICATION.md C: helix of radius a, pitch 2πb: κ = a/(a²+b²), τ = b/(a²+b²).
TEST(AnalyticCurve, HelixCurvatureAndTorsionKnownAnswer) {
  const double a = 10 * kMm, b = 5 * kMm, turns = 2.0, omega = 2 * kPi * turns;
  AnalyticCurve helix;
  helix.control_points = {Vec3::Zero(), Vec3(0, 0, b * omega)};
  CurveWiggle w;
  w.cos_amplitude = Vec3(a, 0, 0);
  w.sin_amplitude = Vec3(0, a, 0);
  w.omega = omega;
  helix.wiggles = {w};
  const auto pts = sample_curve(helix, 1 * kMm, 2 * kMm, 0.25 * kMm);
  const double L = omega * std::hypot(a, b);
  EXPECT_NEAR(pts.back().arclength, L, 1e-12 * L);
  EXPECT_NEAR(helix.arclength(1.0), L, 1e-12 * L);
  for (const auto& p : pts) {
    EXPECT_NEAR(p.curvature, 0.08 / kMm, 1e-9 * 0.08 / kMm);
    EXPECT_NEAR(p.torsion, 0.04 / kMm, 1e-9 * 0.04 / kMm);
    // the point sits at the arclength it claims: s = t·L with t = z / (bω)
    EXPECT_NEAR(p.position.z() / (b * omega) * L, p.arclength, 1e-9 * L);
    EXPECT_NEAR(p.radius, 1 * kMm + 1 * kMm * p.arclength / L, 1e-12);
  }
  // equal steps of ~0.25 mm with both ends exact
  EXPECT_NEAR(pts[1].arclength - pts[0].arclength, L / std::ceil(L / (0.25 * kMm)), 1e-15);
}

TEST(AnalyticCurve, StraightSegmentHasZeroCurvatureAndTorsion) {
  AnalyticCurve line;
  line.control_points = {Vec3(0, 0, 0), Vec3(1, 2, 2) * kMm, Vec3(2, 4, 4) * kMm};
  const auto pts = sample_curve(line, 1 * kMm, 1 * kMm, 0.1 * kMm);
  EXPECT_NEAR(pts.back().arclength, 6 * kMm, 1e-15);
  for (const auto& p : pts) {
    EXPECT_EQ(p.curvature, 0.0);
    EXPECT_EQ(p.torsion, 0.0);
  }
}

struct RadiusRange {
  const char* name;
  double lo_mm, hi_mm;
};

TEST(Phantom, RenalTruthRadiiAreAnatomical) {
  const Phantom& ph = phantom(PhantomKind::Renal);
  const std::vector<RadiusRange> ranges = {{"aorta", 10, 12},
                                           {"left_renal", 2.5, 3},
                                           {"right_renal", 2.5, 3},
                                           {"left_common_iliac", 4, 5},
                                           {"right_common_iliac", 4, 5}};
  ASSERT_EQ(ph.truth_centerline.branches.size(), ranges.size());
  for (const auto& r : ranges) {
    const auto& b = branch(ph, r.name);
    for (const auto& p : b.points) {
      EXPECT_GE(p.radius, r.lo_mm * kMm) << r.name;
      EXPECT_LE(p.radius, r.hi_mm * kMm) << r.name;
    }
  }
  // the aorta tapers distally: larger at its proximal (superior) cap
  const auto& ao = branch(ph, "aorta");
  EXPECT_GT(ao.points.back().radius, ao.points.front().radius);
  EXPECT_GT(ao.points.back().position.z(), ao.points.front().position.z() + 150 * kMm);
}

TEST(Phantom, ArchTruthRadiiAreAnatomical) {
  const Phantom& ph = phantom(PhantomKind::AorticArch);
  const std::vector<RadiusRange> ranges = {
      {"aorta", 12, 15}, {"brachiocephalic", 4, 7}, {"left_common_carotid", 4, 7}, {"left_subclavian", 4, 7}};
  ASSERT_EQ(ph.truth_centerline.branches.size(), ranges.size());
  for (const auto& r : ranges)
    for (const auto& p : branch(ph, r.name).points) {
      EXPECT_GE(p.radius, r.lo_mm * kMm) << r.name;
      EXPECT_LE(p.radius, r.hi_mm * kMm) << r.name;
    }
}

// The truth curvature and torsion are the analytic curve's; finite differences
// of the dense, arclength-uniform points must agree: κ = |r_ss|, τ = (r_s × r_ss)·r_sss / κ².
TEST(Phantom, TruthCurvatureAndTorsionMatchFiniteDifferences) {
  for (PhantomKind kind : {PhantomKind::Renal, PhantomKind::AorticArch}) {
    const Phantom& ph = phantom(kind);
    for (const auto& b : ph.truth_centerline.branches) {
      const auto& P = b.points;
      ASSERT_GT(P.size(), 10u);
      const double h = P[1].arclength - P[0].arclength;
      EXPECT_LE(h, 0.25 * kMm + 1e-12) << b.name;
      double kmax = 0;
      for (const auto& p : P) kmax = std::max(kmax, p.curvature);
      int checked_tau = 0;
      for (std::size_t i = 2; i + 2 < P.size(); ++i) {
        // chord = arc (1 − κ²h²/24): spacing is uniform in arclength
        const double chord = h * (1 - std::pow(P[i].curvature * h, 2) / 24);
        EXPECT_NEAR((P[i + 1].position - P[i].position).norm(), chord, 1e-7 * h) << b.name;
        const Vec3 d1 = (P[i + 1].position - P[i - 1].position) / (2 * h);
        const Vec3 d2 = (P[i + 1].position - 2 * P[i].position + P[i - 1].position) / (h * h);
        const Vec3 d3 = (P[i + 2].position - 2 * P[i + 1].position + 2 * P[i - 1].position - P[i - 2].position) / (2 * h * h * h);
        const double kappa = d2.norm();
        EXPECT_NEAR(kappa, P[i].curvature, 1e-3 * std::max(P[i].curvature, 0.05 * kmax)) << b.name << " point " << i;
        if (P[i].curvature > 0.2 * kmax) {
          const double tau = d1.cross(d2).dot(d3) / (kappa * kappa);
          EXPECT_NEAR(tau, P[i].torsion, 1e-2 * std::max(std::abs(P[i].torsion), P[i].curvature)) << b.name << " point " << i;
          ++checked_tau;
        }
      }
      EXPECT_GT(checked_tau, 0) << b.name;
    }
  }
}

TEST(Phantom, BranchesAreConnectedAndTubesRegular) {
  for (PhantomKind kind : {PhantomKind::Renal, PhantomKind::AorticArch}) {
    const Phantom& ph = phantom(kind);
    const auto& br = ph.truth_centerline.branches;
    EXPECT_EQ(br[0].parent, -1);
    for (std::size_t k = 1; k < br.size(); ++k) {
      ASSERT_GE(br[k].parent, 0);
      ASSERT_LT(br[k].parent, int(k));
      const auto& parent = br[std::size_t(br[k].parent)];
      ASSERT_GE(br[k].parent_point, 0);
      ASSERT_LT(br[k].parent_point, int(parent.points.size()));
      // the child starts exactly at its parent's point
      EXPECT_LT((br[k].points.front().position - parent.points[std::size_t(br[k].parent_point)].position).norm(), 1e-12);
    }
    for (const auto& b : br)
      for (const auto& p : b.points) EXPECT_LT(p.curvature * p.radius, 0.9) << b.name;
    EXPECT_GE(ph.lumen_to_bone_gap, 3 * kMm);
  }
}

TEST(Phantom, EveryTruthCenterlinePointIsInsideTheTruthMask) {
  for (PhantomKind kind : {PhantomKind::Renal, PhantomKind::AorticArch}) {
    const Phantom& ph = phantom(kind);
    const auto& g = ph.truth_mask.geometry;
    for (const auto& b : ph.truth_centerline.branches)
      for (const auto& p : b.points) {
        const auto v = nearest_voxel(g, p.position);
        ASSERT_TRUE(g.contains(v[0], v[1], v[2])) << b.name;
        EXPECT_EQ(ph.truth_mask.at(v[0], v[1], v[2]), 1) << b.name << " at s = " << p.arclength;
      }
    for (const auto& [name, s] : ph.seeds) {
      const auto v = nearest_voxel(g, s);
      EXPECT_EQ(ph.truth_mask.at(v[0], v[1], v[2]), 1) << name;
    }
  }
}

TEST(Phantom, LumenIsClosedInsideTheVolume) {
  for (PhantomKind kind : {PhantomKind::Renal, PhantomKind::AorticArch}) {
    const Phantom& ph = phantom(kind);
    const auto& g = ph.truth_mask.geometry;
    std::size_t on_border = 0;
    for (int k = 0; k < g.size[2]; ++k)
      for (int j = 0; j < g.size[1]; ++j)
        for (int i = 0; i < g.size[0]; ++i)
          if ((i == 0 || j == 0 || k == 0 || i == g.size[0] - 1 || j == g.size[1] - 1 || k == g.size[2] - 1) &&
              ph.truth_mask.at(i, j, k))
            ++on_border;
    EXPECT_EQ(on_border, 0u);
  }
}

TEST(Phantom, EntryIsTheRootStartPointingIntoTheVessel) {
  {
    const Phantom& ph = phantom(PhantomKind::Renal);
    const auto& root = ph.truth_centerline.branches[0];
    EXPECT_EQ(root.name, "right_common_iliac");
    EXPECT_LT((ph.entry_point - root.points.front().position).norm(), 1e-15);
    EXPECT_NEAR(ph.entry_direction.norm(), 1.0, 1e-12);
    EXPECT_GT(ph.entry_direction.z(), 0.5);  // up into the iliac (S is +z)
    EXPECT_LT(ph.entry_point.x(), 0.0);      // patient's right is −x in LPS
    const Vec3 tangent = (root.points[8].position - root.points[0].position).normalized();
    EXPECT_GT(tangent.dot(ph.entry_direction), 0.999);
  }
  {
    const Phantom& ph = phantom(PhantomKind::AorticArch);
    EXPECT_GT(ph.entry_direction.z(), 0.9);  // up the descending aorta
    std::set<std::string> names;
    for (const auto& [n, p] : ph.targets) names.insert(n);
    EXPECT_TRUE(names.count("left_subclavian") && names.count("brachiocephalic") && names.count("left_common_carotid"));
  }
}

TEST(Phantom, LumenVoxelsNearTheCenterlineHaveLumenHU) {
  for (PhantomKind kind : {PhantomKind::Renal, PhantomKind::AorticArch}) {
    const Phantom& ph = phantom(kind);
    const auto& g = ph.volume.geometry;
    const double sigma = 15.0;
    std::set<std::size_t> seen;
    double sum = 0, sum2 = 0;
    for (const auto& b : ph.truth_centerline.branches)
      for (std::size_t q = 0; q < b.points.size(); q += 8) {
        const auto& p = b.points[q];
        const Vec3 c = g.physical_to_index(p.position);
        const int r = int(std::ceil(p.radius / g.spacing.minCoeff()));
        for (int dk = -r; dk <= r; ++dk)
          for (int dj = -r; dj <= r; ++dj)
            for (int di = -r; di <= r; ++di) {
              const int i = int(std::lround(c.x())) + di, j = int(std::lround(c.y())) + dj, k = int(std::lround(c.z())) + dk;
              if (!g.contains(i, j, k)) continue;
              const Vec3 x = g.index_to_physical(Vec3(i, j, k));
              // the whole voxel is inside the ball of this point
              if ((x - p.position).norm() > p.radius - g.spacing.norm()) continue;
              if (!seen.insert(g.linear_index(i, j, k)).second) continue;
              const double v = ph.volume.at(i, j, k);
              sum += v;
              sum2 += v * v;
            }
      }
    const double N = double(seen.size());
    ASSERT_GT(N, 1000);
    const double mean = sum / N, sd = std::sqrt(sum2 / N - mean * mean);
    EXPECT_NEAR(mean, 350.0, 5 * sigma / std::sqrt(N));
    EXPECT_NEAR(sd, sigma, 0.1 * sigma);
  }
}

// Noise-free levels on a coarse whole-body grid: voxels whose sub-samples are
// all one tissue have exactly its level; cancellous/cortical bone ≥ 700 HU.
TEST(Phantom, PureVoxelsHaveExactTissueLevelsWithoutNoise) {
  for (PhantomKind kind : {PhantomKind::Renal, PhantomKind::AorticArch}) {
    PhantomParams p;
    p.kind = kind;
    p.spacing = Vec3(4, 4, 4) * kMm;
    p.size = {88, 88, 70};
    p.noise_sigma_hu = 0;
    const Phantom ph = make_phantom(p);
    const auto& g = ph.volume.geometry;
    const PhantomLevels L;
    std::map<Tissue, int> pure;
    // lumen bounds grown by a voxel diagonal: outside it no sub-sample is in the lumen
    Vec3 lo = Vec3::Constant(1e9), hi = -lo;
    for (const auto& b : ph.truth_centerline.branches)
      for (const auto& q : b.points) {
        lo = lo.cwiseMin(q.position - Vec3::Constant(q.radius + g.spacing.norm()));
        hi = hi.cwiseMax(q.position + Vec3::Constant(q.radius + g.spacing.norm()));
      }
    for (int k = 0; k < g.size[2]; ++k)
      for (int j = 0; j < g.size[1]; ++j)
        for (int i = 0; i < g.size[0]; ++i) {
          const Vec3 x = g.index_to_physical(Vec3(i, j, k));
          Tissue t0 = phantom_background_tissue(kind, x);
          bool uniform = true;
          for (int c = 0; c < 27 && uniform; ++c) {
            const Vec3 off((c % 3 - 1) / 3.0, (c / 3 % 3 - 1) / 3.0, (c / 9 - 1) / 3.0);
            uniform = phantom_background_tissue(kind, x + off.cwiseProduct(g.spacing)) == t0;
          }
          if (!uniform) continue;
          // bone is ≥ 3 mm from the lumen; other tissues must be clear of it
          if (t0 != Tissue::Cancellous && t0 != Tissue::Cortical && (x.array() > lo.array()).all() &&
              (x.array() < hi.array()).all())
            continue;
          ++pure[t0];
          const double expect = t0 == Tissue::Air ? L.air_hu : t0 == Tissue::Fat ? L.fat_hu
                              : t0 == Tissue::SoftTissue ? L.soft_tissue_hu : t0 == Tissue::Disc ? L.disc_hu
                              : t0 == Tissue::Cancellous ? L.cancellous_hu : L.cortical_hu;
          ASSERT_NEAR(ph.volume.at(i, j, k), expect, 1e-3) << "tissue " << int(t0) << " at voxel " << i << "," << j << "," << k;
          if (t0 == Tissue::Cancellous || t0 == Tissue::Cortical) {
            ASSERT_GE(ph.volume.at(i, j, k), 700.0f);
          }
        }
    EXPECT_GT(pure[Tissue::Air], 100);
    EXPECT_GT(pure[Tissue::Fat], 100);
    EXPECT_GT(pure[Tissue::SoftTissue], 1000);
    EXPECT_GT(pure[Tissue::Cancellous], 20);
    EXPECT_GT(pure[Tissue::Disc], 5);
  }
}

TEST(Phantom, BoneVoxelsAreAtLeast700HU) {
  const Phantom& ph = phantom(PhantomKind::Renal);
  const auto& g = ph.volume.geometry;
  double sum = 0;
  int n = 0;
  float lowest = 1e9f;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i) {
        const Vec3 x = g.index_to_physical(Vec3(i, j, k));
        bool bone = true;
        for (int c = 0; c < 8 && bone; ++c) {
          const Vec3 off((c & 1) ? 0.5 : -0.5, (c & 2) ? 0.5 : -0.5, (c & 4) ? 0.5 : -0.5);
          const Tissue t = phantom_background_tissue(PhantomKind::Renal, x + off.cwiseProduct(g.spacing));
          bone = t == Tissue::Cancellous;
        }
        if (!bone) continue;
        sum += ph.volume.at(i, j, k);
        lowest = std::min(lowest, ph.volume.at(i, j, k));
        ++n;
      }
  ASSERT_GT(n, 1000);
  EXPECT_NEAR(sum / n, 700.0, 5 * 15.0 / std::sqrt(n));
  EXPECT_GT(lowest, 700.0f - 6 * 15.0f);  // Gaussian tails only
}

TEST(Phantom, SameSeedIsBitIdenticalAndAnotherSeedChangesOnlyTheNoise) {
  PhantomParams p = reduced(PhantomKind::Renal, 2.0);
  const Phantom a = make_phantom(p);
  p.threads = 1;
  const Phantom b = make_phantom(p);  // other thread count, same voxels
  EXPECT_EQ(a.volume.voxels, b.volume.voxels);
  EXPECT_EQ(a.truth_mask.voxels, b.truth_mask.voxels);
  p.seed = 2;
  const Phantom c = make_phantom(p);
  EXPECT_EQ(a.truth_mask.voxels, c.truth_mask.voxels);
  std::size_t differ = 0;
  double sum2 = 0;
  for (std::size_t v = 0; v < a.volume.voxels.size(); ++v) {
    const double d = double(a.volume.voxels[v]) - double(c.volume.voxels[v]);
    differ += d != 0;
    sum2 += d * d;
  }
  EXPECT_GT(differ, a.volume.voxels.size() * 99 / 100);
  // difference of two independent N(0, σ²) draws has standard deviation σ√2
  EXPECT_NEAR(std::sqrt(sum2 / double(a.volume.voxels.size())), 15.0 * std::sqrt(2.0), 0.3);
}

TEST(Phantom, InvalidParamsAreRejectedNamingTheField) {
  auto where_of = [](PhantomParams p) -> std::string {
    try {
      make_phantom(p);
    } catch (const InputError& e) {
      return e.where();
    }
    return "(accepted)";
  };
  const PhantomParams good = reduced(PhantomKind::Renal, 2.0);
  PhantomParams p = good;
  p.spacing.x() = -1e-3;
  EXPECT_EQ(where_of(p), "PhantomParams.spacing");
  p = good;
  p.spacing.z() = std::nan("");
  EXPECT_EQ(where_of(p), "PhantomParams.spacing");
  p = good;
  p.size[2] = good.size[2] / 2;
  EXPECT_EQ(where_of(p), "PhantomParams.size");
  p = good;
  p.fov_center.x() += 30 * kMm;  // shifted: the anatomy falls off the side
  EXPECT_EQ(where_of(p), "PhantomParams.size");
  p = good;
  p.size[0] = 0;
  EXPECT_EQ(where_of(p), "PhantomParams.size");
  p = good;
  p.noise_sigma_hu = -1;
  EXPECT_EQ(where_of(p), "PhantomParams.noise_sigma_hu");
  p = good;
  p.tortuosity = std::nan("");
  EXPECT_EQ(where_of(p), "PhantomParams.tortuosity");
  p = good;
  p.supersampling = 0;
  EXPECT_EQ(where_of(p), "PhantomParams.supersampling");
  p = good;
  p.fov_center.y() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(where_of(p), "PhantomParams.fov_center");
  p = good;
  p.levels.lumen_hu = std::nan("");
  EXPECT_EQ(where_of(p), "PhantomParams.levels");
  // the message says what the grid must be
  p = good;
  p.size[2] = 20;
  try {
    make_phantom(p);
    FAIL() << "accepted a grid too small";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("size[2] = 20"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("size[2] ≥"), std::string::npos) << e.what();
  }
  EXPECT_EQ(where_of(good), "(accepted)");
}

TEST(Phantom, TortuosityScalesTheWiggles) {
  PhantomParams p = reduced(PhantomKind::Renal, 2.0);
  p.tortuosity = 0.0;
  p = cropped_phantom_params(p);
  const Phantom straight = make_phantom(p);
  p.tortuosity = 2.0;
  p = cropped_phantom_params(p);
  const Phantom wiggly = make_phantom(p);
  // the aorta's control polygon is nearly straight: its length grows with the wiggles
  const double l0 = branch(straight, "aorta").points.back().arclength;
  const double l2 = branch(wiggly, "aorta").points.back().arclength;
  EXPECT_GT(l2, l0 * 1.001);
  // ends are fixed by the control points whatever the tortuosity
  EXPECT_LT((branch(straight, "aorta").points.back().position - branch(wiggly, "aorta").points.back().position).norm(), 1e-12);
  EXPECT_GE(wiggly.lumen_to_bone_gap, 3 * kMm);
}

}  // namespace
}  // namespace endo::anatomy
