// The headless renderer (issue 5): C-arm geometry against a hand-derived
// projection, vessel chord lengths against the analytic sphere, fluoroscopy
// contrast, determinism, golden images, sinks, font, EGL failure.
#include "engine/render/render.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>

#include <unistd.h>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "engine/error.h"
#include "engine/file_util.h"
#include "tests/render/render_fixtures.h"

namespace endo::render {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// ---------------------------------------------------------------------------
// The expected projection, derived independently of carm.cpp and of the GL
// matrix: build the C-arm rotation from Eigen angle-axis rotations (DICOM:
// primary about the patient's z, LAO+ moves the detector to +x; secondary
// about the rotated x axis, CRA+ tilts it to +z), place source and detector
// plane, intersect the ray S→P with the plane by solving
// S + λ(P − S) = D + x u + y v for (λ, x, y).
Eigen::Vector2d hand_projection(const CArm& c, const Vec3& P) {
  const Eigen::Matrix3d R = (Eigen::AngleAxisd(c.primary_rad, Vec3::UnitZ()) *
                             Eigen::AngleAxisd(-c.secondary_rad, Vec3::UnitX()))
                                .toRotationMatrix();
  const Vec3 d = R * Vec3(0, -1, 0), u = R * Vec3(1, 0, 0), v = R * Vec3(0, 0, -1);
  const Vec3 S = c.isocenter - c.source_to_isocenter_m * d;
  const Vec3 D = S + c.source_to_detector_m * d;
  Eigen::Matrix3d A;
  A.col(0) = P - S;
  A.col(1) = -u;
  A.col(2) = -v;
  const Vec3 sol = A.fullPivLu().solve(D - S);
  const double pitch_u = c.detector_width_m / c.pixels_u, pitch_v = c.detector_height_m / c.pixels_v;
  return {sol[1] / pitch_u + 0.5 * c.pixels_u - 0.5, sol[2] / pitch_v + 0.5 * c.pixels_v - 0.5};
}

FluoroSettings quiet() {
  FluoroSettings s;
  s.photons_per_pixel = 0;
  s.hud = false;
  return s;
}

double grey(const Frame& f, int x, int y) {
  return f.rgba[(static_cast<std::size_t>(y) * static_cast<std::size_t>(f.width) + static_cast<std::size_t>(x)) * 4];
}

// Darkness-weighted centroid and dark-pixel statistics of a frame against its brightest level.
struct Blob {
  double cx = 0, cy = 0;
  int count = 0;
  int min_x = 1 << 30, max_x = -1, min_y = 1 << 30, max_y = -1;
};
Blob dark_blob(const Frame& f, double threshold = 8.0) {
  double bg = 0;
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) bg = std::max(bg, grey(f, x, y));
  Blob b;
  double w = 0;
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const double dark = bg - grey(f, x, y);
      if (dark <= threshold) continue;
      b.cx += dark * x;
      b.cy += dark * y;
      w += dark;
      ++b.count;
      b.min_x = std::min(b.min_x, x);
      b.max_x = std::max(b.max_x, x);
      b.min_y = std::min(b.min_y, y);
      b.max_y = std::max(b.max_y, y);
    }
  if (w > 0) {
    b.cx /= w;
    b.cy /= w;
  }
  return b;
}

// One renderer on a sphere scene far from the markers (contrast off), shared by the tests.
Renderer& marker_renderer() {
  static Renderer r(testing::sphere_scene(Vec3(0.0, 0.0, 0.5), 5e-3, 1e-3));
  return r;
}

CArm small_carm(double primary_deg, double secondary_deg) {
  CArm c;
  c.primary_rad = primary_deg * kDeg;
  c.secondary_rad = secondary_deg * kDeg;
  c.isocenter = Vec3(0.01, -0.02, 0.03);
  c.pixels_u = 128;
  c.pixels_v = 112;
  c.detector_width_m = 0.30;
  c.detector_height_m = 0.26;
  return c;
}

TEST(CArmGeometry, AxesFollowTheDicomConvention) {
  const CArmAxes ap = carm_axes(0, 0);
  EXPECT_TRUE(ap.d.isApprox(Vec3(0, -1, 0)));  // detector anterior
  EXPECT_TRUE(ap.u.isApprox(Vec3(1, 0, 0)));   // patient left on the image right
  EXPECT_TRUE(ap.v.isApprox(Vec3(0, 0, -1)));  // feet down
  EXPECT_NEAR(carm_axes(90 * kDeg, 0).d.x(), 1.0, 1e-12);   // LAO 90: detector at the patient's left
  EXPECT_NEAR(carm_axes(-90 * kDeg, 0).d.x(), -1.0, 1e-12); // RAO 90: at the right
  EXPECT_NEAR(carm_axes(0, 90 * kDeg).d.z(), 1.0, 1e-12);   // CRA 90: towards the head
  EXPECT_NEAR(carm_axes(0, -90 * kDeg).d.z(), -1.0, 1e-12); // CAU 90: towards the feet
  for (double a : {-120.0, -45.0, 0.0, 17.0, 30.0, 95.0})
    for (double b : {-40.0, -25.0, 0.0, 20.0, 45.0}) {
      const CArmAxes x = carm_axes(a * kDeg, b * kDeg);
      EXPECT_NEAR(x.d.norm(), 1, 1e-12);
      EXPECT_NEAR(x.u.dot(x.v), 0, 1e-12);
      EXPECT_NEAR(x.u.dot(x.d), 0, 1e-12);
      EXPECT_NEAR(x.v.dot(x.d), 0, 1e-12);
      EXPECT_NEAR(x.u.dot(x.v.cross(x.d)), -1.0, 1e-12);
    }
}

TEST(CArmGeometry, ProjectToPixelMatchesTheHandFormula) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ang(-60, 60), pos(-0.08, 0.08);
  for (int i = 0; i < 200; ++i) {
    const CArm c = small_carm(ang(rng), ang(rng) * 0.6);
    const Vec3 P = c.isocenter + Vec3(pos(rng), pos(rng), pos(rng));
    const auto px = project_to_pixel(c, P);
    ASSERT_TRUE(px.has_value());
    EXPECT_LT((*px - hand_projection(c, P)).norm(), 1e-9);
  }
  // The isocentre projects to the image centre; a point behind the source does not project.
  const CArm c = small_carm(30, 20);
  EXPECT_LT((*project_to_pixel(c, c.isocenter) - Eigen::Vector2d(63.5, 55.5)).norm(), 1e-9);
  EXPECT_FALSE(project_to_pixel(c, carm_source(c) - carm_axes(c.primary_rad, c.secondary_rad).d).has_value());
}

