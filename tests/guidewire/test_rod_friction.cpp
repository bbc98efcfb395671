// Known answers for the wall friction of the rod step (rod.h ContactSet: regularised
// Coulomb law f_t = −μ|f_n| v_t/sqrt(|v_t|² + v_s²), the same law on the surface spin):
//   - axial sliding under a known normal load: the sheath reaction equals
//     μ ΣN v/sqrt(v² + v_s²) (Coulomb μΣN for v ≫ v_s, viscous μΣN v/v_s for v ≪ v_s);
//   - spinning under a known normal load: the torque the sheath transmits equals the
//     friction torque μ N r per contact (same regularisation on the surface speed r ω);
//   - capstan (Euler–Eytelwein): a wire pulled around a rigid cylinder by θ carries
//     T₂ = T₁ e^{μθ} on the pulling side;
//   - rotation lag under wall friction: grows with μ and with the square of the length.
// Measurements use the rod's own elastic forces (rod_gradient), not the friction code.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "rod_test_util.h"

using namespace endo::guidewire;
using namespace endo::guidewire::testing;

namespace {

constexpr double kE = 60e9, kR = 0.3e-3, kRho = 6450.0;

double free_length(const RodModel& m) { return m.length() - m.arclength[1]; }  // largest insertion

// A known normal load N on every free node, alternating ±z so that the loads cancel
// (the wire is not pushed sideways; the zig-zag this imposes is ~1e-7 m for these
// loads, a node spacing of 5 mm and a nitinol core). Normals point along the load
// (from the "wall" into the lumen), so |f·n| = N.
void alternating_load(const RodModel& m, int held, double N, ContactSet& c) {
  c.clear();
  for (int k = held; k < m.n_nodes; ++k) {
    const double sgn = (k % 2 == 0) ? 1.0 : -1.0;
    const size_t kk = static_cast<size_t>(k);
    c.force[kk] = sgn * N * Vec3::UnitZ();
    c.normal[kk] = sgn * Vec3::UnitZ();
  }
}

// Elastic force the held part exerts on the free part: −Σ_free ∂E/∂q over the given
// component (x: axial force; θ: axial torque).
double sheath_reaction_axial(const RodModel& m, const RodState& s, int held) {
  std::vector<double> g(static_cast<size_t>(m.n_dofs()));
  rod_gradient(m, s, g);
  double F = 0.0;
  for (int k = held; k < m.n_nodes; ++k) F -= g[static_cast<size_t>(4 * k)];
  return F;
}
double sheath_reaction_torque(const RodModel& m, const RodState& s, int held) {
  std::vector<double> g(static_cast<size_t>(m.n_dofs()));
  rod_gradient(m, s, g);
  double T = 0.0;
  for (int e = held - 1; e < m.n_edges(); ++e) T -= g[static_cast<size_t>(4 * e + 3)];
  return T;
}

}  // namespace

TEST(RodFriction, AxialSlidingUnderKnownNormalLoad) {
  // 50 mm free (10 edges of 5 mm) behind one held edge; μ = 0.2, N = 1 mN per node,
  // v_s = 1 mm/s; no mass damping (α = 0: it would add α m v per node). Pushed (v > 0)
  // or pulled (v < 0) at constant speed by the sheath for 0.2 s, not far enough for a
  // node to leave or enter the sheath. In steady sliding every free node moves at v, so
  // the elastic force from the sheath balances the friction exactly:
  //   F = μ ΣN v / sqrt(v² + v_s²).
  RodModel m = clamped_wire(0.05, 10, kE, kR, kRho, 1e-3);
  m.friction_mu = 0.2;
  m.friction_velocity = 1e-3;
  const double N = 1e-3, l = m.rest_length[0];
  for (double v : {1e-4, 5e-4, 1e-3, 5e-3, 2e-2, -2e-2, -1e-4}) {
    const double d0 = free_length(m) - (v > 0 ? 0.95 : 0.1) * l;
    RodState s = make_rod_state(m, {d0, 0.0});
    const int held = sheath_held_nodes(m, d0);
    ContactSet c(m.n_nodes);
    alternating_load(m, held, N, c);
    double d = d0;
    for (int k = 0; k < 200; ++k) {
      d += v * m.dt;
      rod_step(m, s, {d, 0.0}, &c);
    }
    ASSERT_EQ(sheath_held_nodes(m, d), held);
    for (int k = held; k < m.n_nodes; ++k) ASSERT_NEAR(s.v[static_cast<size_t>(k)].x(), v, 1e-6 * std::abs(v));
    const double sumN = N * (m.n_nodes - held);
    const double expect = m.friction_mu * sumN * v / std::hypot(v, m.friction_velocity);
    EXPECT_NEAR(sheath_reaction_axial(m, s, held) / expect, 1.0, 1e-6) << "v " << v;
  }
}

