#include "engine/anatomy/phantom.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <thread>

#include <Eigen/Geometry>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

using Vec3 = Eigen::Vector3d;
constexpr double kMm = 1e-3;
constexpr double kPi = 3.14159265358979323846;
constexpr const char* kWhere = "PhantomParams";

std::string fmt(double v, int precision = 4) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", precision, v);
  return buf;
}
std::string fmt_mm(const Vec3& p) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "(%.1f, %.1f, %.1f) mm", p.x() / kMm, p.y() / kMm, p.z() / kMm);
  return buf;
}

// ---------------------------------------------------------------------------
// Anatomy tables (millimetres here, converted once to metres in build_branches).

struct WiggleSpec {
  int harmonic;   // ω = harmonic·π, so sin(ω t) vanishes at both ends of the branch
  Vec3 amp_mm;    // sine amplitude at tortuosity 1
};

struct BranchSpec {
  const char* name;
  int parent;              // index into the table, -1 for the root
  double origin_fraction;  // where on the parent it leaves, fraction of the parent's arclength
  std::vector<Vec3> control_mm;  // P_0 … P_n; P_0 of a child is replaced by the parent's point
  std::vector<WiggleSpec> wiggles;
  double r_start_mm, r_end_mm;
};

// Elliptic body (z-invariant) with a subcutaneous fat layer.
struct BodySpec {
  double cx, cy, a, b, fat;  // mm: centre, semi-axes (L–R, A–P), fat thickness
};

// Vertebral column: elliptic vertebral bodies stacked along z with discs between.
struct SpineSpec {
  double cx, cy, a, b;     // mm: centre and semi-axes of the cross-section
  double body_height;      // mm
  double disc_height;      // mm
  double z_phase;          // mm: z of the lower end plate of one vertebral body
  double cortical;         // mm: thickness of the cortical shell and end plates
};

struct AnatomySpec {
  std::vector<BranchSpec> branches;
  BodySpec body;
  SpineSpec spine;
  std::vector<std::pair<std::string, int>> targets;  // name, branch whose last point it is
};

// Renal phantom. Aorta slightly left of the midline, anterior to L1–L4; renal
// arteries leave at L1–L2 at ~75–85° to the aorta, slightly caudal, and run
// posterolaterally to the hila; bifurcation at L4 with ~60° between the common
// iliacs. The root is the right common iliac, entered from its distal end
// (femoral approach).
constexpr BodySpec kRenalBody{0.0, 10.0, 155.0, 115.0, 20.0};
constexpr SpineSpec kRenalSpine{0.0, 40.0, 21.0, 16.0, 26.0, 9.0, -133.0, 1.5};
constexpr BodySpec kArchBody{0.0, 10.0, 160.0, 120.0, 15.0};
constexpr SpineSpec kArchSpine{0.0, 62.0, 20.0, 15.0, 22.0, 6.0, -128.0, 1.5};

AnatomySpec renal_spec() {
  AnatomySpec a;
  a.body = kRenalBody;
  a.spine = kRenalSpine;
  a.branches = {
      {"right_common_iliac", -1, 0.0,
       {{-38, 12, -108}, {-26, 10, -88}, {-10, 5, -68}, {2, 2, -48}},
       {{1, {0, 1.5, 0}}, {2, {1.5, 0, 0}}},
       4.0, 4.8},
      {"aorta", 0, 1.0,
       {{2, 2, -48}, {3, 1, 0}, {4, 0, 60}, {2, 1, 120}},
       {{2, {3.0, 0, 0}}, {3, {0, 1.5, 0}}},
       10.2, 11.8},
      {"left_common_iliac", 0, 1.0,
       {{2, 2, -48}, {12, 5, -66}, {28, 9, -86}, {40, 12, -106}},
       {{1, {0, 1.5, 0}}, {2, {1.5, 0, 0}}},
       4.8, 4.0},
      {"right_renal", 1, 0.62,
       {{0, 0, 0}, {-16, 2, 53}, {-38, 10, 47}, {-62, 20, 44}},
       {{1, {0, 0, 2.0}}, {2, {0, 1.5, 0}}},
       2.9, 2.5},
      {"left_renal", 1, 0.58,
       {{0, 0, 0}, {20, 2, 47}, {40, 9, 42}, {62, 18, 40}},
       {{1, {0, 0, 2.0}}, {2, {0, 1.5, 0}}},
       2.9, 2.5},
  };
  a.targets = {{"left_renal", 4}, {"right_renal", 3}, {"left_common_iliac", 2}};
  return a;
}

// Aortic-arch phantom (a type I arch): descending aorta left-anterior of the
// thoracic spine, arch apex ~2 cm above the branch origins, ascending aorta right
// and anterior. The root is the whole aorta entered from its distal descending end.
AnatomySpec arch_spec() {
  AnatomySpec a;
  a.body = kArchBody;
  a.spine = kArchSpine;
  a.branches = {
      // A degree-16 Bézier whose control points sample (denser over the arch) a
      // descending leg, a semicircle of radius 34.5 mm and an ascending leg.
      {"aorta", -1, 0.0,
       {{22.00, 32.00, -118.00}, {22.00, 32.00, -64.25}, {22.00, 32.00, -10.50}, {22.00, 32.00, 43.25},
        {21.68, 31.44, 66.62},   {20.13, 28.70, 75.73},  {17.39, 23.87, 83.62},  {13.68, 17.33, 89.66},
        {9.30, 9.59, 93.38},     {4.58, 1.26, 94.49},    {-0.11, -7.02, 92.90},  {-4.40, -14.59, 88.75},
        {-7.95, -20.86, 82.34},  {-10.49, -25.34, 74.19}, {-11.83, -27.69, 64.93}, {-12.00, -28.00, 33.75},
        {-12.00, -28.00, -20.00}},
       {{2, {2.0, 0, 0}}, {3, {0, 1.5, 0}}},
       12.0, 14.0},
      {"brachiocephalic", 0, 0.685,
       {{0, 0, 0}, {-14, -14, 100}, {-24, -18, 112}, {-34, -20, 124}},
       {{1, {1.0, 0, 0}}},
       6.5, 6.0},
      {"left_common_carotid", 0, 0.645,
       {{0, 0, 0}, {0, -8, 104}, {6, -12, 115}, {10, -14, 126}},
       {{1, {1.0, 0, 0}}},
       4.4, 4.0},
      {"left_subclavian", 0, 0.605,
       {{0, 0, 0}, {20, 5, 102}, {36, 8, 112}, {56, 6, 116}},
       {{1, {0, 0, 1.5}}},
       5.0, 4.5},
  };
  a.targets = {{"brachiocephalic", 1}, {"left_common_carotid", 2}, {"left_subclavian", 3}, {"aortic_root", 0}};
  return a;
}