TEST(CArmGeometry, RenderedMarkerLandsOnTheHandProjection) {
  Renderer& r = marker_renderer();
  const std::pair<double, double> angles[] = {{0, 0}, {30, 0}, {-45, 0}, {0, 20}, {0, -25}, {30, 20}, {-45, -25}};
  const Vec3 offsets[] = {Vec3(0.04, 0.01, -0.03), Vec3(-0.05, 0.02, 0.04)};
  for (const auto& [a, b] : angles)
    for (const Vec3& off : offsets) {
      RenderSnapshot s;
      s.carm = small_carm(a, b);
      s.wire_nodes = {s.carm.isocenter + off};
      s.wire_radius_m = 4e-3;
      const Blob blob = dark_blob(r.render_fluoro(s, quiet()));
      const Eigen::Vector2d want = hand_projection(s.carm, s.wire_nodes[0]);
      ASSERT_GT(blob.count, 0) << a << " " << b;
      EXPECT_NEAR(blob.cx, want.x(), 1.0) << "primary " << a << " secondary " << b;
      EXPECT_NEAR(blob.cy, want.y(), 1.0) << "primary " << a << " secondary " << b;
      EXPECT_NEAR(blob.cx, want.x(), 0.5) << "sub-pixel accuracy expected, primary " << a << " secondary " << b;
      EXPECT_NEAR(blob.cy, want.y(), 0.5) << "sub-pixel accuracy expected, primary " << a << " secondary " << b;
    }
}

TEST(CArmGeometry, WireAlongTheBeamIsADot) {
  Renderer& r = marker_renderer();
  for (const auto& [a, b] : {std::pair{0.0, 0.0}, std::pair{30.0, 20.0}, std::pair{-45.0, -25.0}}) {
    RenderSnapshot s;
    s.carm = small_carm(a, b);
    const Vec3 d = carm_axes(s.carm.primary_rad, s.carm.secondary_rad).d;
    for (int i = 0; i < 40; ++i) s.wire_nodes.push_back(s.carm.isocenter + d * (-0.05 + 0.1 * i / 39.0));
    s.wire_radius_m = 0.45e-3;
    const Blob dot = dark_blob(r.render_fluoro(s, quiet()));
    // Nearest node: radius 0.45 mm × SDD / 0.75 m = 0.72 mm = 0.31 px → drawn at the
    // minimum half-width 0.75 px: at most a 2×2..3×3 pixel blob.
    EXPECT_GT(dot.count, 0);
    EXPECT_LE(dot.count, 9) << a << " " << b;
    EXPECT_LE(dot.max_x - dot.min_x, 2);
    EXPECT_LE(dot.max_y - dot.min_y, 2);
    // The same wire across the beam is a long line.
    RenderSnapshot across = s;
    const Vec3 u = carm_axes(s.carm.primary_rad, s.carm.secondary_rad).u;
    for (int i = 0; i < 40; ++i) across.wire_nodes[static_cast<std::size_t>(i)] = s.carm.isocenter + u * (-0.05 + 0.1 * i / 39.0);
    const Blob line = dark_blob(r.render_fluoro(across, quiet()));
    EXPECT_GT(line.max_x - line.min_x, 40);
  }
}

// ---------------------------------------------------------------------------

TEST(VesselThickness, SphereChordsMatchTheAnalyticChord) {
  const Vec3 c(0.003, -0.004, 0.002);
  const double R = 20e-3;
  Renderer r(testing::sphere_scene(c, R, 0.5e-3));
  for (const auto& [a, b] : {std::pair{0.0, 0.0}, std::pair{40.0, -20.0}}) {
    RenderSnapshot s;
    s.carm = small_carm(a, b);
    s.carm.isocenter = Vec3::Zero();
    const std::vector<float> t = r.vessel_thickness(s);
    const CArmAxes ax = carm_axes(s.carm.primary_rad, s.carm.secondary_rad);
    const Vec3 S = carm_source(s.carm), D = carm_detector_center(s.carm);
    const double pu = s.carm.detector_width_m / s.carm.pixels_u, pv = s.carm.detector_height_m / s.carm.pixels_v;
    double max_inner_err = 0;
    int inside = 0;
    for (int y = 0; y < s.carm.pixels_v; ++y)
      for (int x = 0; x < s.carm.pixels_u; ++x) {
        const Vec3 Q = D + ax.u * ((x - 0.5 * (s.carm.pixels_u - 1)) * pu) + ax.v * ((y - 0.5 * (s.carm.pixels_v - 1)) * pv);
        const Vec3 dir = (Q - S).normalized();
        const double h = ((c - S) - (c - S).dot(dir) * dir).norm();  // ray–centre distance
        const double chord = h < R ? 2.0 * std::sqrt(R * R - h * h) : 0.0;
        const double got = t[static_cast<std::size_t>(y * s.carm.pixels_u + x)];
        if (h < 0.8 * R) {
          max_inner_err = std::max(max_inner_err, std::abs(got - chord));
          ++inside;
        } else if (h > 1.05 * R) {
          EXPECT_NEAR(got, 0.0, 1e-6);
        }
        EXPECT_GE(got, -1e-6);  // the sign convention: never negative
      }
    EXPECT_GT(inside, 100);
    // Marching cubes at h = 0.5 mm on R = 20 mm: the surface is within ~0.1 mm of the sphere.
    EXPECT_LT(max_inner_err, 0.3e-3) << a << " " << b;
  }
}

TEST(VesselThickness, WallDisplacementMovesTheChord) {
  const Vec3 c = Vec3::Zero();
  const double R = 10e-3, delta = 1e-3;
  auto scene = testing::sphere_scene(c, R, 0.5e-3);
  Renderer r(scene);
  RenderSnapshot s;
  s.carm = small_carm(0, 0);
  s.carm.isocenter = c;
  const std::size_t centre = static_cast<std::size_t>(55 * s.carm.pixels_u + 63);
  const double before = r.vessel_thickness(s)[centre];
  for (std::size_t i = 0; i < scene->lumen.vertices.size(); ++i)
    s.wall.push_back({static_cast<int>(i), delta * (scene->lumen.vertices[i] - c).normalized()});
  const double after = r.vessel_thickness(s)[centre];
  EXPECT_NEAR(after - before, 2 * delta, 0.05e-3);  // the inflated sphere: chord + 2δ
  s.wall.clear();
  EXPECT_EQ(r.vessel_thickness(s)[centre], before);  // displacements are undone next frame
  s.wall = {{static_cast<int>(scene->lumen.vertices.size()), Vec3::Zero()}};
  EXPECT_THROW(r.vessel_thickness(s), InputError);
}