TEST(RodFriction, CoulombAndViscousLimits) {
  // The two regimes of the regularised law, from the same measurement: ≥ 99.9 % of μΣN
  // at 25 v_s (1/sqrt(1 + 1/625) = 0.9992), and proportional to v (ratio of two speeds
  // within 0.5 %) well below v_s.
  RodModel m = clamped_wire(0.05, 10, kE, kR, kRho, 1e-3);
  m.friction_mu = 0.2;
  const double N = 1e-3, l = m.rest_length[0];
  auto force_at = [&](double v) {
    const double d0 = free_length(m) - 0.95 * l;
    RodState s = make_rod_state(m, {d0, 0.0});
    const int held = sheath_held_nodes(m, d0);
    ContactSet c(m.n_nodes);
    alternating_load(m, held, N, c);
    double d = d0;
    for (int k = 0; k < 150; ++k) rod_step(m, s, {d += v * m.dt, 0.0}, &c);
    return sheath_reaction_axial(m, s, held) / (m.friction_mu * N * (m.n_nodes - held));
  };
  const double fast = force_at(25 * m.friction_velocity);
  EXPECT_GT(fast, 0.999);
  EXPECT_LT(fast, 1.0);
  const double slow1 = force_at(0.02 * m.friction_velocity), slow2 = force_at(0.05 * m.friction_velocity);
  EXPECT_NEAR(slow2 / slow1, 2.5, 2.5 * 5e-3);
  EXPECT_NEAR(slow1, 0.02, 0.02 * 5e-3);
}

TEST(RodFriction, SpinFrictionTorqueUnderKnownNormalLoad) {
  // The same loaded wire turned by the sheath at ω (surface speed r ω) with no axial
  // motion: in steady rotation the twist the sheath transmits balances the friction
  // torque μ N r (r ω)/sqrt((r ω)² + v_s²) per loaded node; each node's torque goes half
  // to each adjacent edge, and all of it to the tip node's one edge:
  //   T = μ N r g(r ω) n_loaded.
  RodModel m = clamped_wire(0.05, 10, kE, kR, kRho, 1e-3);
  m.friction_mu = 0.2;
  const double N = 1e-3;
  const double d = free_length(m);
  const int held = sheath_held_nodes(m, d);
  ASSERT_EQ(held, 2);
  for (double omega : {1.0, 10.0, 50.0}) {
    RodState s = make_rod_state(m, {d, 0.0});
    ContactSet c(m.n_nodes);
    alternating_load(m, held, N, c);
    for (int k = 1; k <= 400; ++k) rod_step(m, s, {d, omega * k * m.dt}, &c);
    for (int e = held - 1; e < m.n_edges(); ++e) ASSERT_NEAR(s.omega[static_cast<size_t>(e)], omega, 1e-6 * omega);
    const double r = m.radius[0], vs = r * omega;
    const double n_loaded = m.n_nodes - held;
    const double expect = m.friction_mu * N * r * vs / std::hypot(vs, m.friction_velocity) * n_loaded;
    EXPECT_NEAR(sheath_reaction_torque(m, s, held) / expect, 1.0, 1e-6) << "omega " << omega;
  }
}