AnatomySpec anatomy_spec(PhantomKind kind) { return kind == PhantomKind::Renal ? renal_spec() : arch_spec(); }

// ---------------------------------------------------------------------------
// Background tissue predicates (metres). Shared by the per-point classifier and
// the factorised partial-volume fill so both give the same tissue everywhere.

struct Background {
  // body
  double bcx, bcy, ba, bb, bia, bib;
  // spine
  double scx, scy, sa, sb, sia, sib, body_h, period, z_phase, cortical;
};

Background make_background(const BodySpec& body, const SpineSpec& spine) {
  struct {
    BodySpec body;
    SpineSpec spine;
  } a{body, spine};
  Background g{};
  g.bcx = a.body.cx * kMm;
  g.bcy = a.body.cy * kMm;
  g.ba = a.body.a * kMm;
  g.bb = a.body.b * kMm;
  g.bia = (a.body.a - a.body.fat) * kMm;
  g.bib = (a.body.b - a.body.fat) * kMm;
  g.scx = a.spine.cx * kMm;
  g.scy = a.spine.cy * kMm;
  g.sa = a.spine.a * kMm;
  g.sb = a.spine.b * kMm;
  g.sia = (a.spine.a - a.spine.cortical) * kMm;
  g.sib = (a.spine.b - a.spine.cortical) * kMm;
  g.body_h = a.spine.body_height * kMm;
  g.period = (a.spine.body_height + a.spine.disc_height) * kMm;
  g.z_phase = a.spine.z_phase * kMm;
  g.cortical = a.spine.cortical * kMm;
  return g;
}
Background make_background(const AnatomySpec& a) { return make_background(a.body, a.spine); }

inline double ellipse_q(double x, double y, double cx, double cy, double a, double b) {
  const double u = (x - cx) / a, v = (y - cy) / b;
  return u * u + v * v;
}

// In-plane classes: 0 air, 1 fat, 2 soft tissue, 3 spine shell (cortical), 4 spine core.
inline int classify_xy(const Background& g, double x, double y) {
  if (ellipse_q(x, y, g.bcx, g.bcy, g.ba, g.bb) > 1.0) return 0;
  if (ellipse_q(x, y, g.bcx, g.bcy, g.bia, g.bib) > 1.0) return 1;
  if (ellipse_q(x, y, g.scx, g.scy, g.sa, g.sb) > 1.0) return 2;
  if (ellipse_q(x, y, g.scx, g.scy, g.sia, g.sib) > 1.0) return 3;
  return 4;
}
// Axial classes of the column: 0 disc, 1 end plate (cortical), 2 vertebral body interior.
inline int classify_z(const Background& g, double z) {
  double zl = std::fmod(z - g.z_phase, g.period);
  if (zl < 0) zl += g.period;
  if (zl >= g.body_h) return 0;
  if (zl < g.cortical || zl > g.body_h - g.cortical) return 1;
  return 2;
}
inline Tissue combine(int cxy, int cz) {
  switch (cxy) {
    case 0: return Tissue::Air;
    case 1: return Tissue::Fat;
    case 2: return Tissue::SoftTissue;
    default: break;
  }
  if (cz == 0) return Tissue::Disc;
  if (cxy == 3 || cz == 1) return Tissue::Cortical;
  return Tissue::Cancellous;
}
inline double tissue_hu(const PhantomLevels& L, Tissue t) {
  switch (t) {
    case Tissue::Air: return L.air_hu;
    case Tissue::Fat: return L.fat_hu;
    case Tissue::SoftTissue: return L.soft_tissue_hu;
    case Tissue::Disc: return L.disc_hu;
    case Tissue::Cancellous: return L.cancellous_hu;
    case Tissue::Cortical: return L.cortical_hu;
  }
  return L.soft_tissue_hu;
}

// ---------------------------------------------------------------------------
// Branch geometry.

struct BuiltBranch {
  AnalyticCurve curve;
  CenterlineBranch centerline;
};

std::vector<BuiltBranch> build_branches(const AnatomySpec& spec, double tortuosity, double step) {
  std::vector<BuiltBranch> out;
  out.reserve(spec.branches.size());
  for (const BranchSpec& b : spec.branches) {
    BuiltBranch bb;
    for (const Vec3& p : b.control_mm) bb.curve.control_points.push_back(p * kMm);
    for (const WiggleSpec& w : b.wiggles) {
      CurveWiggle cw;
      cw.sin_amplitude = w.amp_mm * kMm * tortuosity;
      cw.omega = w.harmonic * kPi;
      bb.curve.wiggles.push_back(cw);
    }
    bb.centerline.name = b.name;
    bb.centerline.parent = b.parent;
    if (b.parent >= 0) {
      const auto& pp = out[static_cast<std::size_t>(b.parent)].centerline.points;
      const int last = static_cast<int>(pp.size()) - 1;
      const int idx = std::clamp(static_cast<int>(std::lround(b.origin_fraction * last)), 0, last);
      bb.centerline.parent_point = idx;
      bb.curve.control_points[0] = pp[static_cast<std::size_t>(idx)].position;
    }
    bb.centerline.points = sample_curve(bb.curve, b.r_start_mm * kMm, b.r_end_mm * kMm, step);
    out.push_back(std::move(bb));
  }
  return out;
}

