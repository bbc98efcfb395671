// Synthetic CTA phantoms with analytic ground truth (issue 2 item 2).
//
// The project's own stand-in for the contrast CT of seed 0 II.A (512×512 slices,
// 0.683×0.683×0.7 mm): a renal phantom (abdominal aorta, both renal arteries, the
// iliac bifurcation; femoral approach) and an aortic-arch phantom (ascending
// aorta, arch, descending aorta, brachiocephalic trunk, left common carotid, left
// subclavian). Every vessel branch is an analytic C∞ space curve — a Bézier curve
// plus sinusoidal "tortuosity" terms — swept by a ball of smoothly varying radius.
// The lumen is the union of those balls over all branches, so every branch ends
// in a hemispherical cap and the lumen is one closed surface.
//
// Ground truth returned with the image:
//   truth_mask         voxel centre inside the lumen;
//   truth_centerline   points every ~0.25 mm of arclength along each branch, with
//                      the branch's exact radius, the curvature and torsion of the
//                      analytic curve (Frenet–Serret, see curve_frame_invariants),
//                      and the arclength.
//
// Branch names and order (CenterlineGraph convention: points run from the entry
// outwards; the root starts at the entry):
//   Renal:       0 "right_common_iliac"  root: from the entry (distal end, femoral
//                                        approach) up to the aortic bifurcation
//                1 "aorta"               from the bifurcation up to its cap below
//                                        the diaphragm (parent 0, its last point)
//                2 "left_common_iliac"   from the bifurcation down (parent 0, last)
//                3 "right_renal"         from the aorta at L1 to the right hilum
//                4 "left_renal"          from the aorta at L1–L2 to the left hilum
//   AorticArch:  0 "aorta"               root: from the entry (distal descending
//                                        aorta) over the arch down the ascending
//                                        aorta to its cap above the aortic valve
//                1 "brachiocephalic"     2 "left_common_carotid"
//                3 "left_subclavian"     (all parent 0)
// A child starts exactly at its parent's centerline point parent_point; its first
// points lie inside the parent's lumen, where the union's inscribed radius is the
// parent's, larger than the child's own radius that the truth reports.
//
// Image: LPS, metres, identity direction; the volume is centred on fov_center
// (default: the middle of the anatomy's nominal scan box, LPS (0,0,0)). Tissues:
// air outside an elliptic body, a subcutaneous fat layer, soft tissue, vertebral
// bodies (cortical shell, cancellous core) with intervertebral discs posterior to
// the vessels, and the contrast-filled lumen. Partial volume: each voxel's value is
// the mean over supersampling³ sub-voxel samples; then Gaussian noise
// (Marsaglia's polar method over std::mt19937_64, one generator per slice seeded
// from (seed, kind, slice)), so the same params give bit-identical voxels on the
// same binary, whatever the thread count.
//
// The lumen is built from the truth centerline itself: consecutive points are
// joined by cone-capped segments (balls along the chord, radius linear), whose
// union approximates the swept ball to the chord sagitta h²κ/8 (< 1 µm here).
// Generation is bake-time work and may use `threads` std::threads (each owns
// whole slabs of slices); nothing here is called from the 1 ms step.
//
// A window for segmentation follows from the levels: lower = (lumen + soft
// tissue)/2 = 195 HU (the 50 % partial-volume level), upper = (lumen +
// cancellous)/2 = 525 HU; the vessels keep ≥ 3 mm of soft tissue from bone.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>  // image.h calls Matrix3d::inverse() but includes only <Eigen/Core>

#include "engine/anatomy/centerline_graph.h"
#include "engine/anatomy/image.h"