namespace {

// Rigid cylinder of axis z through (a, −R0, 0): the wire's centerline touches it at
// distance R0 (wire radius included), penalty k along the outward normal.
void cylinder_contacts(const RodModel& m, const RodState& s, int first, double a, double R0, double k,
                       ContactSet& c) {
  for (int i = first; i < m.n_nodes; ++i) {
    const Vec3& x = s.x[static_cast<size_t>(i)];
    const Vec3 r(x.x() - a, x.y() + R0, 0.0);
    const double rho = r.norm();
    const double pen = R0 - rho;
    if (pen <= 0.0 || rho == 0.0) continue;
    const Vec3 n = r / rho;
    c.force[static_cast<size_t>(i)] = k * pen * n;
    c.stiffness[static_cast<size_t>(i)] = k * n * n.transpose();
    c.normal[static_cast<size_t>(i)] = n;
  }
}

// Point at distance u ≥ 0 past the sheath tip along the path: straight along +x to the
// top of the cylinder (a, 0), a quarter turn around it, then straight down (−y).
Vec3 capstan_path(double u, double a, double R0) {
  if (u <= a) return {u, 0.0, 0.0};
  const double arc = 0.5 * kPi * R0;
  if (u <= a + arc) {
    const double phi = (u - a) / R0;
    return {a + R0 * std::sin(phi), -R0 + R0 * std::cos(phi), 0.0};
  }
  return {a + R0, -R0 - (u - a - arc), 0.0};
}

double edge_tension(const RodModel& m, const RodState& s, int e) {
  const size_t ee = static_cast<size_t>(e);
  return m.EA[ee] * ((s.x[ee + 1] - s.x[ee]).norm() / m.rest_length[ee] - 1.0);
}

}  // namespace

TEST(RodFriction, CapstanEulerEytelwein) {
  // A soft wire (E = 1 GPa, r = 0.2 mm) over a rigid cylinder (R0 = 30 mm) by θ = π/2,
  // tip loaded with T₁ = 0.5 N hanging down, pulled back through the sheath at
  // v = 20 v_s: the tension on the sheath side is T₂ = T₁ exp(μ g θ), g = v/sqrt(v²+v_s²)
  // (Euler–Eytelwein with the regularised coefficient μg; exp(μgθ) = 1.60). Deviations:
  // the polygonal wrap (turning Δθ = ℓ/R0 per node: relative μθΔθ²/12 ≈ 4e-5), and
  // bending stiffness: boundary layers λ = sqrt(EI/T) ≈ 1.2–1.6 mm at the arc ends turn
  // the tension by λ/R0 off the cylinder, but their point loads sqrt(EI T)/R0 carry the
  // same friction, so the ratio changes only at second order, ~(μλ/R0)² ≈ 2.5e-4.
  // Allowed: 2e-3 (measured: 2.4e-4).
  const double L = 0.12, a = 0.015, R0 = 0.03, F = 0.5;
  const int n_free = 120;  // ℓ = 1 mm
  RodModel m = clamped_wire(L, n_free, 1e9, 0.2e-3, kRho, 1e-3, 50.0, 0.0);
  m.friction_mu = 0.3;
  m.friction_velocity = 1e-3;
  const double d0 = L;  // fully inserted: node 1 at the sheath tip
  RodState s = make_rod_state(m, {d0, 0.0});
  const double cut = m.length() - d0;
  for (int k = 0; k < m.n_nodes; ++k) {
    const double u = m.arclength[static_cast<size_t>(k)] - cut;
    if (u > 0.0) s.x[static_cast<size_t>(k)] = capstan_path(u, a, R0);
  }
  rod_update_frames(m, s);
  ContactSet c(m.n_nodes);
  auto contacts = [&](const RodState& st) {
    c.clear();
    cylinder_contacts(m, st, 2, a, R0, 1e4, c);
    c.force.back() += Vec3(0.0, -F, 0.0);
  };
  for (int k = 0; k < 500; ++k) {  // settle under the tip load
    contacts(s);
    rod_step(m, s, s.input, &c);
  }
  const double v = 20 * m.friction_velocity;
  double d = d0;
  // Pull back 5.8 mm. A node enters the sheath every ℓ/v = 50 steps and is put at rest
  // spacing there, which jolts the stretched free wire (≈ 7 % in speed for a few tens of
  // steps; measured); 290 steps measure 40 steps after the last entry, 10 before the next.
  for (int k = 0; k < 290; ++k) {
    d -= v * m.dt;
    contacts(s);
    rod_step(m, s, {d, 0.0}, &c);
  }
  EXPECT_EQ(s.counters.nonfinite_guards, 0);
  // T₂ in the middle of the first straight span, T₁ in the hanging span.
  int e2 = -1, e1 = -1;
  for (int e = 0; e < m.n_edges(); ++e) {
    const Vec3 mid = 0.5 * (s.x[static_cast<size_t>(e)] + s.x[static_cast<size_t>(e) + 1]);
    if (e2 < 0 && mid.x() > 0.5 * a) e2 = e;
    if (e1 < 0 && mid.y() < -R0 - 0.01) e1 = e;
  }
  ASSERT_GE(e2, 0);
  ASSERT_GE(e1, 0);
  const double T1 = edge_tension(m, s, e1), T2 = edge_tension(m, s, e2);
  const double g = v / std::hypot(v, m.friction_velocity);
  EXPECT_NEAR(T1 / F, 1.0, 1e-3);
  EXPECT_NEAR(T2 / T1 / std::exp(m.friction_mu * g * kPi / 2), 1.0, 2e-3) << "T1 " << T1 << " T2 " << T2;
}

