// Known answers for the discrete elastic rod and its implicit-Euler step
// (VERIFICATION.md A). Static cases run rod_step to equilibrium with a quasi-static
// time step (h = 0.5 s: the mass term M/h² is negligible and each step is a Newton
// step on the same energies); modal and stability cases use the step's Hessian.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <vector>

#include "rod_test_util.h"

using namespace endo::guidewire;
using namespace endo::guidewire::testing;

namespace {

constexpr double kE = 60e9, kR = 0.2e-3, kL = 0.1, kRho = 6450.0;
const double kEI = kE * kPi * std::pow(kR, 4) / 4.0;

// Runs quasi-static steps with a dead load ramped over `ramp` steps, then held.
template <class LoadFn>
void settle(const RodModel& m, RodState& s, int ramp, int hold, LoadFn&& load) {
  ContactSet c(m.n_nodes);
  const RodInput in = s.input;
  for (int k = 1; k <= ramp + hold; ++k) {
    c.clear();
    load(std::min(1.0, static_cast<double>(k) / ramp), s, c);
    rod_step(m, s, in, &c);
  }
}

double free_length_input(const RodModel& m) { return m.length() - m.arclength[1]; }

// The clamped end of a discrete elastic rod is the boundary of the clamp node's Voronoi
// region, half an edge inside the sheath (node 1 bends over [s_1 − ℓ/2, s_1 + ℓ/2], the
// midpoint rule). A continuum cantilever of length L is therefore the rod whose n free
// edges have ℓ = L/(n + ½), clamped at x_1 − ℓ/2; the discrete tip deflection under a
// small tip load, Fℓ³n(n+1)(2n+1)/(6EI), then matches F L³/(3EI) to O(1/n²).
RodModel cantilever(double L, int n, double dt, double alpha = 0.0) {
  return clamped_wire(L * n / (n + 0.5), n, kE, kR, kRho, dt, alpha, 0.0);
}
Vec3 clamp_point(const RodModel& m, const RodState& s) {
  return s.x[1] - 0.5 * m.rest_length[0] * Vec3::UnitX();
}

}  // namespace

TEST(RodVerification, StiffnessesFromMaterial) {
  // EI = Eπr⁴/4 = 7.5398e-5 N·m² (seed 0 prints Eπr²/4: misprint)
  const RodModel m = clamped_wire(kL, 10, kE, kR, kRho, 1e-3);
  EXPECT_NEAR(m.EI[0], 7.5398e-5, 1e-9);
  EXPECT_DOUBLE_EQ(m.EA[0], kE * kPi * kR * kR);
  EXPECT_DOUBLE_EQ(m.GJ[0], kE / (2 * 1.33) * kPi * std::pow(kR, 4) / 2.0);
}

TEST(RodVerification, RingBendingEnergyExact) {
  // Regular N-gon ring of length L, straight rest shape: 2·EI·N²·tan²(π/N)/L.
  const double expect_over_EI_L[] = {24.000, 21.11456, 19.75220};
  const int Ns[] = {6, 10, 100};
  for (int t = 0; t < 3; ++t) {
    const int N = Ns[t];
    const double L = 0.3, EI = 2.5e-5, l = L / N;
    RodModel m;
    m.n_nodes = N + 2;  // nodes 0 … N+1 with x_N = x_0, x_{N+1} = x_1: N bending sites
    for (int k = 0; k < N + 2; ++k) m.arclength.push_back(k * l);
    m.rest_length.assign(N + 1, l);
    m.EA.assign(N + 1, 1.0);
    m.EI.assign(N + 1, EI);
    m.GJ.assign(N + 1, 1.0);
    m.radius.assign(N + 1, 1e-4);
    m.inertia.assign(N + 1, 1e-9);
    m.mass.assign(N + 2, 1e-3);
    m.kappa_bar.assign(N + 2, Eigen::Vector2d::Zero());
    RodState s = make_rod_state(m, {m.length(), 0.0});
    const double Rc = l / (2.0 * std::sin(kPi / N));
    for (int k = 0; k < N + 2; ++k) {
      const double a = 2.0 * kPi * k / N;
      s.x[k] = Vec3(Rc * std::sin(a), Rc * (1.0 - std::cos(a)), 0.0);
    }
    rod_update_frames(m, s);
    const double exact = 2.0 * EI * N * N * std::pow(std::tan(kPi / N), 2) / L;
    const RodEnergy E = rod_energy(m, s);
    EXPECT_NEAR(E.bend / exact, 1.0, 1e-9) << "N = " << N;
    EXPECT_NEAR(exact / (EI / L), expect_over_EI_L[t], 1e-5);
  }
}