// The dent's lighting: after any wall displacement the renderer's normals are
// the angle-weighted normals of the displaced mesh (anatomy::vertex_normals on
// a copy with the displacements applied, duplicates summed) at every vertex,
// and the rest normals again once the displacement is gone.
TEST(DeformedWall, NormalsAreThoseOfTheDisplacedMesh) {
  auto scene = testing::sphere_scene(Vec3::Zero(), 6e-3, 0.5e-3);
  Renderer r(scene);
  const std::size_t nv = scene->lumen.vertices.size();
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(nv) - 1);
  std::normal_distribution<double> g(0.0, 0.1e-3);  // no slivers: acos is ill-conditioned there
  auto check = [&](const RenderSnapshot& s) {
    anatomy::TriangleMesh moved = scene->lumen;
    for (const auto& w : s.wall) moved.vertices[static_cast<std::size_t>(w.vertex)] += w.displacement;
    // The renderer keeps positions in float: compare with the float-rounded mesh.
    for (auto& p : moved.vertices) p = p.cast<float>().cast<double>();
    const auto expected = anatomy::vertex_normals(moved);
    const auto got = r.deformed_normals(s);
    ASSERT_EQ(got.size(), nv);
    double worst = 0.0;
    for (std::size_t i = 0; i < nv; ++i) worst = std::max(worst, (got[i].cast<double>() - expected[i]).norm());
    EXPECT_LT(worst, 1e-4);  // float positions; a wrong or missing 1-ring is off by > 1e-2
    (void)worst;
  };
  RenderSnapshot s;
  for (int round = 0; round < 5; ++round) {
    s.wall.clear();
    const int centre = pick(rng);
    const Vec3 push = -3e-4 * (round + 1) * scene->lumen.vertices[static_cast<std::size_t>(centre)].normalized();
    s.wall.push_back({centre, push});
    for (int k = 0; k < 30; ++k) s.wall.push_back({pick(rng), Vec3(g(rng), g(rng), g(rng))});
    s.wall.push_back({centre, 0.5 * push});  // a duplicate: summed
    check(s);
    // A dent tilts the normals around it (the check is not vacuous).
    const auto dented = r.deformed_normals(s);
    double tilt = 0.0;
    for (std::size_t i = 0; i < nv; ++i) tilt = std::max(tilt, (dented[i].cast<double>() - scene->lumen_normals[i]).norm());
    EXPECT_GT(tilt, 0.05);
  }
  s.wall.clear();
  const auto rest = r.deformed_normals(s);
  for (std::size_t i = 0; i < nv; ++i)
    ASSERT_LT((rest[i].cast<double>() - scene->lumen_normals[i]).norm(), 1e-6) << "vertex " << i;
}

// ---------------------------------------------------------------------------
// The renal phantom (cropped, 1 mm voxels).

struct Renal {
  testing::PhantomScene ps;
  std::unique_ptr<Renderer> renderer;
  RenderSnapshot snapshot;
};
Renal& renal() {
  static std::unique_ptr<Renal> r;
  if (!r) {
    auto fresh = std::make_unique<Renal>();
    fresh->ps = testing::renal_scene(1.0e-3, true);
    fresh->renderer = std::make_unique<Renderer>(fresh->ps.scene);
    r = std::move(fresh);
    RenderSnapshot& s = r->snapshot;
    s.frame_index = 42;
    s.time_s = 75.3;
    s.fluoro_time_s = 12.5;
    s.feedback_force_n = 0.37;
    s.tip_grade = anatomy::Grade::Warning;
    s.wire_nodes = testing::wire_along_centerline(r->ps.phantom, 0.16, 8);
    s.radiopaque_tip_nodes = 4;
    s.contrast_on = true;
    s.contrast_level = 1.0;
    s.carm.pixels_u = 128;
    s.carm.pixels_v = 128;
    s.carm.detector_width_m = 0.36;
    s.carm.detector_height_m = 0.36;
    const auto b = anatomy::bounds(r->ps.scene->lumen);
    s.carm.isocenter = 0.5 * (b[0] + b[1]);
    s.target = r->ps.phantom.targets[0].second;
    s.target_radius_m = 4e-3;
    s.contacts = {{s.wire_nodes.back(), Vec3(0.0, 0.4, 0.2)}};
  }
  return *r;
}

TEST(Fluoroscopy, WireIsDarkerThanItsSurroundings) {
  Renal& R = renal();
  RenderSnapshot s = R.snapshot;
  s.contrast_on = false;
  const Frame with = R.renderer->render_fluoro(s, quiet());
  s.wire_nodes.clear();
  const Frame without = R.renderer->render_fluoro(s, quiet());
  int brighter = 0, darker = 0;
  for (std::size_t i = 0; i < with.rgba.size(); i += 4) brighter += with.rgba[i] > without.rgba[i];
  for (const Vec3& n : R.snapshot.wire_nodes) {
    const auto p = project_to_pixel(s.carm, n);
    const int x = static_cast<int>(std::lround(p->x())), y = static_cast<int>(std::lround(p->y()));
    double most = 0;  // the strongest darkening next to the node
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) most = std::max(most, grey(without, x + dx, y + dy) - grey(with, x + dx, y + dy));
    darker += most >= 4.0;
  }
  EXPECT_EQ(brighter, 0);  // the wire only attenuates
  EXPECT_EQ(darker, static_cast<int>(R.snapshot.wire_nodes.size()));
}

TEST(Fluoroscopy, VesselShowsOnlyWithContrast) {
  Renal& R = renal();
  RenderSnapshot s = R.snapshot;
  s.wire_nodes.clear();
  const std::vector<float> t = R.renderer->vessel_thickness(s);
  const int W = s.carm.pixels_u, H = s.carm.pixels_v;
  // Vessel pixels (chord > 4 mm) and a ring of non-vessel pixels 2–4 px away.
  std::vector<int> vessel, ring;
  for (int y = 4; y < H - 4; ++y)
    for (int x = 4; x < W - 4; ++x) {
      const float here = t[static_cast<std::size_t>(y * W + x)];
      if (here > 4e-3f) {
        vessel.push_back(y * W + x);
        continue;
      }
      if (here > 0) continue;
      bool near = false;
      for (int dy = -4; dy <= 4 && !near; ++dy)
        for (int dx = -4; dx <= 4 && !near; ++dx)
          near = std::abs(dx) + std::abs(dy) >= 2 && t[static_cast<std::size_t>((y + dy) * W + x + dx)] > 4e-3f;
      if (near) ring.push_back(y * W + x);
    }
  ASSERT_GT(vessel.size(), 100u);
  ASSERT_GT(ring.size(), 100u);
  s.contrast_on = true;
  const Frame on = R.renderer->render_fluoro(s, quiet());
  s.contrast_on = false;
  const Frame off = R.renderer->render_fluoro(s, quiet());
  // Known answer of the composite (render.h): grey = 255 (hi − L)/(hi − lo), L = L_ct
  // (+ μ_c t with contrast), auto window [a − 0.05 s, b + 0.5 s], [a, b] the range of L_ct > 0.
  const FluoroSettings fs = quiet();
  const std::vector<float>& L = R.renderer->background_line_integral(s.carm, fs.mu_water_per_m);
  double mn = 1e30, mx = 0;
  for (float l : L)
    if (l > 0) {
      mn = std::min(mn, double(l));
      mx = std::max(mx, double(l));
    }
  const double span = std::max(0.5, mx - mn), lo = mn - 0.05 * span, hi = mx + 0.5 * span;
  auto expected = [&](int i, bool contrast) {
    const double l = L[static_cast<std::size_t>(i)] + (contrast ? fs.mu_contrast_per_m * t[static_cast<std::size_t>(i)] : 0.0);
    return 255.0 * std::clamp((hi - l) / (hi - lo), 0.0, 1.0);
  };
  double worst_on = 0, worst_off = 0;
  for (int i = 0; i < W * H; ++i) {
    worst_on = std::max(worst_on, std::abs(on.rgba[static_cast<std::size_t>(i) * 4] - expected(i, true)));
    worst_off = std::max(worst_off, std::abs(off.rgba[static_cast<std::size_t>(i) * 4] - expected(i, false)));
  }
  EXPECT_LE(worst_off, 1.0);  // without contrast: the background alone, no vessel
  EXPECT_LE(worst_on, 1.0);
  // With contrast the vessel is darker than without: μ_c t ≥ 50/m × 4 mm = 0.2.
  double darkening = 0, ring_change = 0;
  for (int i : vessel) darkening += off.rgba[static_cast<std::size_t>(i) * 4] - on.rgba[static_cast<std::size_t>(i) * 4];
  for (int i : ring) ring_change += std::abs(off.rgba[static_cast<std::size_t>(i) * 4] - on.rgba[static_cast<std::size_t>(i) * 4]);
  EXPECT_GT(darkening / static_cast<double>(vessel.size()), 0.2 / (hi - lo) * 255.0 * 0.9);
  EXPECT_EQ(ring_change, 0.0);
  // Contrast darkens only where the chord is non-zero.
  int changed_outside = 0;
  for (int i = 0; i < W * H; ++i)
    if (t[static_cast<std::size_t>(i)] <= 0 && on.rgba[static_cast<std::size_t>(i) * 4] != off.rgba[static_cast<std::size_t>(i) * 4]) ++changed_outside;
  EXPECT_EQ(changed_outside, 0);
}