// Axis-aligned bounds of the lumen (union of the swept balls).
std::array<Vec3, 2> lumen_bounds(const std::vector<BuiltBranch>& branches) {
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 hi = -lo;
  for (const auto& b : branches)
    for (const auto& p : b.centerline.points) {
      lo = lo.cwiseMin(p.position - Vec3::Constant(p.radius));
      hi = hi.cwiseMax(p.position + Vec3::Constant(p.radius));
    }
  return {lo, hi};
}

// Distance from (x, y) to the ellipse boundary (cx, cy, a, b), by dense sampling
// of the boundary (error below a·(2π/N)²/8 ≈ 1e-4 mm for N = 4096); negative inside.
double distance_to_ellipse(double x, double y, double cx, double cy, double a, double b) {
  constexpr int N = 4096;
  double best = std::numeric_limits<double>::infinity();
  for (int n = 0; n < N; ++n) {
    const double th = 2.0 * kPi * n / N;
    const double ex = cx + a * std::cos(th), ey = cy + b * std::sin(th);
    best = std::min(best, std::hypot(x - ex, y - ey));
  }
  return ellipse_q(x, y, cx, cy, a, b) <= 1.0 ? -best : best;
}

// Derived checks on the geometry at this tortuosity: tubes regular (κ r < 0.9),
// branches apart from each other and from themselves, and ≥ 3 mm of soft tissue
// between lumen and bone. Returns the lumen-to-bone gap.
double check_geometry(const AnatomySpec& spec, const std::vector<BuiltBranch>& branches, double tortuosity) {
  const std::string where = std::string(kWhere) + ".tortuosity";
  for (const auto& b : branches)
    for (const auto& p : b.centerline.points)
      if (p.curvature * p.radius >= 0.9)
        throw InputError(where, fmt(tortuosity) + " bends " + b.centerline.name + " to a curvature radius of " +
                                    fmt(1.0 / p.curvature / kMm) + " mm at its radius " + fmt(p.radius / kMm) + " mm",
                         "a value whose tubes do not fold (curvature·radius < 0.9)");
  // Lumen to the vertebral column (an infinite elliptic cylinder bounds every
  // vertebral body and disc).
  const Background g = make_background(spec);
  double gap = std::numeric_limits<double>::infinity();
  for (const auto& b : branches)
    for (std::size_t i = 0; i < b.centerline.points.size(); i += 4) {
      const auto& p = b.centerline.points[i];
      const double coarse = std::hypot(p.position.x() - g.scx, p.position.y() - g.scy) - std::max(g.sa, g.sb);
      if (coarse - p.radius > gap) continue;
      gap = std::min(gap, distance_to_ellipse(p.position.x(), p.position.y(), g.scx, g.scy, g.sa, g.sb) - p.radius);
    }
  if (gap < 3.0 * kMm)
    throw InputError(where, fmt(tortuosity) + " brings the lumen within " + fmt(gap / kMm) + " mm of the spine",
                     "a value that keeps at least 3 mm of soft tissue between vessel and bone");
  // Free part of each branch: beyond where it leaves its parent's lumen.
  std::vector<double> free_from(branches.size(), 0.0);
  for (std::size_t k = 0; k < branches.size(); ++k) {
    const auto& c = branches[k].centerline;
    if (c.parent < 0) continue;
    const double rp = branches[static_cast<std::size_t>(c.parent)].centerline.points[static_cast<std::size_t>(c.parent_point)].radius;
    free_from[k] = 1.5 * rp + 2.0 * c.points.front().radius;
  }
  auto clearance = [](const CenterlinePoint& a, const CenterlinePoint& b) {
    return (a.position - b.position).norm() - a.radius - b.radius;
  };
  const double min_gap = 1.0 * kMm;
  for (std::size_t k = 0; k < branches.size(); ++k) {
    const auto& A = branches[k].centerline.points;
    // Within a branch: points far apart along the curve must be apart in space.
    double rmax = 0;
    for (const auto& p : A) rmax = std::max(rmax, p.radius);
    for (std::size_t i = 0; i < A.size(); i += 4)
      for (std::size_t j = i + 4; j < A.size(); j += 4)
        if (A[j].arclength - A[i].arclength > 4.0 * rmax && clearance(A[i], A[j]) < min_gap)
          throw InputError(where, fmt(tortuosity) + " makes " + branches[k].centerline.name + " touch itself",
                           "a value that keeps each branch clear of itself");
    for (std::size_t l = k + 1; l < branches.size(); ++l) {
      const auto& B = branches[l].centerline.points;
      const auto& ck = branches[k].centerline;
      const auto& cl = branches[l].centerline;
      const bool siblings = ck.parent >= 0 && ck.parent == cl.parent;
      // Near a junction the tubes overlap by design: compare only the free part
      // of a child (and of both siblings leaving the same point).
      const bool skip_a = siblings || ck.parent == static_cast<int>(l);
      const bool skip_b = siblings || cl.parent == static_cast<int>(k);
      for (std::size_t i = 0; i < A.size(); i += 2) {
        if (skip_a && A[i].arclength < free_from[k]) continue;
        for (std::size_t j = 0; j < B.size(); j += 2) {
          if (skip_b && B[j].arclength < free_from[l]) continue;
          if (clearance(A[i], B[j]) < min_gap)
            throw InputError(where,
                             fmt(tortuosity) + " makes " + ck.name + " touch " + cl.name + " near " +
                                 fmt_mm(A[i].position),
                             "a value that keeps branches at least 1 mm apart beyond their junctions");
        }
      }
    }
  }
  return gap;
}

