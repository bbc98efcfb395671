#include "engine/contact/stability.h"

#include <cmath>

#include <Eigen/Dense>

namespace endo::contact {

double passivity_max_stiffness(double device_damping, double virtual_damping, double period) {
  // Colgate & Schenkel 1997: b > K T/2 + |B|.
  const double k = 2.0 * (device_damping - std::abs(virtual_damping)) / period;
  return k > 0.0 ? k : 0.0;
}

double sampled_loop_spectral_radius(double mass, double device_damping, double stiffness, double virtual_damping,
                                    double period) {
  const double a = device_damping / mass;
  const double T = period;
  const double one_minus_e = -std::expm1(-a * T);  // 1 − exp(−aT), exact for small aT
  const double e = 1.0 - one_minus_e;
  const double phi01 = one_minus_e / a;
  const double g0 = (T - one_minus_e / a) / (mass * a);
  const double g1 = one_minus_e / (mass * a);
  const double kx = stiffness + virtual_damping / T;  // u_k = −kx x_k + (B/T) x_{k−1}
  const double kp = virtual_damping / T;
  Eigen::Matrix3d M;
  M << 1.0 - g0 * kx, phi01, g0 * kp,  //
      -g1 * kx, e, g1 * kp,            //
      1.0, 0.0, 0.0;
  return M.eigenvalues().cwiseAbs().maxCoeff();
}

double sampled_stability_max_stiffness(double mass, double device_damping, double virtual_damping, double period) {
  if (!(mass > 0.0) || !(device_damping > 0.0) || !(period > 0.0)) return 0.0;
  auto stable = [&](double k) {
    return sampled_loop_spectral_radius(mass, device_damping, k, virtual_damping, period) < 1.0;
  };
  // K = 0 is marginal (a free mass has an eigenvalue 1); search upward from it.
  double hi = 1.0;
  while (stable(hi) && hi < 1e300) hi *= 2.0;
  double lo = 0.0;
  while (hi - lo > 1e-12 * hi) {
    const double mid = 0.5 * (lo + hi);
    if (stable(mid)) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  return lo;
}

}  // namespace endo::contact