TEST(Fluoroscopy, BackgroundShowsTheSpineDarkerThanSoftTissue) {
  Renal& R = renal();
  const CArm& c = R.snapshot.carm;
  const std::vector<float>& L = R.renderer->background_line_integral(c, 20.0);
  // The ray through the isocentre passes a vertebral body only if the column is
  // in line with it; compare the ray through a vertebra's centre with a ray 60 mm lateral.
  Vec3 spine = Vec3::Zero();
  bool found = false;
  for (double dz = 0.0; dz < 0.03 && !found; dz += 1e-3)
    for (double y = -0.05; y < 0.15 && !found; y += 1e-3) {
      const Vec3 p(0.0, y, c.isocenter.z() + dz);  // the vertebral column is on the midline
      if (anatomy::phantom_background_tissue(anatomy::PhantomKind::Renal, p) == anatomy::Tissue::Cancellous) {
        spine = p;
        found = true;
      }
    }
  ASSERT_TRUE(found);
  const auto ps = project_to_pixel(c, spine);
  const auto pl = project_to_pixel(c, spine + Vec3(0.06, 0, 0));
  auto at = [&](const Eigen::Vector2d& p) {
    return L[static_cast<std::size_t>(std::lround(p.y()) * c.pixels_u + std::lround(p.x()))];
  };
  EXPECT_GT(at(*ps), at(*pl) + 0.3);  // bone attenuates more (≥ 20 mm of 700–1000 HU)
  // The line integral through a uniform slab is μ_water (1 + HU/1000) × length: a
  // ray outside the volume integrates nothing.
  CArm far = c;
  far.isocenter += Vec3(0, 0, 2.0);
  const std::vector<float> none = ct_line_integrals(R.ps.scene->ct, far, 20.0);
  EXPECT_EQ(*std::max_element(none.begin(), none.end()), 0.0f);
}

// A new C-arm angle with background_async: the frame loop does not wait.
// At a new image size there is no background to show meanwhile, so the first
// frame is exactly the frame of the same scene without CT; once the worker is
// done the frames are exactly the synchronous ones.
TEST(Fluoroscopy, AsynchronousBackgroundShowsNoneThenTheSynchronousFrame) {
  Renal& R = renal();
  auto no_ct = std::make_shared<Scene>(*R.ps.scene);
  no_ct->ct = anatomy::Volume{};
  Renderer bare(no_ct);
  Renderer r(R.ps.scene);
  RenderSnapshot s = R.snapshot;
  s.carm.pixels_u = 96;  // a size no frame had: nothing cached
  s.carm.pixels_v = 80;
  s.carm.primary_rad = -20 * kDeg;
  FluoroSettings async = quiet();
  async.background_async = true;
  const Frame first = r.render_fluoro(s, async);
  const Frame none = bare.render_fluoro(s, quiet());
  EXPECT_EQ(first.rgba, none.rgba);
  EXPECT_TRUE(r.background_pending());
  for (int i = 0; i < 6000 && !r.background_ready(); ++i) usleep(10'000);
  ASSERT_TRUE(r.background_ready());
  const Frame ready = r.render_fluoro(s, async);
  EXPECT_FALSE(r.background_pending());
  const Frame sync = R.renderer->render_fluoro(s, quiet());
  EXPECT_EQ(ready.rgba, sync.rgba);
  EXPECT_NE(ready.rgba, none.rgba);
  // Switching angles while a job runs: a later synchronous request still gives the right background.
  s.carm.primary_rad = 10 * kDeg;
  r.render_fluoro(s, async);
  s.carm.primary_rad = 25 * kDeg;
  const Frame after_switch = r.render_fluoro(s, quiet());
  EXPECT_EQ(after_switch.rgba, R.renderer->render_fluoro(s, quiet()).rgba);
  EXPECT_EQ(r.background_line_integral(s.carm, 20.0), ct_line_integrals(R.ps.scene->ct, s.carm, 20.0));
}

// The vessel layer is reused while the wall and geometry stay, and redrawn only
// where the dent moved: every frame of a sequence equals a fresh renderer's frame.
TEST(Fluoroscopy, ReusedAndPartlyRedrawnVesselLayerMatchesAFreshRenderer) {
  Renal& R = renal();
  Renderer r(R.ps.scene);
  const auto& lumen = R.ps.scene->lumen;
  auto dent = [&](const Vec3& near, double depth) {
    std::size_t c = 0;
    for (std::size_t i = 0; i < lumen.vertices.size(); ++i)
      if ((lumen.vertices[i] - near).squaredNorm() < (lumen.vertices[c] - near).squaredNorm()) c = i;
    std::vector<WallDisplacement> w;
    for (std::size_t i = 0; i < lumen.vertices.size(); ++i) {
      const double q = (lumen.vertices[i] - lumen.vertices[c]).norm() / 2e-3;
      if (q < 3.0) w.push_back({static_cast<int>(i), R.ps.scene->lumen_normals[i] * (depth * std::exp(-q * q))});
    }
    return w;
  };
  RenderSnapshot s = R.snapshot;
  const auto& nodes = s.wire_nodes;
  const std::vector<std::vector<WallDisplacement>> walls = {
      {}, dent(nodes[nodes.size() / 2], 1.5e-3), dent(nodes[nodes.size() / 2], 0.8e-3), dent(nodes.back(), 2e-3), {}};
  OrbitCamera cam;
  cam.target = s.carm.isocenter;
  cam.width = 64;
  cam.height = 48;
  std::vector<std::vector<std::uint8_t>> frames;
  for (std::size_t k = 0; k < walls.size(); ++k) {
    s.wall = walls[k];
    s.frame_index = 100 + k;
    const Frame a = r.render_fluoro(s, quiet());
    const Frame again = r.render_fluoro(s, quiet());  // nothing changed: the layer is reused
    r.render_3d(s, cam, View3dSettings{});            // uploads between fluoroscopy frames
    Renderer fresh(R.ps.scene);
    const Frame b = fresh.render_fluoro(s, quiet());
    EXPECT_EQ(a.rgba, b.rgba) << "wall " << k;
    EXPECT_EQ(again.rgba, b.rgba) << "wall " << k;
    frames.push_back(a.rgba);
  }
  EXPECT_NE(frames[1], frames[0]);  // the dents show (the comparison is not vacuous)
  EXPECT_NE(frames[3], frames[2]);
  EXPECT_EQ(frames[4], frames[0]);  // and are undone
}

TEST(Fluoroscopy, SameSnapshotSamePixels) {
  Renal& R = renal();
  FluoroSettings fs;  // with noise and HUD
  const Frame a = R.renderer->render_fluoro(R.snapshot, fs);
  const Frame b = R.renderer->render_fluoro(R.snapshot, fs);
  EXPECT_EQ(a.rgba, b.rgba);
  RenderSnapshot next = R.snapshot;
  next.frame_index += 1;
  const Frame c = R.renderer->render_fluoro(next, fs);
  EXPECT_NE(a.rgba, c.rgba);  // the next frame gets new noise
  const Frame d1 = R.renderer->render_3d(R.snapshot, OrbitCamera{}, View3dSettings{});
  const Frame d2 = R.renderer->render_3d(R.snapshot, OrbitCamera{}, View3dSettings{});
  EXPECT_EQ(d1.rgba, d2.rgba);
}

TEST(Fluoroscopy, NoiseHasTheQuantumStatistics) {
  // Flat field without objects: L̂ = −ln(N/N0) has std ≈ 1/√N0 at L = 0.
  Renderer& r = marker_renderer();
  RenderSnapshot s;
  s.carm = small_carm(0, 0);
  FluoroSettings fs = quiet();
  fs.photons_per_pixel = 400;  // σ_L = 0.05
  fs.window_low = -0.5;
  fs.window_high = 0.5;        // grey = (0.5 − L̂) → σ_grey = 0.05 × 255 = 12.75
  const Frame f = r.render_fluoro(s, fs);
  double sum = 0, sum2 = 0;
  const double n = static_cast<double>(f.width) * f.height;
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      sum += grey(f, x, y);
      sum2 += grey(f, x, y) * grey(f, x, y);
    }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 127.5, 1.5);
  EXPECT_NEAR(sd, 12.75, 0.8);
}