TEST(RodFriction, RotationLagGrowsWithLengthAndWallFriction) {
  // Issue 3 item 4 with wall friction instead of viscous drag: the loaded wire of the
  // spin test turned at ω (r ω = 10 v_s). In steady rotation the twist spring at node i
  // (stiffness GJ/ℓ) carries the friction torque on every edge beyond it: τ = μ N r g per
  // free edge (½τ from each end node) and ½τ more on the tip edge (the tip node's whole
  // share), so with K = n_edges − held loaded springs, spring j from the tip carrying
  // (j + ½)τ, the tip lags the first free edge by
  //   Δθ = τ ℓ/GJ · Σ_{j=1..K} (j + ½) = τ ℓ/GJ · K(K+2)/2   (∝ μ, and ∝ L² for a fixed spacing).
  double prev = 0.0;
  for (auto [n_free, mu] : {std::pair{10, 0.1}, {20, 0.1}, {20, 0.3}}) {
    RodModel m = clamped_wire(0.005 * n_free, n_free, kE, kR, kRho, 1e-3);
    m.friction_mu = mu;
    const double N = 1e-3, omega = 10 * m.friction_velocity / m.radius[0];
    const double d = free_length(m);
    const int held = sheath_held_nodes(m, d);
    RodState s = make_rod_state(m, {d, 0.0});
    ContactSet c(m.n_nodes);
    alternating_load(m, held, N, c);
    for (int k = 1; k <= 600; ++k) rod_step(m, s, {d, omega * k * m.dt}, &c);
    const double lag = s.theta[static_cast<size_t>(held - 1)] - s.theta.back();
    const double r = m.radius[0], vs = r * omega;
    const double tau = mu * N * r * vs / std::hypot(vs, m.friction_velocity);
    const int K = m.n_edges() - held;
    const double expect = tau * m.rest_length[0] / m.GJ[0] * K * (K + 2) / 2.0;
    EXPECT_NEAR(lag / expect, 1.0, 5e-5) << "n_free " << n_free << " mu " << mu;
    EXPECT_GT(lag, prev);
    prev = lag;
  }
}