// A cone-capped segment between consecutive truth centerline points: the union
// of balls whose centre runs along the chord and whose radius is linear in it
// (the polyline approximation of the swept ball; chord sagitta ≤ h²κ/8 ≈ 0.3 µm
// at h = 0.25 mm, κ = 1/25 mm).
struct Capsule {
  Vec3 a = Vec3::Zero(), ab = Vec3::Zero();
  double ra = 0, dr = 0, inv_len2 = 0;
  Vec3 mid = Vec3::Zero();
  double reach = 0;  // bounding-sphere radius around mid
  inline double sdf(const Vec3& x) const {
    const Vec3 p = x - a;
    const double h = std::clamp(p.dot(ab) * inv_len2, 0.0, 1.0);
    return (p - h * ab).norm() - (ra + h * dr);
  }
};

void validate(const PhantomParams& p) {
  auto bad = [](const std::string& field, const std::string& found, const std::string& expected) {
    throw InputError(std::string(kWhere) + "." + field, found, expected);
  };
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(p.spacing[a]) || p.spacing[a] <= 0)
      bad("spacing", "spacing[" + std::to_string(a) + "] = " + fmt(p.spacing[a]) + " m", "a finite spacing > 0 (metres)");
  for (int a = 0; a < 3; ++a)
    if (p.size[a] < 2)
      bad("size", "size[" + std::to_string(a) + "] = " + std::to_string(p.size[a]), "at least 2 voxels on every axis");
  const double voxels = double(p.size[0]) * double(p.size[1]) * double(p.size[2]);
  if (voxels > double(1u << 30))
    bad("size", fmt(voxels) + " voxels", "at most 2^30 voxels");
  if (!p.fov_center.allFinite()) bad("fov_center", "a non-finite coordinate", "a finite LPS point (m)");
  if (!std::isfinite(p.noise_sigma_hu) || p.noise_sigma_hu < 0)
    bad("noise_sigma_hu", fmt(p.noise_sigma_hu), "a finite standard deviation ≥ 0 HU");
  if (!std::isfinite(p.tortuosity) || p.tortuosity < 0 || p.tortuosity > 3)
    bad("tortuosity", fmt(p.tortuosity), "a finite scale in [0, 3]");
  if (p.supersampling < 1 || p.supersampling > 8)
    bad("supersampling", std::to_string(p.supersampling), "1..8 sub-voxel samples per axis");
  if (!std::isfinite(p.centerline_step) || p.centerline_step <= 0 || p.centerline_step > 1e-3)
    bad("centerline_step", fmt(p.centerline_step) + " m", "a step in (0, 1 mm]");
  if (p.threads < 1 || p.threads > 16) bad("threads", std::to_string(p.threads), "1..16");
  const PhantomLevels& L = p.levels;
  for (double v : {L.lumen_hu, L.soft_tissue_hu, L.fat_hu, L.air_hu, L.cancellous_hu, L.cortical_hu, L.disc_hu})
    if (!std::isfinite(v)) bad("levels", "a non-finite level", "finite HU levels");
}

ImageGeometry make_geometry(const PhantomParams& p) {
  ImageGeometry g;
  g.size = p.size;
  g.spacing = p.spacing;
  g.direction = Eigen::Matrix3d::Identity();
  for (int a = 0; a < 3; ++a) g.origin[a] = p.fov_center[a] - 0.5 * (p.size[a] - 1) * p.spacing[a];
  return g;
}

// Everything make_phantom needs per voxel, shared read-only by the workers.
struct FillContext {
  const PhantomParams* params = nullptr;
  ImageGeometry geom;
  Background bg{};
  std::vector<Capsule> capsules;
  std::vector<float> column_plain_hu;            // per (i, j): background HU of a column without spine
  std::vector<std::size_t> spine_columns;        // columns with in-plane spine sub-samples
  std::vector<double> column_out_hu;             // per (i, j): Σ body HU over in-plane sub-samples outside the spine
  std::vector<std::uint8_t> column_shell, column_core;  // per (i, j): in-plane spine sub-sample counts
  std::vector<std::array<std::uint8_t, 3>> slice_z;     // per k: counts of disc, end plate, body sub-samples
  std::vector<double> offsets;  // sub-sample offsets in units of spacing
  double band = 0.0;            // |sdf| beyond which a voxel is entirely in or out
  Volume* volume = nullptr;
  Mask* mask = nullptr;
};

struct SlabScratch {
  std::vector<double> dist, sub;
  std::vector<int> slot;
};

// Background of voxel (column col, slice k) by factorised supersampling: the
// sub-samples are the product of in-plane and axial classes, so their mean is
// a sum over class counts (exactly the mean of tissue_hu over all n³ samples).
inline double spine_column_hu(const FillContext& c, std::size_t col, int k) {
  const PhantomLevels& L = c.params->levels;
  const int n = c.params->supersampling;
  const auto& zc = c.slice_z[std::size_t(k)];
  const double nsh = c.column_shell[col], nco = c.column_core[col];
  const double ndisc = zc[0], nplate = zc[1], nbody = zc[2];
  const double sum = n * c.column_out_hu[col] + (nsh + nco) * ndisc * L.disc_hu + nsh * (nplate + nbody) * L.cortical_hu +
                     nco * (nplate * L.cortical_hu + nbody * L.cancellous_hu);
  return sum / (double(n) * n * n);
}