// ---------------------------------------------------------------------------
// Golden images. Tolerance: llvmpipe is deterministic on one machine, but
// rasterisation rules at triangle edges, transcendental functions in GLSL and
// libm may differ slightly across Mesa/LLVM versions, which moves a few edge
// pixels by a lot and smooth areas by a level or two. So: mean absolute
// difference ≤ 2 grey levels and at most 3 % of the pixels off by > 24.

void compare_with_golden(const Frame& f, const std::string& name) {
  const std::string path = std::string(ENDO_SOURCE_DIR) + "/tests/render/golden/" + name;
  const char* update = std::getenv("ENDO_UPDATE_GOLDEN");
  if (update && std::string(update) == "1") {
    std::filesystem::create_directories(std::filesystem::path(path).parent_path());
    const auto png = encode_png(f);
    write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(png.data()), png.size()));
    GTEST_SKIP() << "golden image " << path << " regenerated";
  }
  if (!std::filesystem::exists(path)) GTEST_FAIL() << "missing golden " << path << " (ENDO_UPDATE_GOLDEN=1 makes it)";
  const Frame g = read_png(path);
  ASSERT_EQ(g.width, f.width);
  ASSERT_EQ(g.height, f.height);
  double sum = 0;
  int big = 0;
  for (std::size_t i = 0; i < f.rgba.size(); i += 4) {
    int worst = 0;
    for (std::size_t k = 0; k < 3; ++k) worst = std::max(worst, std::abs(int(f.rgba[i + k]) - int(g.rgba[i + k])));
    sum += worst;
    if (worst > 24) ++big;
  }
  const double pixels = static_cast<double>(f.width) * f.height;
  EXPECT_LE(sum / pixels, 2.0) << name;
  EXPECT_LE(big, static_cast<int>(0.03 * pixels)) << name;
}

TEST(Golden, FluoroscopyWithContrast) {
  Renal& R = renal();
  compare_with_golden(R.renderer->render_fluoro(R.snapshot, FluoroSettings{}), "renal_fluoro_128.png");
}

TEST(Golden, FluoroscopyLao30Cra20NoContrast) {
  Renal& R = renal();
  RenderSnapshot s = R.snapshot;
  s.contrast_on = false;
  s.carm.primary_rad = 30 * kDeg;
  s.carm.secondary_rad = 20 * kDeg;
  compare_with_golden(R.renderer->render_fluoro(s, FluoroSettings{}), "renal_fluoro_lao30_cra20_128.png");
}

TEST(Golden, View3d) {
  Renal& R = renal();
  OrbitCamera cam;
  cam.target = R.snapshot.carm.isocenter;
  cam.azimuth_rad = 25 * kDeg;
  cam.elevation_rad = 15 * kDeg;
  cam.distance_m = 0.42;
  cam.width = 160;
  cam.height = 120;
  compare_with_golden(R.renderer->render_3d(R.snapshot, cam, View3dSettings{}), "renal_3d_160x120.png");
}

TEST(View3d, OrbitCameraPutsTheTargetInTheMiddleAndTheLeftOnTheRight) {
  Renderer& r = marker_renderer();  // its sphere sits at (0, 0, 0.5)
  RenderSnapshot s;
  s.target = Vec3(0.0, 0.0, 0.0);
  s.target_radius_m = 8e-3;
  View3dSettings vs;
  vs.hud = false;
  OrbitCamera cam;
  cam.width = 96;
  cam.height = 64;
  cam.distance_m = 0.2;
  auto centroid = [](const Frame& f) {
    double cx = 0, cy = 0, w = 0;
    for (int y = 0; y < f.height; ++y)
      for (int x = 0; x < f.width; ++x)
        if (f.rgba[(static_cast<std::size_t>(y) * f.width + x) * 4 + 2] > 100) {  // the blue target
          cx += x;
          cy += y;
          w += 1;
        }
    return Eigen::Vector3d(cx / w, cy / w, w);
  };
  const Eigen::Vector3d mid = centroid(r.render_3d(s, cam, vs));
  EXPECT_GT(mid.z(), 10);
  EXPECT_NEAR(mid.x(), 47.5, 1.0);
  EXPECT_NEAR(mid.y(), 31.5, 1.0);
  s.target = Vec3(0.04, 0.0, 0.0);  // patient's left
  EXPECT_GT(centroid(r.render_3d(s, cam, vs)).x(), 58);
  cam.azimuth_rad = kPi / 2;  // looking from the patient's left: anterior (−y) appears on the left
  s.target = Vec3(0.0, -0.04, 0.0);
  EXPECT_LT(centroid(r.render_3d(s, cam, vs)).x(), 35);
  s.target = Vec3(0.0, 0.0, 0.04);  // superior is up
  cam.azimuth_rad = 0;
  EXPECT_LT(centroid(r.render_3d(s, cam, vs)).y(), 20);
}

