// Seeded region growing (seed 0 II.A) on the phantoms and on synthetic volumes
// with known answers.
#include "engine/anatomy/segmentation.h"

#include <cmath>

#include <gtest/gtest.h>

#include "engine/anatomy/phantom.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

using Vec3 = Eigen::Vector3d;
constexpr double kMm = 1e-3;

Volume make_volume(int n, float fill) {
  Volume v;
  v.geometry.size = {n, n, n};
  v.geometry.spacing = Vec3::Constant(1 * kMm);
  v.geometry.origin = Vec3::Zero();
  v.voxels.assign(v.geometry.voxel_count(), fill);
  return v;
}

std::size_t count(const Mask& m) {
  std::size_t c = 0;
  for (auto v : m.voxels) c += v != 0;
  return c;
}

// The window from the phantom's own levels: halfway between soft tissue and
// lumen (the partial-volume 50 % iso-level), and halfway between lumen and
// cancellous bone.
SegmentationParams window_for(const Phantom& ph, const PhantomLevels& L) {
  SegmentationParams s;
  for (const auto& [name, p] : ph.seeds) s.seeds.push_back(p);
  s.lower_hu = float(0.5 * (L.lumen_hu + L.soft_tissue_hu));
  s.upper_hu = float(0.5 * (L.lumen_hu + L.cancellous_hu));
  return s;
}

class PhantomSegmentation : public ::testing::TestWithParam<PhantomKind> {};

// Issue 2 acceptance: Dice ≥ 0.95 against the analytic truth mask.
TEST_P(PhantomSegmentation, DiceAgainstTruthIsAtLeast095) {
  PhantomParams p;
  p.kind = GetParam();
  p.spacing = Vec3::Constant(1 * kMm);
  p = cropped_phantom_params(p);
  const Phantom ph = make_phantom(p);
  const SegmentationParams s = window_for(ph, p.levels);
  SegmentationReport rep;
  const Mask m = segment_region_growing(ph.volume, s, &rep);
  const double d = dice(m, ph.truth_mask);
  EXPECT_GE(d, 0.95) << phantom_kind_name(p.kind);
  RecordProperty("dice", std::to_string(d));
  EXPECT_EQ(rep.components_reached, 1);  // every branch is one connected lumen
  EXPECT_EQ(rep.voxel_count, count(m));
  EXPECT_EQ(rep.voxel_count, rep.grown_voxels + rep.hole_voxels);
  EXPECT_NEAR(rep.volume_m3, double(rep.voxel_count) * 1e-9, 1e-15);
  EXPECT_LT(rep.volume_fraction, 0.1);
  // the truth lies inside the reported bounding box
  const auto& g = ph.truth_mask.geometry;
  for (int k = 0; k < g.size[2]; ++k)
    for (int j = 0; j < g.size[1]; ++j)
      for (int i = 0; i < g.size[0]; ++i)
        if (m.at(i, j, k)) {
          ASSERT_TRUE(i >= rep.bbox_min[0] && j >= rep.bbox_min[1] && k >= rep.bbox_min[2]);
          ASSERT_TRUE(i <= rep.bbox_max[0] && j <= rep.bbox_max[1] && k <= rep.bbox_max[2]);
        }
}

INSTANTIATE_TEST_SUITE_P(BothPhantoms, PhantomSegmentation,
                         ::testing::Values(PhantomKind::Renal, PhantomKind::AorticArch),
                         [](const auto& info) { return std::string(phantom_kind_name(info.param)); });

TEST(Segmentation, SeedInSoftTissueIsRejectedNamingTheSeed) {
  PhantomParams p;
  p.spacing = Vec3::Constant(2 * kMm);
  p = cropped_phantom_params(p);
  const Phantom ph = make_phantom(p);
  SegmentationParams s = window_for(ph, p.levels);
  // 25 mm anterior of the aortic seed: soft tissue in front of the aorta
  Vec3 soft = ph.seeds[1].second + Vec3(0, -25 * kMm, 0);
  ASSERT_EQ(ph.seeds[1].first, "aorta");
  soft.y() = std::max(soft.y(), ph.volume.geometry.origin.y() + 1 * kMm);
  ASSERT_EQ(phantom_background_tissue(p.kind, soft), Tissue::SoftTissue);
  s.seeds = {ph.seeds[0].second, ph.seeds[1].second, soft};
  try {
    segment_region_growing(ph.volume, s);
    FAIL() << "a seed in soft tissue was accepted";
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_EQ(e.where(), "SegmentationParams.seeds[2]");
    EXPECT_NE(msg.find("seed 2 at ("), std::string::npos) << msg;
    EXPECT_NE(msg.find(") mm has "), std::string::npos) << msg;
    EXPECT_NE(msg.find("outside the window [195, 525] HU"), std::string::npos) << msg;
    EXPECT_NE(msg.find("not in a contrast-filled vessel"), std::string::npos) << msg;
  }
  s.seeds = {Vec3(1, 1, 1)};  // a metre away
  try {
    segment_region_growing(ph.volume, s);
    FAIL() << "a seed outside the volume was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "SegmentationParams.seeds[0]");
    EXPECT_NE(std::string(e.what()).find("outside the volume"), std::string::npos) << e.what();
  }
}