void fill_slab(const FillContext& c, int k0, int k1, SlabScratch& scratch) {
  const ImageGeometry& G = c.geom;
  const int nx = G.size[0], ny = G.size[1];
  const std::size_t plane = std::size_t(nx) * std::size_t(ny);
  const int n = c.params->supersampling;
  const int n3 = n * n * n;
  const PhantomLevels& L = c.params->levels;
  const Vec3 s = G.spacing, o = G.origin;
  float* vol = c.volume->voxels.data();
  std::uint8_t* msk = c.mask->voxels.data();

  // Background everywhere in the slab.
  for (int k = k0; k < k1; ++k) {
    std::copy(c.column_plain_hu.begin(), c.column_plain_hu.end(), vol + plane * std::size_t(k));
    for (std::size_t col : c.spine_columns) vol[plane * std::size_t(k) + col] = static_cast<float>(spine_column_hu(c, col, k));
  }

  // Capsules reaching into the slab, and their index bounding box.
  const double z_lo = o.z() + k0 * s.z(), z_hi = o.z() + (k1 - 1) * s.z();
  std::vector<const Capsule*> caps;
  int ia = nx, ib = -1, ja = ny, jb = -1;
  for (const Capsule& cap : c.capsules) {
    if (cap.mid.z() + cap.reach < z_lo || cap.mid.z() - cap.reach > z_hi) continue;
    caps.push_back(&cap);
    ia = std::min(ia, std::max(0, int(std::ceil((cap.mid.x() - cap.reach - o.x()) / s.x()))));
    ib = std::max(ib, std::min(nx - 1, int(std::floor((cap.mid.x() + cap.reach - o.x()) / s.x()))));
    ja = std::min(ja, std::max(0, int(std::ceil((cap.mid.y() - cap.reach - o.y()) / s.y()))));
    jb = std::max(jb, std::min(ny - 1, int(std::floor((cap.mid.y() + cap.reach - o.y()) / s.y()))));
  }
  if (caps.empty() || ia > ib || ja > jb) return;
  const int bx = ib - ia + 1, by = jb - ja + 1, bz = k1 - k0;
  const std::size_t bplane = std::size_t(bx) * std::size_t(by);
  const std::size_t count = bplane * std::size_t(bz);
  auto& dist = scratch.dist;
  auto& slot = scratch.slot;
  auto& sub = scratch.sub;
  dist.assign(count, std::numeric_limits<double>::infinity());
  slot.assign(count, -1);

  auto for_capsule_voxels = [&](const Capsule& cap, auto&& fn) {
    const double R = cap.reach;
    const int ka = std::max(k0, int(std::ceil((cap.mid.z() - R - o.z()) / s.z())));
    const int kb = std::min(k1 - 1, int(std::floor((cap.mid.z() + R - o.z()) / s.z())));
    const int j0 = std::max(ja, int(std::ceil((cap.mid.y() - R - o.y()) / s.y())));
    const int j1 = std::min(jb, int(std::floor((cap.mid.y() + R - o.y()) / s.y())));
    for (int k = ka; k <= kb; ++k) {
      const double z = o.z() + k * s.z(), dz = z - cap.mid.z();
      for (int j = j0; j <= j1; ++j) {
        const double y = o.y() + j * s.y(), dy = y - cap.mid.y();
        const double rem = R * R - dy * dy - dz * dz;
        if (rem < 0) continue;
        const double w = std::sqrt(rem);
        const int i0 = std::max(ia, int(std::ceil((cap.mid.x() - w - o.x()) / s.x())));
        const int i1 = std::min(ib, int(std::floor((cap.mid.x() + w - o.x()) / s.x())));
        const std::size_t row = bplane * std::size_t(k - k0) + std::size_t(bx) * std::size_t(j - ja);
        for (int i = i0; i <= i1; ++i) fn(row + std::size_t(i - ia), Vec3(o.x() + i * s.x(), y, z));
      }
    }
  };

  // Pass 1: signed distance to the union of capsules (the minimum) at voxel centres.
  for (const Capsule* cap : caps)
    for_capsule_voxels(*cap, [&](std::size_t v, const Vec3& x) {
      const double d = cap->sdf(x);
      if (d < dist[v]) dist[v] = d;
    });

  // Pass 2: voxels the surface may cross get sub-sample distances. A capsule can
  // be the minimum at a sub-sample only if its centre distance is within 2·band
  // of the minimum (the distance is Lipschitz with constant band/half-extent).
  if (n > 1) {
    int nb = 0;
    for (std::size_t v = 0; v < count; ++v)
      if (std::abs(dist[v]) <= c.band) slot[v] = nb++;
    sub.assign(std::size_t(nb) * std::size_t(n3), std::numeric_limits<double>::infinity());
    for (const Capsule* cap : caps)
      for_capsule_voxels(*cap, [&](std::size_t v, const Vec3& x) {
        if (slot[v] < 0) return;
        if (cap->sdf(x) > dist[v] + 2.0 * c.band) return;
        double* out = &sub[std::size_t(slot[v]) * std::size_t(n3)];
        int q = 0;
        for (int c3 = 0; c3 < n; ++c3)
          for (int c2 = 0; c2 < n; ++c2)
            for (int c1 = 0; c1 < n; ++c1, ++q) {
              const Vec3 y(x.x() + c.offsets[std::size_t(c1)] * s.x(), x.y() + c.offsets[std::size_t(c2)] * s.y(),
                           x.z() + c.offsets[std::size_t(c3)] * s.z());
              const double d = cap->sdf(y);
              if (d < out[q]) out[q] = d;
            }
      });
  }

  // Compose where the lumen reaches: lumen fraction × lumen HU + the rest × background.
  const double inv_n3 = 1.0 / n3;
  for (int k = k0; k < k1; ++k)
    for (int j = ja; j <= jb; ++j)
      for (int i = ia; i <= ib; ++i) {
        const std::size_t v = bplane * std::size_t(k - k0) + std::size_t(bx) * std::size_t(j - ja) + std::size_t(i - ia);
        const double d = dist[v];
        if (d > c.band && slot[v] < 0) continue;  // entirely outside: background stays
        const std::size_t gv = G.linear_index(i, j, k);
        if (d < 0) msk[gv] = 1;
        if (slot[v] < 0) {
          if (d < 0) vol[gv] = static_cast<float>(L.lumen_hu);  // entirely inside (n = 1: centre inside)
          continue;
        }
        // Boundary voxel: exact per-sub-sample composition.
        const double* ds = &sub[std::size_t(slot[v]) * std::size_t(n3)];
        double sum = 0;
        int q = 0;
        for (int c3 = 0; c3 < n; ++c3)
          for (int c2 = 0; c2 < n; ++c2)
            for (int c1 = 0; c1 < n; ++c1, ++q) {
              if (ds[q] < 0) {
                sum += L.lumen_hu;
              } else {
                const double x = o.x() + (i + c.offsets[std::size_t(c1)]) * s.x();
                const double y = o.y() + (j + c.offsets[std::size_t(c2)]) * s.y();
                const double z = o.z() + (k + c.offsets[std::size_t(c3)]) * s.z();
                sum += tissue_hu(L, combine(classify_xy(c.bg, x, y), classify_z(c.bg, z)));
              }
            }
        vol[gv] = static_cast<float>(sum * inv_n3);
      }
}