// A straight tube of radius kTubeRadius along z from −35 to +35 mm (capped by
// the distance field's clamp), marched on a grid of spacing h with 2·half_xy + 1
// × 2·half_xy + 1 × 2·half_z + 1 voxels centred on the origin, and its
// centerline (one branch, 71 points 1 mm apart, radius kTubeRadius).
constexpr double kTubeRadius = 5e-3;
std::shared_ptr<const Scene> tube_scene(double h, int half_xy, int half_z) {
  const double R = kTubeRadius;
  anatomy::Image<float> field;
  const int n[3] = {2 * half_xy + 1, 2 * half_xy + 1, 2 * half_z + 1};
  field.geometry.size = {n[0], n[1], n[2]};
  field.geometry.spacing = Vec3::Constant(h);
  field.geometry.origin = Vec3(-half_xy * h, -half_xy * h, -half_z * h);
  field.voxels.resize(field.geometry.voxel_count());
  for (int k = 0; k < n[2]; ++k)
    for (int j = 0; j < n[1]; ++j)
      for (int i = 0; i < n[0]; ++i) {
        const Vec3 p = field.geometry.index_to_physical(Vec3(i, j, k));
        const double z = std::clamp(p.z(), -0.035, 0.035);
        field.at(i, j, k) = static_cast<float>(R - (p - Vec3(0, 0, z)).norm());
      }
  anatomy::CenterlineGraph cl;
  cl.branches.resize(1);
  cl.branches[0].name = "tube";
  for (int i = 0; i <= 70; ++i) {
    anatomy::CenterlinePoint q;
    q.position = Vec3(0, 0, -0.035 + 1e-3 * i);
    q.radius = R;
    q.arclength = 1e-3 * i;
    cl.branches[0].points.push_back(q);
  }
  return std::make_shared<const Scene>(
      make_scene(anatomy::marching_cubes(field, 0.0f), anatomy::Volume{}, anatomy::Mask{}, cl, {}));
}

TEST(View3d, WallNearTheWireShowsItsGrade) {
  // A straight tube of radius 5 mm along z, its centerline, weights 0 (eq. 4:
  // safe d < r/3, warning < 2r/3, dangerous < r).
  const double R = kTubeRadius, h = 0.5e-3;
  auto scene = tube_scene(h, 15, 85);
  Renderer r(scene);
  RenderSnapshot s;
  s.wire_nodes = {Vec3(0, -0.9 * R, 0.0), Vec3(0, 0, 0.02)};  // dangerous (towards the camera), safe
  View3dSettings vs;
  vs.hud = false;
  vs.vessel_alpha = 1.0;
  vs.wire_display_scale = 1e-3;  // hide the tube: only the wall shows colour
  vs.grade_halo_m = 3e-3;  // reach r_p + 3 mm = 8 mm
  OrbitCamera cam;
  cam.width = 96;
  cam.height = 96;
  cam.distance_m = 0.1;
  const Frame f = r.render_3d(s, cam, vs);
  auto px = [&](const Vec3& p) {
    // Project with the orbit camera at azimuth 0, elevation 0: eye (0, −d, 0), right +x, up +z.
    const double fy = 1.0 / std::tan(0.5 * cam.fov_y_rad), depth = p.y() + cam.distance_m;
    const int x = static_cast<int>(std::lround((p.x() / depth * fy + 1) * 0.5 * cam.width - 0.5));
    const int y = static_cast<int>(std::lround((1 - p.z() / depth * fy) * 0.5 * cam.height - 0.5));
    const std::uint8_t* c = f.rgba.data() + (static_cast<std::size_t>(y) * cam.width + x) * 4;
    return std::array<int, 3>{c[0], c[1], c[2]};
  };
  const auto danger = px(Vec3(0, -R, 0)), safe = px(Vec3(0, -R, 0.02)), plain = px(Vec3(0, -R, -0.025));
  EXPECT_GT(danger[0] - danger[1], 60) << "red near the dangerous node";
  EXPECT_GT(safe[1] - safe[0], 15) << "green near the safe node";
  EXPECT_GT(plain[2], plain[0]) << "neutral blue-grey far from the wire";
  EXPECT_LT(std::abs(plain[0] - plain[1]), 20);
  // Moving the wire away restores the neutral wall there (the halo follows the wire).
  s.wire_nodes = {Vec3(0, 0, -0.03), Vec3(0, 0, -0.029)};
  const Frame g = r.render_3d(s, cam, vs);
  const std::uint8_t* c = g.rgba.data() + (static_cast<std::size_t>(48) * cam.width + 48) * 4;
  EXPECT_LT(std::abs(int(c[0]) - int(c[1])), 20);
}