TEST(RodVerification, UniformTwistEnergyExact) {
  // Straight rod, N nodes (N−1 edges = material frames), end frames clamped with total
  // twist Φ between the first and the last edge. The N−2 interior nodes share it
  // equally (the free θ's minimise E), m = Φ/(N−2), l̄ = 2ℓ:
  //   E = (N−2)·GJ·(Φ/(N−2))²/(2ℓ) = GJ Φ²/(2(N−2)ℓ),
  // which is VERIFICATION.md's GJΦ²/(2(N−1)ℓ) with its N counting the frames (N−1 here).
  for (int N : {5, 12, 40}) {
    const RodModel m = clamped_wire(0.05, N - 2, kE, kR, kRho, 1e-3);
    RodState s = make_rod_state(m, {free_length_input(m), 0.0});
    ASSERT_EQ(m.n_nodes, N);
    const double Phi = 2.7, l = m.rest_length[0];
    for (int e = 0; e < N - 1; ++e) s.theta[e] = Phi * e / (N - 2);
    const double exact = m.GJ[0] * Phi * Phi / (2.0 * (N - 2) * l);
    EXPECT_NEAR(rod_energy(m, s).twist / exact, 1.0, 1e-9);
    EXPECT_NEAR(rod_energy(m, s).bend, 0.0, 1e-20);
    // equilibrium: no torque on the interior edges
    std::vector<double> g(m.n_dofs());
    rod_gradient(m, s, g);
    for (int e = 1; e < N - 2; ++e) EXPECT_NEAR(g[4 * e + 3], 0.0, 1e-9 * m.GJ[0] * Phi / l);
  }
}

TEST(RodVerification, UniformTwistReachedByTheStep) {
  // The sheath turns the proximal frame by Φ; the distal edge is held by a stiff
  // torsional... (no distal clamp exists) — instead: free distal end relaxes to zero
  // twist, i.e. the whole wire turns rigidly by Φ (rotation transmission in free space).
  const RodModel m = clamped_wire(0.05, 20, kE, kR, kRho, 1e-3, 20.0, 0.0);
  RodState s = make_rod_state(m, {free_length_input(m), 0.0});
  for (int k = 0; k < 400; ++k) rod_step(m, s, {free_length_input(m), 1.3}, nullptr);
  for (double th : s.theta) EXPECT_NEAR(th, 1.3, 1e-6);
  EXPECT_LT(rod_energy(m, s).twist, 1e-12);
}

TEST(RodVerification, ImplicitEulerOscillator) {
  // 1-D oscillator k = 100, m = 1, h = 0.01, x0 = 1, v0 = 0: the stretch spring of the
  // last edge (EA/|ē| = k), the last node's mass m; the other nodes held by the sheath.
  // (|ē| = 10 keeps the spring far from the transverse instability of a strongly
  // compressed edge, whose stiffness EAε/|e| would otherwise trigger the substep fallback.)
  RodModel m = clamped_wire(10.0, 1, kE, kR, kRho, 0.01);
  ASSERT_EQ(m.n_nodes, 3);
  m.EA[1] = 100.0 * m.rest_length[1];
  m.mass[2] = 1.0;
  RodState s = make_rod_state(m, {free_length_input(m), 0.0});
  const Vec3 rest = s.x[2];
  s.x[2] += Vec3::UnitX();
  auto energy = [&] { return rod_kinetic_energy(m, s) + rod_energy(m, s).total(); };
  const double E0 = energy();
  EXPECT_NEAR(E0, 50.0, 1e-9);
  for (int k = 0; k < 100; ++k) rod_step(m, s, s.input, nullptr);
  EXPECT_NEAR((s.x[2] - rest).x(), -0.520867, 1e-6);
  EXPECT_NEAR(energy() / E0, 0.369711, 1e-6);
  EXPECT_NEAR(energy() / E0, std::pow(1.0 / 1.01, 100), 1e-6);
}

