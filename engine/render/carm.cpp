// C-arm projection geometry (see carm.h for the conventions and their derivation).
#include "engine/render/carm.h"

#include <cmath>
#include <string>

#include "engine/error.h"

namespace endo::render {

CArmAxes carm_axes(double primary_rad, double secondary_rad) {
  // R(α, β) = R_z(α) R_x(−β) applied to d0 = (0,−1,0), u0 = (1,0,0), v0 = (0,0,−1) (carm.h).
  const double ca = std::cos(primary_rad), sa = std::sin(primary_rad);
  const double cb = std::cos(secondary_rad), sb = std::sin(secondary_rad);
  CArmAxes axes;
  axes.d = Vec3(sa * cb, -ca * cb, sb);
  axes.u = Vec3(ca, sa, 0.0);
  axes.v = Vec3(sa * sb, -ca * sb, -cb);
  return axes;
}

Vec3 carm_source(const CArm& carm) {
  return carm.isocenter - carm.source_to_isocenter_m * carm_axes(carm.primary_rad, carm.secondary_rad).d;
}

Vec3 carm_detector_center(const CArm& carm) {
  return carm.isocenter + (carm.source_to_detector_m - carm.source_to_isocenter_m) *
                              carm_axes(carm.primary_rad, carm.secondary_rad).d;
}

std::optional<Eigen::Vector2d> project_to_pixel(const CArm& carm, const Vec3& point) {
  const CArmAxes axes = carm_axes(carm.primary_rad, carm.secondary_rad);
  const Vec3 p = point - carm_source(carm);
  const double z = p.dot(axes.d);
  if (!(z > 0.0)) return std::nullopt;
  const double x = carm.source_to_detector_m * p.dot(axes.u) / z;
  const double y = carm.source_to_detector_m * p.dot(axes.v) / z;
  const double pitch_u = carm.detector_width_m / carm.pixels_u;
  const double pitch_v = carm.detector_height_m / carm.pixels_v;
  return Eigen::Vector2d(x / pitch_u + 0.5 * (carm.pixels_u - 1), y / pitch_v + 0.5 * (carm.pixels_v - 1));
}

void validate_carm(const CArm& c) {
  auto finite = [](double v) { return std::isfinite(v); };
  if (!finite(c.primary_rad) || !finite(c.secondary_rad))
    throw InputError("CArm.primary_rad/secondary_rad", "a non-finite angle", "finite radians");
  if (!c.isocenter.allFinite()) throw InputError("CArm.isocenter", "a non-finite point", "a finite LPS point (m)");
  if (!(c.source_to_isocenter_m > 0.0) || !finite(c.source_to_isocenter_m))
    throw InputError("CArm.source_to_isocenter_m", std::to_string(c.source_to_isocenter_m), "a finite value > 0 (m)");
  if (!(c.source_to_detector_m > c.source_to_isocenter_m) || !finite(c.source_to_detector_m))
    throw InputError("CArm.source_to_detector_m", std::to_string(c.source_to_detector_m),
                     "a finite value > source_to_isocenter_m = " + std::to_string(c.source_to_isocenter_m));
  if (!(c.detector_width_m > 0.0) || !(c.detector_height_m > 0.0) || !finite(c.detector_width_m) ||
      !finite(c.detector_height_m))
    throw InputError("CArm.detector_width_m/detector_height_m",
                     std::to_string(c.detector_width_m) + " x " + std::to_string(c.detector_height_m),
                     "finite sizes > 0 (m)");
  if (c.pixels_u < 1 || c.pixels_v < 1 || c.pixels_u > 8192 || c.pixels_v > 8192)
    throw InputError("CArm.pixels_u/pixels_v", std::to_string(c.pixels_u) + " x " + std::to_string(c.pixels_v),
                     "1..8192 pixels each");
}

bool same_projection(const CArm& a, const CArm& b) {
  return a.primary_rad == b.primary_rad && a.secondary_rad == b.secondary_rad &&
         a.source_to_isocenter_m == b.source_to_isocenter_m && a.source_to_detector_m == b.source_to_detector_m &&
         a.isocenter == b.isocenter && a.detector_width_m == b.detector_width_m &&
         a.detector_height_m == b.detector_height_m && a.pixels_u == b.pixels_u && a.pixels_v == b.pixels_v;
}

}  // namespace endo::render