// Level of detail: a tube of ~30k facets gets a decimated lumen for far
// cameras; the coarse frame is close to the full one, close cameras use the
// full lumen, and the coarse wall follows the dent and shows the grade halo.
TEST(View3d, LevelOfDetailForFarCamerasFollowsDentAndGrade) {
  const double R = kTubeRadius, h = 0.35e-3;
  auto scene = tube_scene(h, 20, 115);
  const std::size_t full = scene->lumen.facets.size(), coarse = scene->lumen_lod.facets.size();
  ASSERT_GE(full, kLodMinFacets);
  EXPECT_LT(coarse, full / 2);
  EXPECT_GT(coarse, full / 5);
  // The coarse tube stays within a fraction of a voxel of the full one (both
  // approximate the same cylinder), and the error is no smaller than a sampled check.
  EXPECT_GT(scene->lumen_lod_error_m, 0.0);
  EXPECT_LT(scene->lumen_lod_error_m, 0.5 * h);
  double radial = 0.0;  // how far the coarse vertices are from the exact radius (the fine ones within MC error)
  for (const Vec3& v : scene->lumen_lod.vertices)
    if (std::abs(v.z()) < 0.03) radial = std::max(radial, std::abs(std::hypot(v.x(), v.y()) - R));
  EXPECT_LT(radial, 0.5 * h);
  Renderer r(scene);
  RenderSnapshot s;
  s.wire_nodes = {Vec3(0, -0.9 * R, 0.0), Vec3(0, 0, 0.02)};  // dangerous (towards the camera), safe
  View3dSettings vs;
  vs.hud = false;
  vs.wire_display_scale = 1e-3;  // hide the tube: only the wall shows colour
  vs.grade_halo_m = 3e-3;
  OrbitCamera cam;
  cam.width = 96;
  cam.height = 96;
  cam.distance_m = 0.1;  // ~1315 px/m: the coarse lumen's error spans < 1 px
  auto mean_diff = [](const Frame& a, const Frame& b) {
    double sum = 0;
    for (std::size_t i = 0; i < a.rgba.size(); ++i) sum += std::abs(int(a.rgba[i]) - int(b.rgba[i]));
    return sum / static_cast<double>(a.rgba.size());
  };
  const Frame lod = r.render_3d(s, cam, vs);
  EXPECT_TRUE(r.last_3d_used_lod());
  View3dSettings no_lod = vs;
  no_lod.lod_max_error_px = 0;
  const Frame ref = r.render_3d(s, cam, no_lod);
  EXPECT_FALSE(r.last_3d_used_lod());
  EXPECT_LT(mean_diff(lod, ref), 1.5) << "the coarse lumen looks like the full one from afar";
  // The grade halo on the coarse wall (as WallNearTheWireShowsItsGrade on the full one).
  vs.vessel_alpha = 1.0;
  const Frame halo = r.render_3d(s, cam, vs);
  ASSERT_TRUE(r.last_3d_used_lod());
  auto px = [&](const Frame& f, const Vec3& p) {
    const double fy = 1.0 / std::tan(0.5 * cam.fov_y_rad), depth = p.y() + cam.distance_m;
    const int x = static_cast<int>(std::lround((p.x() / depth * fy + 1) * 0.5 * cam.width - 0.5));
    const int y = static_cast<int>(std::lround((1 - p.z() / depth * fy) * 0.5 * cam.height - 0.5));
    const std::uint8_t* c = f.rgba.data() + (static_cast<std::size_t>(y) * cam.width + x) * 4;
    return std::array<int, 3>{c[0], c[1], c[2]};
  };
  const auto danger = px(halo, Vec3(0, -R, 0)), safe = px(halo, Vec3(0, -R, 0.02)), plain = px(halo, Vec3(0, -R, -0.025));
  EXPECT_GT(danger[0] - danger[1], 60) << "red near the dangerous node";
  EXPECT_GT(safe[1] - safe[0], 15) << "green near the safe node";
  EXPECT_GT(plain[2], plain[0]) << "neutral far from the wire";
  // A dent (3 mm into the wall facing the camera at z = −20 mm, Gaussian over 2 mm)
  // on the full lumen's vertices moves the coarse wall there; its removal restores
  // the frame exactly.
  RenderSnapshot dented = s;
  const Vec3 at(0, -R, -0.02);
  for (std::size_t i = 0; i < scene->lumen.vertices.size(); ++i) {
    const double q = (scene->lumen.vertices[i] - at).norm() / 2e-3;
    if (q < 3.0) dented.wall.push_back({static_cast<int>(i), Vec3(0, 3e-3 * std::exp(-q * q), 0)});
  }
  const Frame dent = r.render_3d(dented, cam, vs);
  ASSERT_TRUE(r.last_3d_used_lod());
  int changed_near = 0, changed_far = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const std::size_t i = (static_cast<std::size_t>(y) * cam.width + x) * 4;
      const bool differs = dent.rgba[i] != halo.rgba[i] || dent.rgba[i + 1] != halo.rgba[i + 1];
      const double wz = (0.5 - (y + 0.5) / cam.height) * 2.0 * std::tan(0.5 * cam.fov_y_rad) * (cam.distance_m - R);
      // The coarse facets are long along the tube's axis: a moved coarse vertex
      // tilts facets up to ~2 edges from the 6 mm dent.
      (std::abs(wz - at.z()) < 16e-3 ? changed_near : changed_far) += differs ? 1 : 0;
    }
  EXPECT_GT(changed_near, 10) << "the dent shows on the coarse wall";
  EXPECT_EQ(changed_far, 0) << "and only there";
  EXPECT_EQ(r.render_3d(s, cam, vs).rgba, halo.rgba);
  // The switch: the coarse lumen from the distance at which its error spans
  // lod_max_error_px pixels (f = (height/2) / tan(fov/2) px at unit depth) at
  // the lumen's nearest depth, the full one closer. The camera orbits the
  // origin, the tube's centre (symmetric about it), so that depth is the
  // distance − the bounding radius (the capsule's half length, 35 + 5 mm).
  Vec3 lo = scene->lumen.vertices.front(), hi = lo;
  for (const Vec3& v : scene->lumen.vertices) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  const Vec3 centre = 0.5 * (lo + hi);
  double rho = 0.0;
  for (const Vec3& v : scene->lumen.vertices) rho = std::max(rho, (v - centre).norm());
  EXPECT_NEAR(rho, 0.040, h);
  EXPECT_LT(centre.norm(), 1e-9);
  const double switch_m =
      rho + scene->lumen_lod_error_m * (0.5 * cam.height / std::tan(0.5 * cam.fov_y_rad)) / vs.lod_max_error_px;
  cam.distance_m = 1.05 * switch_m;
  r.render_3d(s, cam, vs);
  EXPECT_TRUE(r.last_3d_used_lod());
  cam.distance_m = 0.95 * switch_m;
  r.render_3d(s, cam, vs);
  EXPECT_FALSE(r.last_3d_used_lod());
}

// The far level of detail: coarser than the first (fewer facets, a larger
// measured error, still within a voxel of the full tube), drawn from the
// distance at which its own error spans lod_max_error_px pixels at the
// lumen's nearest depth (the first level just inside that), looking like the
// full lumen there, with the dent following on it and undone exactly.
TEST(View3d, FarLevelOfDetailFromFartherAndFollowsTheDent) {
  const double R = kTubeRadius, h = 0.35e-3;
  auto scene = tube_scene(h, 20, 115);
  const std::size_t full = scene->lumen.facets.size(), lod = scene->lumen_lod.facets.size(),
                    far = scene->lumen_lod_far.facets.size();
  ASSERT_GT(far, 0u);
  EXPECT_LT(far, 3 * lod / 4);
  EXPECT_GT(far, full / 12);
  EXPECT_GT(scene->lumen_lod_far_error_m, scene->lumen_lod_error_m);
  EXPECT_LT(scene->lumen_lod_far_error_m, h);
  Renderer r(scene);
  RenderSnapshot s;
  s.wire_nodes = {Vec3(0, -0.9 * R, 0.0), Vec3(0, 0, 0.02)};
  View3dSettings vs;
  vs.hud = false;
  vs.wire_display_scale = 1e-3;
  vs.grade_halo_m = 3e-3;
  vs.vessel_alpha = 1.0;
  OrbitCamera cam;
  cam.width = 96;
  cam.height = 96;
  const double rho = 0.040 + 0.5 * h;  // the tube's bounding radius (LevelOfDetailForFarCameras… checks it)
  const double f = 0.5 * cam.height / std::tan(0.5 * cam.fov_y_rad);
  const double switch_far = rho + scene->lumen_lod_far_error_m * f / vs.lod_max_error_px;
  const double switch_lod = rho + scene->lumen_lod_error_m * f / vs.lod_max_error_px;
  ASSERT_LT(1.03 * switch_lod, 0.97 * switch_far);
  cam.distance_m = 0.97 * switch_far;
  r.render_3d(s, cam, vs);
  EXPECT_EQ(r.last_3d_lod_level(), 1);
  cam.distance_m = 1.03 * switch_far;
  const Frame coarse = r.render_3d(s, cam, vs);
  EXPECT_EQ(r.last_3d_lod_level(), 2);
  EXPECT_TRUE(r.last_3d_used_lod());
  View3dSettings no_lod = vs;
  no_lod.lod_max_error_px = 0;
  const Frame ref = r.render_3d(s, cam, no_lod);
  EXPECT_EQ(r.last_3d_lod_level(), 0);
  double sum = 0;
  for (std::size_t i = 0; i < ref.rgba.size(); ++i) sum += std::abs(int(coarse.rgba[i]) - int(ref.rgba[i]));
  EXPECT_LT(sum / static_cast<double>(ref.rgba.size()), 1.5) << "the far level looks like the full lumen from there";
  // A dent (3 mm towards the camera's side, Gaussian over 2 mm) moves the far level's wall.
  RenderSnapshot dented = s;
  const Vec3 at(0, -R, -0.02);
  for (std::size_t i = 0; i < scene->lumen.vertices.size(); ++i) {
    const double q = (scene->lumen.vertices[i] - at).norm() / 2e-3;
    if (q < 3.0) dented.wall.push_back({static_cast<int>(i), Vec3(0, -3e-3 * std::exp(-q * q), 0)});
  }
  const Frame dent = r.render_3d(dented, cam, vs);
  ASSERT_EQ(r.last_3d_lod_level(), 2);
  EXPECT_NE(dent.rgba, coarse.rgba) << "the dent shows on the far level";
  EXPECT_EQ(r.render_3d(s, cam, vs).rgba, coarse.rgba) << "and is undone exactly";
}