// Gaussian noise for slice k: Marsaglia's polar method (Marsaglia & Bray 1964)
// over a std::mt19937_64 seeded from (seed, kind, slice), two 32-bit uniforms
// per draw, so every slice is the same whatever order or thread makes it.
void add_noise_slice(const FillContext& c, int k) {
  const PhantomParams& p = *c.params;
  if (p.noise_sigma_hu == 0) return;
  std::seed_seq seq{std::uint32_t(p.seed & 0xffffffffu), std::uint32_t(p.seed >> 32), std::uint32_t(k),
                    std::uint32_t(p.kind == PhantomKind::Renal ? 1 : 2)};
  std::mt19937_64 gen(seq);
  const std::size_t plane = std::size_t(c.geom.size[0]) * std::size_t(c.geom.size[1]);
  float* v = c.volume->voxels.data() + plane * std::size_t(k);
  const double sigma = p.noise_sigma_hu;
  constexpr double kInv32 = 1.0 / 4294967296.0;
  for (std::size_t q = 0; q < plane; q += 2) {
    double u, w, r2;
    do {
      const std::uint64_t bits = gen();
      u = 2.0 * (double(bits & 0xffffffffu) + 0.5) * kInv32 - 1.0;
      w = 2.0 * (double(bits >> 32) + 0.5) * kInv32 - 1.0;
      r2 = u * u + w * w;
    } while (r2 >= 1.0);
    const double m = sigma * std::sqrt(-2.0 * std::log(r2) / r2);
    v[q] = static_cast<float>(v[q] + u * m);
    if (q + 1 < plane) v[q + 1] = static_cast<float>(v[q + 1] + w * m);
  }
}

}  // namespace

const char* phantom_kind_name(PhantomKind kind) { return kind == PhantomKind::Renal ? "renal" : "aortic_arch"; }

// ---------------------------------------------------------------------------
// Analytic curves.

std::array<Vec3, 4> AnalyticCurve::derivatives(double t) const {
  std::array<Vec3, 4> d{Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero()};
  // Bézier part: the m-th derivative is n!/(n−m)! Σ Δ^m P_i B_{i,n−m}(t) (Farin ch. 5),
  // each evaluated by de Casteljau.
  std::vector<Vec3> poly(control_points);
  const int n = static_cast<int>(control_points.size()) - 1;
  double factor = 1.0;
  for (int m = 0; m <= 3 && m <= n; ++m) {
    std::vector<Vec3> work(poly);
    for (int r = 1; r < static_cast<int>(work.size()); ++r)
      for (int i = 0; i + r < static_cast<int>(work.size()); ++i) work[std::size_t(i)] = (1 - t) * work[std::size_t(i)] + t * work[std::size_t(i) + 1];
    d[std::size_t(m)] = factor * work[0];
    // next difference polygon
    for (std::size_t i = 0; i + 1 < poly.size(); ++i) poly[i] = poly[i + 1] - poly[i];
    poly.pop_back();
    factor *= (n - m);
    if (poly.empty()) break;
  }
  for (const CurveWiggle& w : wiggles) {
    const double s = std::sin(w.omega * t), c = std::cos(w.omega * t), om = w.omega;
    d[0] += w.sin_amplitude * s + w.cos_amplitude * c;
    d[1] += om * (w.sin_amplitude * c - w.cos_amplitude * s);
    d[2] += -om * om * (w.sin_amplitude * s + w.cos_amplitude * c);
    d[3] += -om * om * om * (w.sin_amplitude * c - w.cos_amplitude * s);
  }
  return d;
}