TEST(Segmentation, EnclosedHoleIsFilledAndAnOpenCavityIsNot) {
  // Sphere of radius 7 voxels at 350 HU around (10,10,10) with a cavity of
  // radius 3 at 40 HU: the cavity is a hole.
  Volume v = make_volume(21, 40.0f);
  std::size_t sphere = 0, cavity = 0;
  for (int k = 0; k < 21; ++k)
    for (int j = 0; j < 21; ++j)
      for (int i = 0; i < 21; ++i) {
        const double r2 = (i - 10) * (i - 10) + (j - 10) * (j - 10) + (k - 10) * (k - 10);
        if (r2 <= 49) {
          ++sphere;
          if (r2 <= 9) ++cavity;
          else v.at(i, j, k) = 350.0f;
        }
      }
  SegmentationParams s;
  s.seeds = {Vec3(10, 10, 16) * kMm};
  s.lower_hu = 195;
  s.upper_hu = 525;
  SegmentationReport rep;
  Mask m = segment_region_growing(v, s, &rep);
  EXPECT_EQ(count(m), sphere);
  EXPECT_EQ(rep.holes_filled, 1u);
  EXPECT_EQ(rep.hole_voxels, cavity);
  EXPECT_EQ(m.at(10, 10, 10), 1);
  s.fill_holes = false;
  m = segment_region_growing(v, s, &rep);
  EXPECT_EQ(count(m), sphere - cavity);
  EXPECT_EQ(m.at(10, 10, 10), 0);
  // a straight channel of background from the cavity to the outside: not a hole
  for (int k = 10; k < 21; ++k) v.at(10, 10, k) = 40.0f;
  s.fill_holes = true;
  s.seeds = {Vec3(10, 16, 10) * kMm};
  m = segment_region_growing(v, s, &rep);
  EXPECT_EQ(rep.holes_filled, 0u);
  EXPECT_EQ(m.at(10, 10, 10), 0);
}

TEST(Segmentation, FillMaskHolesFillsAHollowBoxAndCountsItsComponents) {
  // Two hollow cubes (outer 5³, inner 3³ cavity each) touching the volume border
  // on one side: their cavities are holes; the space between them is not.
  Mask m;
  m.geometry.size = {12, 7, 7};
  m.voxels.assign(m.geometry.voxel_count(), 0);
  for (int c = 0; c < 2; ++c)
    for (int k = 1; k <= 5; ++k)
      for (int j = 0; j <= 4; ++j)
        for (int i = 1 + 6 * c; i <= 5 + 6 * c; ++i) m.at(i, j, k) = 1;
  for (int c = 0; c < 2; ++c)
    for (int k = 2; k <= 4; ++k)
      for (int j = 1; j <= 3; ++j)
        for (int i = 2 + 6 * c; i <= 4 + 6 * c; ++i) m.at(i, j, k) = 0;
  const auto [components, voxels] = fill_mask_holes(m, 26);
  EXPECT_EQ(components, 2u);
  EXPECT_EQ(voxels, 2u * 27u);
  EXPECT_EQ(count(m), 2u * 125u);
}