TEST(RodVerification, SmallLoadCantilever) {
  // F L³/(3EI) = 4.421 mm for 1 mN, within 1 % at ≥ 50 nodes.
  const RodModel m = cantilever(kL, 60, 0.5);
  RodState s = make_rod_state(m, {free_length_input(m), 0.0});
  settle(m, s, 1, 30, [&](double a, const RodState&, ContactSet& c) { c.force.back() = Vec3(0, -1e-3 * a, 0); });
  const double defl = -s.x.back().y();
  EXPECT_NEAR(1e-3 * kL * kL * kL / (3 * kEI), 4.421e-3, 1e-6);
  EXPECT_NEAR(defl / 4.421e-3, 1.0, 0.01) << defl;
  EXPECT_EQ(s.counters.nonfinite_guards, 0);
}

TEST(RodVerification, LargeDeflectionElastica) {
  // Bisshopp & Drucker 1945, dead vertical tip load, α = P L²/EI.
  struct Row { double alpha, defl, shorten, angle; };
  const Row rows[] = {{1, 0.30172, 0.05643, 0.46135},
                      {2, 0.49346, 0.16064, 0.78175},
                      {5, 0.71379, 0.38763, 1.21537},
                      {10, 0.81061, 0.55500, 1.43029}};
  const RodModel m = cantilever(kL, 100, 0.5);
  for (const Row& r : rows) {
    RodState s = make_rod_state(m, {free_length_input(m), 0.0});
    const double P = r.alpha * kEI / (kL * kL);
    settle(m, s, 20, 40, [&](double a, const RodState&, ContactSet& c) { c.force.back() = Vec3(0, -P * a, 0); });
    const Vec3 tip = s.x.back() - clamp_point(m, s);
    const Vec3 te = (s.x.back() - s.x[s.x.size() - 2]).normalized();
    EXPECT_NEAR(-tip.y() / kL / r.defl, 1.0, 0.01) << "alpha " << r.alpha;
    EXPECT_NEAR((kL - tip.x()) / kL / r.shorten, 1.0, 0.01) << "alpha " << r.alpha;
    EXPECT_NEAR(std::atan2(-te.y(), te.x()) / r.angle, 1.0, 0.01) << "alpha " << r.alpha;
    EXPECT_EQ(s.counters.nonfinite_guards, 0);
  }
}

namespace {
// Free dofs of a wire held by the sheath (nodes 0, 1 and edge 0 prescribed).
std::vector<int> free_dofs(const RodModel& m) {
  std::vector<int> f;
  const int held = sheath_held_nodes(m, free_length_input(m));
  for (int d = 0; d < m.n_dofs(); ++d) {
    const int k = d / 4;
    const bool theta = d % 4 == 3;
    if ((!theta && k < held) || (theta && k + 1 < held)) continue;
    f.push_back(d);
  }
  return f;
}
Eigen::MatrixXd restrict(const Eigen::MatrixXd& A, const std::vector<int>& f) {
  Eigen::MatrixXd B(f.size(), f.size());
  for (size_t a = 0; a < f.size(); ++a)
    for (size_t b = 0; b < f.size(); ++b) B(a, b) = A(f[a], f[b]);
  return B;
}
}  // namespace

