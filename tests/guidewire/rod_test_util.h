// Helpers for the guidewire tests: uniform wires, random configurations, and the
// analytic rigid geometry (straight tube, 90° bend) that stands in for the contact
// module: penalty f = k·penetration along the inward normal, K = k n nᵀ.
#pragma once

#include <cmath>
#include <random>

#include "engine/guidewire/device.h"
#include "engine/guidewire/rod.h"

namespace endo::guidewire::testing {

constexpr double kPi = 3.14159265358979323846;

// A straight uniform wire of free length L (n_free segments) beyond the sheath, plus
// one edge held in the sheath (the clamp): node 1 sits at the entry point.
inline RodModel clamped_wire(double L, int n_free, double E, double r, double rho, double dt,
                             double alpha = 0.0, double beta = 0.0) {
  DeviceParams p;
  p.name = "test wire";
  const double l = L / n_free;
  p.length = L + l;
  p.outer_diameter = 2.0 * r;
  p.core_radius = r;
  p.tip_radius = r;
  p.tip_length = 0.0;
  p.youngs_modulus = E;
  p.tip_youngs_modulus = E;
  p.density = rho;
  p.damping_mass = alpha;
  p.damping_stiffness = beta;
  p.friction = 0.0;
  Sheath sh;
  sh.entry_point = Vec3::Zero();
  sh.direction = Vec3::UnitX();
  sh.up = Vec3::UnitY();
  return make_rod_model(p, n_free + 2, dt, sh);
}

// Rigid straight tube along +x from the origin (radius R, wire radius rw): contact at
// every node whose surface leaves the tube.
inline void tube_contacts(const RodModel& m, const RodState& s, double R, double k, ContactSet& c) {
  c.clear();
  for (int i = 0; i < m.n_nodes; ++i) {
    const Vec3& x = s.x[static_cast<size_t>(i)];
    if (x.x() <= 0.0) continue;  // sheath side
    const Vec3 radial(0.0, x.y(), x.z());
    const double rho = radial.norm();
    const double rw = m.radius[static_cast<size_t>(std::min(i, m.n_edges() - 1))];
    const double pen = rho + rw - R;
    if (pen <= 0.0 || rho == 0.0) continue;
    const Vec3 n = -radial / rho;  // from the wall into the lumen
    c.force[static_cast<size_t>(i)] = k * pen * n;
    c.stiffness[static_cast<size_t>(i)] = k * n * n.transpose();
    c.normal[static_cast<size_t>(i)] = n;
  }
}

// Nearest point on a centerline made of: straight x ∈ [0, a], quarter circle of radius
// Rb turning from +x to +y (centre (a, Rb, 0)), straight up in +y from (a+Rb, Rb).
inline Vec3 bend_centerline_nearest(const Vec3& x, double a, double Rb) {
  const Vec3 c(a, Rb, 0.0);
  if (x.x() <= a && x.y() <= Rb) return Vec3(std::max(x.x(), 0.0), 0.0, 0.0);
  if (x.x() >= a && x.y() >= Rb) return Vec3(a + Rb, x.y(), 0.0);
  Vec3 d(x.x() - c.x(), x.y() - c.y(), 0.0);
  if (d.norm() == 0.0) d = Vec3(0.0, -1.0, 0.0);
  return c + Rb * d.normalized();
}

inline void bend_contacts(const RodModel& m, const RodState& s, double R, double a, double Rb, double k,
                          ContactSet& c) {
  c.clear();
  for (int i = 0; i < m.n_nodes; ++i) {
    const Vec3& x = s.x[static_cast<size_t>(i)];
    if (x.x() <= 0.0) continue;
    const Vec3 p = bend_centerline_nearest(x, a, Rb);
    const Vec3 radial = x - p;
    const double rho = radial.norm();
    const double rw = m.radius[static_cast<size_t>(std::min(i, m.n_edges() - 1))];
    const double pen = rho + rw - R;
    if (pen <= 0.0 || rho == 0.0) continue;
    const Vec3 n = -radial / rho;
    c.force[static_cast<size_t>(i)] = k * pen * n;
    c.stiffness[static_cast<size_t>(i)] = k * n * n.transpose();
    c.normal[static_cast<size_t>(i)] = n;
  }
}

inline double penalty_energy(const ContactSet& c) {
  double E = 0.0;
  for (size_t i = 0; i < c.force.size(); ++i) {
    const double k = c.stiffness[i].trace();
    if (k > 0.0) E += 0.5 * c.force[i].squaredNorm() / k;
  }
  return E;
}

}  // namespace endo::guidewire::testing