// ---------------------------------------------------------------------------

TEST(Sinks, PngRoundTripAndNumberedFiles) {
  Frame f;
  f.width = 7;
  f.height = 5;
  for (int i = 0; i < 35; ++i) f.rgba.insert(f.rgba.end(), {std::uint8_t(i * 7), std::uint8_t(255 - i), std::uint8_t(i), 255});
  const auto png = encode_png(f);
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png[1], 'P');
  const Frame g = decode_png(png);
  EXPECT_EQ(g.width, 7);
  EXPECT_EQ(g.height, 5);
  EXPECT_EQ(g.rgba, f.rgba);
  const auto dir = std::filesystem::temp_directory_path() / ("endo_render_sink_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  PngSequenceSink sink(dir.string());
  EXPECT_EQ(sink.write(f), (dir / "frame_000001.png").string());
  EXPECT_EQ(sink.write(f), (dir / "frame_000002.png").string());
  EXPECT_EQ(read_png((dir / "frame_000002.png").string()).rgba, f.rgba);
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    ++files;
    EXPECT_EQ(e.path().extension(), ".png");  // no temporaries left
  }
  EXPECT_EQ(files, 2);
  std::filesystem::remove_all(dir);
  PngSequenceSink bad((dir / "missing").string());
  EXPECT_THROW(bad.write(f), InputError);
  EXPECT_THROW(decode_png(std::vector<std::uint8_t>{1, 2, 3, 4, 5, 6, 7, 8, 9}), InputError);
  std::vector<std::uint8_t> truncated(png.begin(), png.begin() + static_cast<long>(png.size() / 2));
  EXPECT_THROW(decode_png(truncated), InputError);
}

TEST(Hud, FontCoversTheHudAndDrawsItsBits) {
  for (char c : std::string("0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ .:-+/%()=_<>'#,")) EXPECT_NE(glyph_rows(c), nullptr) << c;
  EXPECT_EQ(glyph_rows('~'), nullptr);
  // Distinct glyphs for distinct characters.
  const std::string all = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ";
  for (std::size_t i = 0; i < all.size(); ++i)
    for (std::size_t j = i + 1; j < all.size(); ++j)
      EXPECT_FALSE(std::equal(glyph_rows(all[i]), glyph_rows(all[i]) + 7, glyph_rows(all[j]))) << all[i] << all[j];
  Frame f;
  f.width = 200;
  f.height = 40;
  f.rgba.assign(200 * 40 * 4, 0);
  const std::string text = "F 0.37 N";
  draw_text(f, 2, 2, text, 3, 10, 200, 30);
  int lit = 0, bits = 0;
  for (std::size_t i = 0; i < f.rgba.size(); i += 4) lit += f.rgba[i] == 10 && f.rgba[i + 1] == 200 && f.rgba[i + 2] == 30;
  for (char c : text)
    for (int r = 0; r < 7; ++r) bits += __builtin_popcount(glyph_rows(c)[r]);
  EXPECT_EQ(lit, bits * 9);
  EXPECT_EQ(text_width(text, 3), 8 * 18);
}

TEST(Hud, PrintedOnTheFrame) {
  Renderer& r = marker_renderer();
  RenderSnapshot s;
  s.carm = small_carm(0, 0);
  FluoroSettings fs = quiet();
  const Frame plain = r.render_fluoro(s, fs);
  fs.hud = true;
  const Frame hud = r.render_fluoro(s, fs);
  int changed_top = 0, changed_middle = 0;
  for (int y = 0; y < plain.height; ++y)
    for (int x = 0; x < plain.width; ++x) {
      const bool diff = grey(plain, x, y) != grey(hud, x, y);
      if (y < 40) changed_top += diff;
      else if (y < plain.height - 12) changed_middle += diff;
    }
  EXPECT_GT(changed_top, 100);
  EXPECT_EQ(changed_middle, 0);
}

// ---------------------------------------------------------------------------

TEST(Egl, MissingDeviceIsAClearError) {
  ContextParams p;
  p.platform = EglPlatform::Device;
  p.device_index = 999;
  try {
    GlContext ctx(p);
    FAIL() << "a context on EGL device 999";
  } catch (const RenderError& e) {
    // "eglQueryDevicesEXT: no EGL device 999 (1 device(s) found)" here; on a build without
    // device enumeration: "... EGL_EXT_platform_device / EGL_EXT_device_enumeration not available".
    const std::string msg = e.what();
    EXPECT_TRUE(msg.find("no EGL device 999") != std::string::npos || msg.find("not available") != std::string::npos)
        << msg;
  }
}

TEST(Egl, ContextIsOpenGlCoreOnSurfacelessMesa) {
  GlContext ctx;
  EXPECT_FALSE(ctx.renderer().empty());
  EXPECT_NE(std::getenv("LP_NUM_THREADS"), nullptr);  // set before the first EGL call
}

TEST(Inputs, BadCarmAndSnapshotAreRejected) {
  Renderer& r = marker_renderer();
  RenderSnapshot s;
  s.carm = small_carm(0, 0);
  s.carm.source_to_detector_m = 0.5;  // < SID
  EXPECT_THROW(r.render_fluoro(s, quiet()), InputError);
  s.carm = small_carm(0, 0);
  s.carm.pixels_u = 0;
  EXPECT_THROW(r.render_fluoro(s, quiet()), InputError);
  s.carm = small_carm(0, 0);
  s.wire_nodes = {Vec3(0, 0, std::nan(""))};
  EXPECT_THROW(r.render_fluoro(s, quiet()), InputError);
  EXPECT_THROW(make_scene({}, {}, {}, {}, {}), InputError);
}

}  // namespace
}  // namespace endo::render