TEST(RodVerification, PureEndMomentCircularArc) {
  // A conservative end moment M about z on the last edge, potential V = −M ψ(e_last),
  // ψ = atan2(e_y, e_x) (its force is the couple ±M/|e| ⊥ e). A follower couple has no
  // potential, so the elastic Hessian alone is indefinite at the bent equilibrium; this
  // static case is therefore solved by Newton's method on the rod's own energy,
  // gradient and Hessian (the ones the step uses) plus V, with load increments.
  // Continuum: a circular arc of angle M L/EI. Discrete exact: every node carries M, so
  // every turning angle φ solves dE_i/dφ = 2EI tan(φ/2)/(ℓ cos²(φ/2)) = M
  // (E_i = EI (2 tan(φ/2))²/(2ℓ)): the nodes lie on a regular polygon arc.
  const int n = 100;
  const RodModel m = clamped_wire(kL, n, kE, kR, kRho, 1e-3);
  const double l = m.rest_length[0];
  const std::vector<int> f = free_dofs(m);
  const int N = m.n_nodes, a0 = 4 * (N - 2), a1 = 4 * (N - 1);
  for (double frac : {0.25, 1.0}) {
    const double M = frac * 2.0 * kPi * kEI / kL;
    RodState s = make_rod_state(m, {free_length_input(m), 0.0});
    std::vector<double> g(m.n_dofs());
    double last = 1.0;
    for (int inc = 1; inc <= 5; ++inc) {
      const double Mi = M * inc / 5.0;
      for (int it = 0; it < 40; ++it) {
        rod_gradient(m, s, g);
        Eigen::MatrixXd H = rod_hessian_dense(m, s);
        const Vec3 e = s.x[N - 1] - s.x[N - 2];
        const Vec3 eh = e.normalized(), p = Vec3::UnitZ().cross(eh);
        const Vec3 gV = -Mi * p / e.norm();                                // ∂V/∂e
        const Mat3 HV = Mi / e.squaredNorm() * (p * eh.transpose() + eh * p.transpose());
        for (int c = 0; c < 3; ++c) {
          g[a1 + c] += gV(c);
          g[a0 + c] -= gV(c);
        }
        H.block<3, 3>(a1, a1) += HV;
        H.block<3, 3>(a0, a0) += HV;
        H.block<3, 3>(a0, a1) -= HV;
        H.block<3, 3>(a1, a0) -= HV;
        Eigen::VectorXd gf(f.size());
        for (size_t q = 0; q < f.size(); ++q) gf(q) = g[f[q]];
        const Eigen::VectorXd dq = restrict(H, f).ldlt().solve(-gf);
        for (size_t q = 0; q < f.size(); ++q) {
          const int d = f[q];
          if (d % 4 == 3) s.theta[d / 4] += dq(q);
          else s.x[d / 4](d % 4) += dq(q);
        }
        rod_update_frames(m, s);
        last = dq.cwiseAbs().maxCoeff();
        if (last < 1e-14 * kL) break;
      }
    }
    ASSERT_LT(last, 1e-12 * kL);
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 200; ++it) {
      const double ph = 0.5 * (lo + hi);
      (2 * kEI * std::tan(ph / 2) / (l * std::pow(std::cos(ph / 2), 2)) < M ? lo : hi) = ph;
    }
    const double phi = 0.5 * (lo + hi);
    for (int i = 1; i + 1 < m.n_nodes; ++i) {
      const Vec3 a = s.x[i] - s.x[i - 1], b = s.x[i + 1] - s.x[i];
      const double turn = std::atan2(a.cross(b).z(), a.dot(b));
      // (1e-4: κb uses rest lengths, so bending loads the edges axially and they stretch slightly)
      ASSERT_NEAR(turn / phi, 1.0, 1e-4) << "node " << i << " frac " << frac;
    }
    // continuum arc angle M L/EI within 1 %
    const Vec3 te = s.x.back() - s.x[s.x.size() - 2];
    double ang = std::atan2(te.y(), te.x());
    if (ang < 0) ang += 2 * kPi;
    EXPECT_NEAR(ang / (M * kL / kEI), 1.0, 0.01);
    if (frac == 1.0) {
      // M = 2π EI/L: the tip returns to the clamp (to the discretisation's O(φ²) deficit)
      EXPECT_LT((s.x.back() - s.x[1]).norm(), 0.005 * kL);
    }
  }
}