TEST(Segmentation, ConnectivityOnDiagonalChains) {
  // body diagonal (t,t,t): only 26-connected; face diagonal (t,t,0): 18- and 26-connected
  Volume body = make_volume(12, 0.0f), face = make_volume(12, 0.0f);
  for (int t = 0; t < 10; ++t) {
    body.at(t + 1, t + 1, t + 1) = 350.0f;
    face.at(t + 1, t + 1, 5) = 350.0f;
  }
  SegmentationParams s;
  s.seeds = {Vec3(1, 1, 1) * kMm};
  s.lower_hu = 195;
  s.upper_hu = 525;
  s.fill_holes = false;
  s.max_volume_fraction = 1.0;
  const int expect_body[3] = {1, 1, 10}, expect_face[3] = {1, 10, 10};
  const int conn[3] = {6, 18, 26};
  for (int c = 0; c < 3; ++c) {
    s.connectivity = conn[c];
    s.seeds = {Vec3(1, 1, 1) * kMm};
    EXPECT_EQ(count(segment_region_growing(body, s)), std::size_t(expect_body[c])) << conn[c];
    s.seeds = {Vec3(1, 1, 5) * kMm};
    EXPECT_EQ(count(segment_region_growing(face, s)), std::size_t(expect_face[c])) << conn[c];
  }
  // two seeds on two disconnected chains: two components
  s.connectivity = 6;
  s.seeds = {Vec3(1, 1, 1) * kMm, Vec3(2, 2, 2) * kMm, Vec3(1, 1, 1) * kMm};
  SegmentationReport rep;
  EXPECT_EQ(count(segment_region_growing(body, s, &rep)), 2u);
  EXPECT_EQ(rep.components_reached, 2);
}

TEST(Segmentation, LeakIsReportedAndThrown) {
  Volume v = make_volume(16, 40.0f);
  SegmentationParams s;
  s.seeds = {Vec3(8, 8, 8) * kMm};
  s.lower_hu = -1100;
  s.upper_hu = 2000;  // everything is "lumen"
  s.max_volume_fraction = 0.25;
  SegmentationReport rep;
  try {
    segment_region_growing(v, s, &rep);
    FAIL() << "a leak was returned";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("leaked"), std::string::npos) << e.what();
  }
  EXPECT_GT(rep.volume_fraction, 0.25);
  EXPECT_LT(rep.volume_fraction, 0.26);
  s.max_volume_fraction = 1.0;
  EXPECT_EQ(count(segment_region_growing(v, s, &rep)), v.voxels.size());
  EXPECT_DOUBLE_EQ(rep.volume_fraction, 1.0);
}

TEST(Segmentation, BadParametersAreRejected) {
  Volume v = make_volume(8, 350.0f);
  SegmentationParams s;
  s.seeds = {Vec3(4, 4, 4) * kMm};
  s.max_volume_fraction = 1.0;
  auto where_of = [&](SegmentationParams p) -> std::string {
    try {
      segment_region_growing(v, p);
    } catch (const InputError& e) {
      return e.where();
    }
    return "(accepted)";
  };
  EXPECT_EQ(where_of(s), "(accepted)");
  SegmentationParams p = s;
  p.connectivity = 8;
  EXPECT_EQ(where_of(p), "SegmentationParams.connectivity");
  p = s;
  p.lower_hu = 800;  // above upper_hu = 700
  EXPECT_EQ(where_of(p), "SegmentationParams.lower_hu/upper_hu");
  p = s;
  p.seeds.clear();
  EXPECT_EQ(where_of(p), "SegmentationParams.seeds");
  p = s;
  p.max_volume_fraction = 0;
  EXPECT_EQ(where_of(p), "SegmentationParams.max_volume_fraction");
}

TEST(Dice, KnownOverlaps) {
  Mask a, b;
  a.geometry.size = b.geometry.size = {10, 1, 1};
  a.voxels = {1, 1, 1, 1, 0, 0, 0, 0, 0, 0};
  b.voxels = {0, 0, 1, 1, 1, 1, 0, 0, 0, 0};
  EXPECT_DOUBLE_EQ(dice(a, b), 2.0 * 2 / (4 + 4));
  EXPECT_DOUBLE_EQ(dice(a, a), 1.0);
  Mask c = a;
  c.voxels = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1};
  EXPECT_DOUBLE_EQ(dice(a, c), 0.0);
  Mask e = a, f = a;
  e.voxels.assign(10, 0);
  f.voxels.assign(10, 0);
  EXPECT_DOUBLE_EQ(dice(e, f), 1.0);
  Mask g;
  g.geometry.size = {5, 2, 1};
  g.voxels.assign(10, 0);
  EXPECT_THROW(dice(a, g), InputError);
}

}  // namespace
}  // namespace endo::anatomy