namespace {
// 8-point Gauss–Legendre nodes and weights on [−1, 1] (Abramowitz & Stegun 25.4.30).
constexpr double kGLx[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                            0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
constexpr double kGLw[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
                            0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763};
double speed_integral(const AnalyticCurve& c, double a, double b) {
  const double h = 0.5 * (b - a), m = 0.5 * (a + b);
  double sum = 0;
  for (int q = 0; q < 8; ++q) sum += kGLw[q] * c.derivatives(m + h * kGLx[q])[1].norm();
  return sum * h;
}
constexpr int kPanels = 64;
}  // namespace

double AnalyticCurve::arclength(double t) const {
  double s = 0;
  const double dt = 1.0 / kPanels;
  int p = 0;
  for (; (p + 1) * dt <= t; ++p) s += speed_integral(*this, p * dt, (p + 1) * dt);
  if (p * dt < t) s += speed_integral(*this, p * dt, t);
  return s;
}

std::pair<double, double> curve_frame_invariants(const Vec3& d1, const Vec3& d2, const Vec3& d3) {
  const Vec3 b = d1.cross(d2);
  const double bn = b.norm(), sp = d1.norm();
  if (sp == 0) return {0.0, 0.0};
  const double kappa = bn / (sp * sp * sp);
  // τ is undefined on a straight piece; report 0 where |c'×c''| is at round-off level.
  if (bn <= 1e-12 * sp * d2.norm() || bn == 0) return {kappa, 0.0};
  return {kappa, b.dot(d3) / (bn * bn)};
}

std::vector<CenterlinePoint> sample_curve(const AnalyticCurve& curve, double radius_start, double radius_end,
                                          double step) {
  // Cumulative arclength at panel ends, then Newton on s(t) = target per point.
  std::vector<double> S(kPanels + 1, 0.0);
  const double dt = 1.0 / kPanels;
  for (int p = 0; p < kPanels; ++p) S[std::size_t(p) + 1] = S[std::size_t(p)] + speed_integral(curve, p * dt, (p + 1) * dt);
  const double L = S.back();
  const int segments = std::max(1, static_cast<int>(std::ceil(L / step - 1e-9)));
  std::vector<CenterlinePoint> pts(std::size_t(segments) + 1);
  int panel = 0;
  for (int q = 0; q <= segments; ++q) {
    const double target = L * q / segments;
    double t;
    if (q == 0) {
      t = 0.0;
    } else if (q == segments) {
      t = 1.0;
    } else {
      while (panel + 1 < kPanels && S[std::size_t(panel) + 1] < target) ++panel;
      const double t0 = panel * dt;
      t = t0 + dt * (target - S[std::size_t(panel)]) / (S[std::size_t(panel) + 1] - S[std::size_t(panel)]);
      for (int it = 0; it < 20; ++it) {
        const double f = S[std::size_t(panel)] + speed_integral(curve, t0, t) - target;
        const double fp = curve.derivatives(t)[1].norm();
        const double dtn = f / fp;
        t = std::clamp(t - dtn, t0, t0 + dt);
        if (std::abs(dtn) < 1e-15) break;
      }
    }
    const auto d = curve.derivatives(t);
    const auto [kappa, tau] = curve_frame_invariants(d[1], d[2], d[3]);
    CenterlinePoint& cp = pts[std::size_t(q)];
    cp.position = d[0];
    cp.arclength = target;
    cp.radius = radius_start + (radius_end - radius_start) * (q / double(segments));
    cp.curvature = kappa;
    cp.torsion = tau;
  }
  return pts;
}

Tissue phantom_background_tissue(PhantomKind kind, const Vec3& point) {
  const Background g = kind == PhantomKind::Renal ? make_background(kRenalBody, kRenalSpine)
                                                  : make_background(kArchBody, kArchSpine);
  return combine(classify_xy(g, point.x(), point.y()), classify_z(g, point.z()));
}

PhantomParams cropped_phantom_params(PhantomParams base, double margin) {
  if (!std::isfinite(margin) || margin < 3e-3)
    throw InputError("cropped_phantom_params: margin", fmt(margin) + " m", "a margin ≥ 3 mm");
  base.size = {2, 2, 2};
  validate(base);  // spacing, tortuosity, … (size is replaced below)
  const AnatomySpec spec = anatomy_spec(base.kind);
  const auto branches = build_branches(spec, base.tortuosity, base.centerline_step);
  auto [lo, hi] = lumen_bounds(branches);
  const Background g = make_background(spec);
  lo.x() = std::min(lo.x(), g.scx - g.sa);
  hi.x() = std::max(hi.x(), g.scx + g.sa);
  lo.y() = std::min(lo.y(), g.scy - g.sb);
  hi.y() = std::max(hi.y(), g.scy + g.sb);
  for (int a = 0; a < 3; ++a) {
    const double extent = hi[a] - lo[a] + 2.0 * margin;
    base.size[a] = static_cast<int>(std::ceil(extent / base.spacing[a])) + 1;
    base.fov_center[a] = 0.5 * (lo[a] + hi[a]);
  }
  return base;
}

Phantom make_phantom(const PhantomParams& params) {
  validate(params);
  const AnatomySpec spec = anatomy_spec(params.kind);
  std::vector<BuiltBranch> branches = build_branches(spec, params.tortuosity, params.centerline_step);

  // The grid must hold the lumen with a 3 mm margin (caps a few mm inside).
  const ImageGeometry geom = make_geometry(params);
  {
    const auto [lo, hi] = lumen_bounds(branches);
    const double margin = 3.0 * kMm;
    const char* axis = "xyz";
    for (int a = 0; a < 3; ++a) {
      const double f_lo = geom.origin[a] - 0.5 * params.spacing[a];
      const double f_hi = geom.origin[a] + (params.size[a] - 0.5) * params.spacing[a];
      if (lo[a] - margin < f_lo || hi[a] + margin > f_hi) {
        const int need = static_cast<int>(std::ceil((2.0 * std::max(params.fov_center[a] - lo[a], hi[a] - params.fov_center[a]) +
                                                      2.0 * margin) / params.spacing[a]));
        throw InputError(std::string(kWhere) + ".size",
                         "size[" + std::to_string(a) + "] = " + std::to_string(params.size[a]) + " voxels (" +
                             fmt((f_hi - f_lo) / kMm) + " mm at " + fmt(params.spacing[a] / kMm) + " mm) cannot hold the " +
                             phantom_kind_name(params.kind) + " lumen, which spans " + axis[a] + " ∈ [" + fmt(lo[a] / kMm) +
                             ", " + fmt(hi[a] / kMm) + "] mm, with a 3 mm margin",
                         "size[" + std::to_string(a) + "] ≥ " + std::to_string(need) +
                             " at this spacing and fov_center (or a coarser spacing)");
      }
    }
  }
  const double gap = check_geometry(spec, branches, params.tortuosity);

  Phantom ph;
  ph.lumen_to_bone_gap = gap;
  ph.volume.geometry = geom;
  ph.truth_mask.geometry = geom;
  ph.volume.voxels.assign(geom.voxel_count(), 0.0f);
  ph.truth_mask.voxels.assign(geom.voxel_count(), 0);

  FillContext c;
  c.params = &params;
  c.geom = geom;
  c.bg = make_background(spec);
  c.volume = &ph.volume;
  c.mask = &ph.truth_mask;
  const int n = params.supersampling;
  for (int q = 0; q < n; ++q) c.offsets.push_back((q + 0.5) / n - 0.5);  // cell-centred sub-samples
  // Lipschitz constant of the capsule distance: 1 + the steepest radius taper.
  double slope = 0;
  for (const auto& b : branches) {
    const auto& P = b.centerline.points;
    for (std::size_t q = 0; q + 1 < P.size(); ++q) {
      Capsule cap;
      cap.a = P[q].position;
      cap.ab = P[q + 1].position - P[q].position;
      cap.ra = P[q].radius;
      cap.dr = P[q + 1].radius - P[q].radius;
      const double len2 = cap.ab.squaredNorm();
      cap.inv_len2 = len2 > 0 ? 1.0 / len2 : 0.0;
      cap.mid = cap.a + 0.5 * cap.ab;
      slope = std::max(slope, std::abs(cap.dr) / std::sqrt(std::max(len2, 1e-300)));
      c.capsules.push_back(cap);
    }
  }
  const double half_extent = (0.5 - 0.5 / n) * params.spacing.norm();
  c.band = (1.0 + slope + 0.01) * half_extent;
  for (Capsule& cap : c.capsules)
    cap.reach = std::max(cap.ra, cap.ra + cap.dr) + 0.5 * std::sqrt(cap.ab.squaredNorm()) + c.band + 1e-9;

  // In-plane and axial background sub-sample tables.
  const int nx = geom.size[0], ny = geom.size[1], nz = geom.size[2];
  c.column_out_hu.assign(std::size_t(nx) * std::size_t(ny), 0.0);
  c.column_shell.assign(std::size_t(nx) * std::size_t(ny), 0);
  c.column_core.assign(std::size_t(nx) * std::size_t(ny), 0);
  c.column_plain_hu.assign(std::size_t(nx) * std::size_t(ny), 0.0f);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const std::size_t col = std::size_t(nx) * std::size_t(j) + std::size_t(i);
      for (int b2 = 0; b2 < n; ++b2)
        for (int b1 = 0; b1 < n; ++b1) {
          const double x = geom.origin.x() + (i + c.offsets[std::size_t(b1)]) * geom.spacing.x();
          const double y = geom.origin.y() + (j + c.offsets[std::size_t(b2)]) * geom.spacing.y();
          const int cls = classify_xy(c.bg, x, y);
          if (cls == 3) ++c.column_shell[col];
          else if (cls == 4) ++c.column_core[col];
          else c.column_out_hu[col] += tissue_hu(params.levels, combine(cls, 0));
        }
      c.column_plain_hu[col] = static_cast<float>(c.column_out_hu[col] / (double(n) * n));
      if (c.column_shell[col] + c.column_core[col] > 0) c.spine_columns.push_back(col);
    }
  c.slice_z.assign(std::size_t(nz), {0, 0, 0});
  for (int k = 0; k < nz; ++k)
    for (int b3 = 0; b3 < n; ++b3) ++c.slice_z[std::size_t(k)][std::size_t(classify_z(c.bg, geom.origin.z() + (k + c.offsets[b3]) * geom.spacing.z()))];