TEST(RodVerification, EulerBucklingLoad) {
  // Clamped–free column: P_cr = π² EI/(2L)² = 18.604 mN within 2 %: the largest axial
  // compression at which the step's stiffness (at the compressed straight equilibrium,
  // free dofs) is still positive definite.
  const RodModel m = cantilever(kL, 60, 1e-3);
  EXPECT_NEAR(kPi * kPi * kEI / (4 * kL * kL), 18.604e-3, 1e-6);
  const std::vector<int> f = free_dofs(m);
  auto stable = [&](double P) {
    RodState s = make_rod_state(m, {free_length_input(m), 0.0});
    const double strain = -P / m.EA[0];
    for (size_t k = 2; k < s.x.size(); ++k)
      s.x[k] = s.x[1] + (m.arclength[k] - m.arclength[1]) * (1 + strain) * Vec3::UnitX();
    rod_update_frames(m, s);
    const Eigen::LLT<Eigen::MatrixXd> llt(restrict(rod_hessian_dense(m, s), f));
    return llt.info() == Eigen::Success;
  };
  double lo = 1e-3, hi = 0.1;
  ASSERT_TRUE(stable(lo));
  ASSERT_FALSE(stable(hi));
  for (int it = 0; it < 40; ++it) {
    const double mid = 0.5 * (lo + hi);
    (stable(mid) ? lo : hi) = mid;
  }
  EXPECT_NEAR(lo / 18.604e-3, 1.0, 0.02) << lo;
}

TEST(RodVerification, EulerBucklingInTheStep) {
  // Dynamic check with rod_step: a tip push of 0.9 P_cr lets a small lateral
  // perturbation decay; 1.1 P_cr makes it grow (the column buckles).
  const RodModel m = clamped_wire(kL, 40, kE, kR, kRho, 1e-3, 30.0, 0.0);
  const double Pcr = kPi * kPi * kEI / (4 * kL * kL);
  auto run = [&](double P) {
    RodState s = make_rod_state(m, {free_length_input(m), 0.0});
    for (size_t k = 2; k < s.x.size(); ++k) s.x[k].y() += 1e-5 * (m.arclength[k] - m.arclength[1]) / kL;
    rod_update_frames(m, s);
    ContactSet c(m.n_nodes);
    c.force.back() = Vec3(-P, 0, 0);
    for (int k = 0; k < 1500; ++k) rod_step(m, s, s.input, &c);
    return std::abs(s.x.back().y());
  };
  EXPECT_LT(run(0.9 * Pcr), 1e-5);
  EXPECT_GT(run(1.1 * Pcr), 1e-3);
}

TEST(RodVerification, CantileverNaturalFrequencies) {
  // ρ = 6450 kg/m³: 17.067, 106.959, 299.489 Hz within 3 %, from the eigenvalues of
  // M⁻¹K (K = the step's stiffness at rest, free dofs, lumped M). Bending modes come in
  // pairs (two planes); torsion and axial modes are far above (kHz).
  const RodModel m = cantilever(kL, 60, 1e-3);
  RodState s = make_rod_state(m, {free_length_input(m), 0.0});
  const std::vector<int> f = free_dofs(m);
  const Eigen::MatrixXd K = restrict(rod_hessian_dense(m, s), f);
  Eigen::VectorXd minv_sqrt(f.size());
  for (size_t a = 0; a < f.size(); ++a) {
    const int d = f[a];
    minv_sqrt(a) = 1.0 / std::sqrt(d % 4 == 3 ? m.inertia[d / 4] : m.mass[d / 4]);
  }
  const Eigen::MatrixXd S = minv_sqrt.asDiagonal() * K * minv_sqrt.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(S, Eigen::EigenvaluesOnly);
  const Eigen::VectorXd w2 = es.eigenvalues();
  const double expect[] = {17.067, 106.959, 299.489};
  for (int mode = 0; mode < 3; ++mode) {
    for (int plane = 0; plane < 2; ++plane) {
      const double fHz = std::sqrt(w2(2 * mode + plane)) / (2 * kPi);
      EXPECT_NEAR(fHz / expect[mode], 1.0, 0.03) << "mode " << mode << " plane " << plane << ": " << fHz;
    }
  }
  // and the analytic values themselves (β_n L = 1.8751, 4.6941, 7.8548)
  const double A = kPi * kR * kR;
  const double beta[] = {1.8751, 4.6941, 7.8548};
  for (int mode = 0; mode < 3; ++mode)
    EXPECT_NEAR(beta[mode] * beta[mode] / (kL * kL) * std::sqrt(kEI / (kRho * A)) / (2 * kPi) / expect[mode], 1.0, 1e-4);
}
