// C-arm projection geometry for the synthetic fluoroscopy (issue 5 item 2).
//
// Frame: patient LPS (x → patient Left, y → Posterior, z → Superior), metres.
// The patient lies supine; at primary = secondary = 0 (the AP view) the X-ray
// source is posterior (below the table) and the detector anterior.
//
// Angles (DICOM PS3.3 C.8.7.5, "Positioner Primary/Secondary Angle"):
//   primary   α  LAO+ / RAO−   rotation about the patient's long axis (z);
//                              LAO moves the detector to the patient's left;
//   secondary β  CRA+ / CAU−   tilt of the detector towards the head (CRA) or
//                              the feet (CAU), applied after the primary.
//
// Derivation. At 0/0 the unit vector from the isocentre to the detector is
// d0 = (0, −1, 0) (anterior), the image column axis (image right) u0 = (1, 0, 0)
// (patient left appears on the image right: the radiological display, as seen
// standing at the detector facing the source) and the image row axis (image
// down) v0 = (0, 0, −1) (feet at the bottom). The C-arm rotation is
//   R(α, β) = R_z(α) · R_x(−β),
// R_z(α) = [[cα, −sα, 0], [sα, cα, 0], [0, 0, 1]] (right-handed about +z),
// R_x(−β) = [[1, 0, 0], [0, cβ, sβ], [0, −sβ, cβ]]. Applied to the 0/0 axes:
//   d = R d0 = ( sα cβ, −cα cβ,  sβ)     LAO 90 → (1, 0, 0): detector at the left ✓
//                                        CRA 90 → (0, 0, 1): detector at the head ✓
//   u = R u0 = ( cα,     sα,     0 )     LAO 90 → posterior on the image right
//   v = R v0 = ( sα sβ, −cα sβ, −cβ)
// (u, v, d) is orthonormal with u · (v × d) = −1 (the display is the mirror of
// what the source "sees"; the renderer accounts for it).
//
// Projection (pinhole at the focal spot). Source S = c − SID·d, detector centre
// D = c + (SDD − SID)·d, c the isocentre. A point P projects along the ray from
// S: with p = P − S and depth z = p·d (> 0 in front of the source),
//   detector coordinates  x = SDD (p·u)/z,  y = SDD (p·v)/z   (m, from D),
//   pixel (continuous; pixel (i, j) has its centre at (i, j))
//     col = x / pitch_u + (W − 1)/2,   row = y / pitch_v + (H − 1)/2,
// pitch = detector size / pixel count. Row 0 is the top row of the image.
#pragma once

#include <optional>

#include <Eigen/Core>

namespace endo::render {

using Vec3 = Eigen::Vector3d;

struct CArm {
  double primary_rad = 0.0;    // α, LAO+ / RAO−
  double secondary_rad = 0.0;  // β, CRA+ / CAU−
  double source_to_isocenter_m = 0.80;  // SID (source–isocentre distance)
  double source_to_detector_m = 1.20;   // SDD (source–image distance)
  Vec3 isocenter = Vec3::Zero();        // m, LPS
  double detector_width_m = 0.30;       // along u
  double detector_height_m = 0.30;      // along v
  int pixels_u = 512;                   // image width
  int pixels_v = 512;                   // image height
};

// The rotated axes of the C-arm (see the derivation above).
struct CArmAxes {
  Vec3 d;  // isocentre → detector (the beam direction)
  Vec3 u;  // image right
  Vec3 v;  // image down
};
CArmAxes carm_axes(double primary_rad, double secondary_rad);

Vec3 carm_source(const CArm& carm);
Vec3 carm_detector_center(const CArm& carm);

// Continuous pixel (col, row) of P, or nullopt when P is not in front of the
// source (z ≤ 0). Not clipped to the detector.
std::optional<Eigen::Vector2d> project_to_pixel(const CArm& carm, const Vec3& point);

// Throws endo::InputError naming the field for non-finite values, SID ≤ 0,
// SDD ≤ SID, non-positive detector size or pixel counts outside [1, 8192].
void validate_carm(const CArm& carm);

// Same geometry, same angles and source position (so the same background
// projection can be reused)?
bool same_projection(const CArm& a, const CArm& b);

}  // namespace endo::render