namespace endo::anatomy {

enum class PhantomKind { Renal, AorticArch };

const char* phantom_kind_name(PhantomKind kind);

// Tissue intensities, Hounsfield units.
struct PhantomLevels {
  double lumen_hu = 350.0;        // contrast-filled arterial blood
  double soft_tissue_hu = 40.0;
  double fat_hu = -100.0;
  double air_hu = -1000.0;
  double cancellous_hu = 700.0;   // vertebral body core
  double cortical_hu = 1000.0;    // vertebral body shell and end plates
  double disc_hu = 80.0;          // intervertebral disc
};

struct PhantomParams {
  PhantomKind kind = PhantomKind::Renal;
  Eigen::Vector3d spacing{0.683e-3, 0.683e-3, 0.7e-3};  // m, > 0
  std::array<int, 3> size{512, 512, 400};               // voxels; must hold the anatomy
  Eigen::Vector3d fov_center{0.0, 0.0, 0.0};            // m, LPS point at the volume centre
  double noise_sigma_hu = 15.0;                         // Gaussian noise std, HU, ≥ 0
  std::uint64_t seed = 1;
  double tortuosity = 1.0;     // scales the sinusoidal wiggles of every branch, in [0, 3]
  int supersampling = 3;       // sub-voxel samples per axis for partial volume, 1..8
  double centerline_step = 0.25e-3;  // m, truth centerline point spacing, in (0, 1 mm]
  int threads = 2;             // worker threads for generation (bake time only), 1..16
  PhantomLevels levels;
};

// Tissue classes of the background (everything but the lumen).
enum class Tissue : std::uint8_t { Air, Fat, SoftTissue, Disc, Cancellous, Cortical };

struct Phantom {
  Volume volume;                      // HU
  Mask truth_mask;                    // 1 where the voxel centre is inside the lumen
  CenterlineGraph truth_centerline;
  Eigen::Vector3d entry_point = Eigen::Vector3d::Zero();      // m, first point of the root
  Eigen::Vector3d entry_direction = Eigen::Vector3d::UnitZ(); // unit tangent into the vessel
  // Physical points inside the lumen (the mid-arclength point of each branch),
  // named by branch, to seed segmentation.
  std::vector<std::pair<std::string, Eigen::Vector3d>> seeds;
  // Distal points the trainee navigates to: renal "left_renal", "right_renal",
  // "left_common_iliac"; arch "brachiocephalic", "left_common_carotid",
  // "left_subclavian", "aortic_root". Each is the last centerline point (the
  // centre of the branch's distal cap).
  std::vector<std::pair<std::string, Eigen::Vector3d>> targets;
  // Smallest gap between the lumen and the vertebral column, m (≥ 3 mm by
  // construction; make_phantom rejects a tortuosity that closes it).
  double lumen_to_bone_gap = 0.0;
};

// Throws endo::InputError naming the field ("PhantomParams.spacing", ...) for
// non-finite or non-positive values, out-of-range tortuosity/supersampling/noise,
// a grid too small to hold the anatomy with a 3 mm margin, or a tortuosity that
// makes a tube self-intersect, touch another branch or come within 3 mm of bone.
Phantom make_phantom(const PhantomParams& params);

// `base` with size and fov_center replaced by the smallest grid (at base.spacing)
// that holds the lumen (at base.tortuosity) and the vertebral bodies behind it,
// plus `margin` (m, ≥ 3 mm) on every side. For fast tests at coarse spacing.
PhantomParams cropped_phantom_params(PhantomParams base, double margin = 4e-3);

// Background tissue at a physical point (m, LPS) — the analytic tissue map that
// make_phantom samples, without the lumen.
Tissue phantom_background_tissue(PhantomKind kind, const Eigen::Vector3d& point);

// ---------------------------------------------------------------------------
// The analytic curves (exposed for tests and for other generators).
//
//   c(t) = Σ_i P_i B_{i,n}(t) + Σ_k ( s_k sin(ω_k t) + q_k cos(ω_k t) ),  t ∈ [0, 1]
//
// B_{i,n} the Bernstein polynomials (Bézier curve, Farin, "Curves and Surfaces
// for CAGD", ch. 4–5: derivatives by forward differences of the control points).
struct CurveWiggle {
  Eigen::Vector3d sin_amplitude = Eigen::Vector3d::Zero();  // s_k, m
  Eigen::Vector3d cos_amplitude = Eigen::Vector3d::Zero();  // q_k, m
  double omega = 0.0;                                       // ω_k, rad per unit t
};

struct AnalyticCurve {
  std::vector<Eigen::Vector3d> control_points;  // P_0 … P_n, n ≥ 1, m
  std::vector<CurveWiggle> wiggles;

  // c, c', c'', c''' at t (derivatives with respect to t).
  std::array<Eigen::Vector3d, 4> derivatives(double t) const;
  Eigen::Vector3d position(double t) const { return derivatives(t)[0]; }
  // Arclength from 0 to t (Gauss–Legendre, 8 points on 64 panels per unit t).
  double arclength(double t) const;
};

// Curvature κ = |c'×c''|/|c'|³ and torsion τ = (c'×c'')·c'''/|c'×c''|² of a
// regular space curve in any parametrisation (do Carmo, "Differential Geometry
// of Curves and Surfaces", §1-5 and exercise 12 of §1-5). τ = 0 where κ ≈ 0.
std::pair<double, double> curve_frame_invariants(const Eigen::Vector3d& d1, const Eigen::Vector3d& d2,
                                                 const Eigen::Vector3d& d3);

// Points every `step` (rounded so the last point is exactly at t = 1) of
// arclength along the curve, with radius r0 + (r1 − r0)·s/L, exact κ, τ, s.
std::vector<CenterlinePoint> sample_curve(const AnalyticCurve& curve, double radius_start,
                                          double radius_end, double step);

}  // namespace endo::anatomy