  // Slabs of slices, handed out to the workers; each slab then gets its noise.
  constexpr int kSlab = 8;
  const int slabs = (nz + kSlab - 1) / kSlab;
  std::atomic<int> next{0};
  auto worker = [&]() {
    SlabScratch scratch;
    for (int sidx = next++; sidx < slabs; sidx = next++) {
      const int k0 = sidx * kSlab, k1 = std::min(nz, k0 + kSlab);
      fill_slab(c, k0, k1, scratch);
      for (int k = k0; k < k1; ++k) add_noise_slice(c, k);
    }
  };
  const int nthreads = std::min(params.threads, slabs);
  if (nthreads <= 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    for (int t = 0; t < nthreads; ++t) pool.emplace_back(worker);
    for (auto& th : pool) th.join();
  }

  // Truth, entry, seeds, targets.
  for (auto& b : branches) ph.truth_centerline.branches.push_back(b.centerline);
  const auto& root = branches.front();
  ph.entry_point = root.centerline.points.front().position;
  ph.entry_direction = root.curve.derivatives(0.0)[1].normalized();
  for (const auto& b : ph.truth_centerline.branches)
    ph.seeds.emplace_back(b.name, b.points[b.points.size() / 2].position);
  for (const auto& [name, idx] : spec.targets)
    ph.targets.emplace_back(name, ph.truth_centerline.branches[std::size_t(idx)].points.back().position);
  return ph;
}

}  // namespace endo::anatomy
