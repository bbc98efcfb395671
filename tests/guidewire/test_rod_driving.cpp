// Driving the wire through the sheath (issue 3 items 4–6): rotation transmission and
// lag, insertion stability in a rigid straight tube and a 90° bend, the substep and NaN
// fallbacks, determinism, look-ahead prediction, and the no-allocation guarantee.
#include <gtest/gtest.h>

#include <SuiteSparse_config.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <new>
#include <vector>

#include "rod_test_util.h"

using namespace endo::guidewire;
using namespace endo::guidewire::testing;

// Replacing the global operator new/delete with malloc/free is the point of the
// allocation test; g++ cannot see that they pair up.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

// ---- allocation counting: every operator new, and CHOLMOD's allocator hooks --------
namespace {
std::atomic<long> g_allocs{0};
std::atomic<bool> g_counting{false};
void* (*g_ss_malloc)(size_t) = nullptr;
void* (*g_ss_calloc)(size_t, size_t) = nullptr;
void* (*g_ss_realloc)(void*, size_t) = nullptr;
void* counting_malloc(size_t n) {
  if (g_counting) ++g_allocs;
  return g_ss_malloc(n);
}
void* counting_calloc(size_t n, size_t s) {
  if (g_counting) ++g_allocs;
  return g_ss_calloc(n, s);
}
void* counting_realloc(void* p, size_t n) {
  if (g_counting) ++g_allocs;
  return g_ss_realloc(p, n);
}
}  // namespace

void* operator new(size_t n) {
  if (g_counting) ++g_allocs;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](size_t n) {
  if (g_counting) ++g_allocs;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, size_t) noexcept { std::free(p); }
void operator delete[](void* p, size_t) noexcept { std::free(p); }

namespace {

// A 0.035"-like nitinol wire with a 45° angled tip.
DeviceParams angled_wire(double length, double drag = 0.0) {
  DeviceParams p;
  p.name = "angled test wire";
  p.length = length;
  p.outer_diameter = 0.89e-3;
  p.core_radius = 0.2e-3;
  p.tip_radius = 0.12e-3;
  p.tip_length = 0.03;
  p.tip_shape = TipShape::angled;
  p.tip_angle = kPi / 4;
  p.tip_bend_radius = 5e-3;
  p.tip_straight_length = 3e-3;
  p.friction = 0.1;
  p.damping_mass = 5.0;
  p.damping_stiffness = 1e-5;
  p.torsional_drag = drag;
  return p;
}

double wire_length(const RodState& s) {
  double L = 0.0;
  for (size_t k = 0; k + 1 < s.x.size(); ++k) L += (s.x[k + 1] - s.x[k]).norm();
  return L;
}

bool all_finite(const RodState& s) {
  for (const Vec3& x : s.x)
    if (!x.allFinite()) return false;
  for (const Vec3& v : s.v)
    if (!v.allFinite()) return false;
  for (double t : s.theta)
    if (!std::isfinite(t)) return false;
  return true;
}

bool bit_equal(const RodState& a, const RodState& b) {
  auto same = [](const auto& u, const auto& v) {
    return u.size() == v.size() && std::memcmp(u.data(), v.data(), u.size() * sizeof(u[0])) == 0;
  };
  return same(a.x, b.x) && same(a.v, b.v) && same(a.theta, b.theta) && same(a.omega, b.omega) &&
         same(a.d1, b.d1) && same(a.tangent, b.tangent) && same(a.ref_twist, b.ref_twist) && a.time == b.time;
}

// Angle of the tip about the sheath axis (x), from the axis point to the tip node.
double tip_azimuth(const RodState& s) { return std::atan2(s.x.back().z(), s.x.back().y()); }

}  // namespace

TEST(RodDriving, RotationTransmissionAngledTipFreeSpace) {
  // Turning the proximal end turns the tip by the same angle after settling (≤ 5°),
  // here at 2π rad/s (above stEVE's π rad/s hand limit).
  const DeviceParams p = angled_wire(0.25);
  const RodModel m = make_rod_model(p, 51, 1e-3, Sheath{});
  const double d = 0.15;
  RodState s = make_rod_state(m, {d, 0.0});
  for (int k = 0; k < 300; ++k) rod_step(m, s, {d, 0.0}, nullptr);  // tip curls into its rest shape
  const double az0 = tip_azimuth(s);
  ASSERT_GT(std::hypot(s.x.back().y(), s.x.back().z()), 1e-3);  // the angled tip is off-axis
  for (double turn : {kPi / 2, 2.5}) {
    RodState r = make_rod_state(m, {d, 0.0});
    r = s;
    const int n_turn = static_cast<int>(turn / (2 * kPi) / m.dt);
    for (int k = 1; k <= n_turn; ++k) rod_step(m, r, {d, turn * k / n_turn}, nullptr);
    for (int k = 0; k < 500; ++k) rod_step(m, r, {d, turn}, nullptr);
    const double dphi = std::remainder(tip_azimuth(r) - az0 - turn, 2 * kPi);
    EXPECT_LT(std::abs(dphi), 5.0 * kPi / 180.0) << "turn " << turn;
    EXPECT_EQ(r.counters.nonfinite_guards, 0);
  }
}

TEST(RodDriving, RotationLagGrowsWithLengthAndDrag) {
  // Straight wire spun at ω with axial viscous drag c per length. Steady state: the
  // spring at interior node j (stiffness GJ/ℓ, from E = GJ m²/l̄, l̄ = 2ℓ) carries the
  // drag c ℓ ω of the n − j + 1 edges beyond it, so the tip lags the sheath by
  //   Δθ = c ω ℓ² n(n+1)/(2 GJ)  →  c ω L²/(2 GJ) for n → ∞.
  const double omega = 2 * kPi;
  double prev = 0.0;
  for (auto [L, c] : {std::pair{0.1, 2e-7}, {0.2, 2e-7}, {0.2, 6e-7}}) {
    DeviceParams p = angled_wire(L + 0.01, c);
    p.tip_shape = TipShape::straight;
    p.tip_angle = 0.0;
    p.tip_length = 0.0;
    const int n = 40;
    p.length = L * (n + 1) / n;
    const RodModel m = make_rod_model(p, n + 2, 1e-3, Sheath{});
    const double d = m.length() - m.arclength[1];
    RodState s = make_rod_state(m, {d, 0.0});
    for (int k = 1; k <= 600; ++k) rod_step(m, s, {d, omega * k * m.dt}, nullptr);
    const double lag = s.theta[0] - s.theta.back();
    const double l = m.rest_length[0];
    const double expect = c * omega * l * l * n * (n + 1) / (2 * m.GJ[0]);
    EXPECT_NEAR(lag / expect, 1.0, 1e-3) << "L " << L << " c " << c;
    EXPECT_GT(lag, prev);
    prev = lag;
  }
}

namespace {
struct TubeRun {
  double max_len_err = 0.0;
  long energy_increases = 0;
  double worst_increase = 0.0;
  RodCounters counters;
  bool finite = true;
  double final_insertion = 0.0;
};

template <class ContactFn>
TubeRun insert_and_hold(const RodModel& m, ContactFn&& contact_fn, double speed, int drive_steps, int hold_steps) {
  TubeRun out;
  RodState s = make_rod_state(m, {0.0, 0.0});
  ContactSet c(m.n_nodes);
  const double L = m.length();
  double d = 0.0;
  for (int k = 0; k < drive_steps; ++k) {
    d = speed * (k + 1) * m.dt;
    contact_fn(s, c);
    rod_step(m, s, {d, 0.0}, &c);
    out.max_len_err = std::max(out.max_len_err, std::abs(wire_length(s) - L) / L);
    if (!all_finite(s)) {
      out.finite = false;
      return out;
    }
  }
  // Undriven: the total energy (kinetic + elastic + wall penalty) never increases beyond
  // the rounding of its own evaluation. E is a sum of M ≈ 5N terms (stretch, bend, twist,
  // kinetic, penalty; N = 111 here) of one sign, each computed to a few ulps, so
  // |δE| ≤ γ_M E ≈ M u E ≈ 6e-14 E (u = 2^−53; Higham, Accuracy and Stability, §4.2);
  // allowed: 1e-13 E. (Measured: ≤ 2.4e-15 E; the linearised friction of 10b08d1 and
  // before gave +2.1e-5 E in the bend.)
  auto total = [&] {
    contact_fn(s, c);
    return rod_kinetic_energy(m, s) + rod_energy(m, s).total() + penalty_energy(c);
  };
  double E = total();
  for (int k = 0; k < hold_steps; ++k) {
    rod_step(m, s, s.input, &c);
    const double En = total();
    if (En > E * (1 + 1e-13)) {
      ++out.energy_increases;
      out.worst_increase = std::max(out.worst_increase, (En - E) / E);
    }
    E = En;
    out.max_len_err = std::max(out.max_len_err, std::abs(wire_length(s) - L) / L);
  }
  out.finite = all_finite(s);
  out.counters = s.counters;
  out.final_insertion = s.input.insertion_m;
  return out;
}
}  // namespace

TEST(RodDriving, InsertionStraightTube10s) {
  // 50 mm/s for 10 s at 1 ms into a rigid tube of radius 2 mm (penalty 2000 N/m).
  const RodModel m = make_rod_model(angled_wire(0.55), 111, 1e-3, Sheath{});
  const TubeRun r = insert_and_hold(
      m, [&](const RodState& s, ContactSet& c) { tube_contacts(m, s, 2e-3, 2000.0, c); }, 0.05, 10000, 1000);
  EXPECT_TRUE(r.finite);
  EXPECT_NEAR(r.final_insertion, 0.5, 1e-9);
  EXPECT_LT(r.max_len_err, 1e-3);
  EXPECT_EQ(r.energy_increases, 0) << "worst relative increase " << r.worst_increase;
  EXPECT_EQ(r.counters.nonfinite_guards, 0);
}

TEST(RodDriving, InsertionNinetyDegreeBend10s) {
  // Straight 100 mm, then a 90° bend of centerline radius 30 mm, then straight; lumen
  // radius 2 mm. 50 mm/s for 10 s: the tip passes the bend into the far leg.
  const RodModel m = make_rod_model(angled_wire(0.55), 111, 1e-3, Sheath{});
  const double a = 0.1, Rb = 0.03;
  const TubeRun r = insert_and_hold(
      m, [&](const RodState& s, ContactSet& c) { bend_contacts(m, s, 2e-3, a, Rb, 2000.0, c); }, 0.05, 10000,
      1000);
  EXPECT_TRUE(r.finite);
  EXPECT_LT(r.max_len_err, 1e-3);
  // The wire rests on the curved wall with friction (μ = 0.1): undriven, it only loses
  // energy (friction is semi-implicit and dissipative by construction, see rod.h).
  EXPECT_EQ(r.energy_increases, 0) << "worst relative increase " << r.worst_increase;
  EXPECT_EQ(r.counters.nonfinite_guards, 0);
}

TEST(RodDriving, BendTipReachesFarLegAndPullBack) {
  // Faster than a hand (100 mm/s) in, then 100 mm/s back: the tip is in the far leg
  // after insertion and back in the first leg after the pull-back.
  const RodModel m = make_rod_model(angled_wire(0.35), 71, 1e-3, Sheath{});
  const double a = 0.1, Rb = 0.03;
  RodState s = make_rod_state(m, {0.0, 0.0});
  ContactSet c(m.n_nodes);
  for (int k = 1; k <= 2500; ++k) {
    bend_contacts(m, s, 2e-3, a, Rb, 2000.0, c);
    rod_step(m, s, {0.1 * k * m.dt, 0.0}, &c);
  }
  EXPECT_GT(s.x.back().y(), Rb + 0.05);
  EXPECT_NEAR(s.x.back().x(), a + Rb, 2.5e-3);
  for (int k = 1; k <= 2000; ++k) {
    bend_contacts(m, s, 2e-3, a, Rb, 2000.0, c);
    rod_step(m, s, {0.25 - 0.1 * k * m.dt, 0.0}, &c);
  }
  EXPECT_LT(s.x.back().x(), a);
  EXPECT_NEAR(s.x.back().y(), 0.0, 2.5e-3);
  EXPECT_TRUE(all_finite(s));
}

TEST(RodDriving, FallbackNeverProducesNaN) {
  const RodModel m = make_rod_model(angled_wire(0.2), 41, 1e-3, Sheath{});
  RodState s = make_rod_state(m, {0.1, 0.0});
  ContactSet c(m.n_nodes);
  // a wildly indefinite "contact" stiffness: no step size makes the system definite
  c.stiffness[35] = -1e9 * Mat3::Identity();
  rod_step(m, s, s.input, &c);
  EXPECT_TRUE(all_finite(s));
  EXPECT_GE(s.counters.substep_retries, 1);
  // a NaN force: rejected at every level, the state is kept
  c.clear();
  c.force[30] = Vec3(std::nan(""), 0, 0);
  const Vec3 before = s.x[30];
  rod_step(m, s, s.input, &c);
  EXPECT_TRUE(all_finite(s));
  EXPECT_EQ(s.x[30], before);
  EXPECT_GE(s.counters.nonfinite_guards, 1);
  // NaN command: insertion clamps to 0, rotation keeps the last value
  rod_step(m, s, {std::nan(""), std::nan("")}, nullptr);
  EXPECT_TRUE(all_finite(s));
}

TEST(RodDriving, DeterministicBitIdentical) {
  const RodModel m = make_rod_model(angled_wire(0.3), 61, 1e-3, Sheath{});
  auto run = [&] {
    RodState s = make_rod_state(m, {0.0, 0.0});
    ContactSet c(m.n_nodes);
    for (int k = 1; k <= 1500; ++k) {
      bend_contacts(m, s, 2e-3, 0.1, 0.03, 2000.0, c);
      rod_step(m, s, {0.08 * k * m.dt, 1.5 * k * m.dt}, &c);
    }
    return s;
  };
  const RodState a = run(), b = run();
  EXPECT_TRUE(bit_equal(a, b));
}

TEST(RodDriving, PredictionLeavesLiveStateAndMatchesStepping) {
  const RodModel m = make_rod_model(angled_wire(0.3), 61, 1e-3, Sheath{});
  RodState live = make_rod_state(m, {0.0, 0.0});
  ContactSet c(m.n_nodes);
  for (int k = 1; k <= 800; ++k) {
    tube_contacts(m, live, 2e-3, 2000.0, c);
    rod_step(m, live, {0.05 * k * m.dt, 0.0}, &c);
  }
  RodState copy = make_rod_state(m);
  copy = live;
  RodState scratch = make_rod_state(m);
  std::vector<Vec3> path(200);
  const RodInput rate{0.05, 1.0};
  tube_contacts(m, live, 2e-3, 2000.0, c);
  predict_tip_path(m, live, scratch, rate, &c, path);
  EXPECT_TRUE(bit_equal(live, copy));  // live state untouched
  // the prediction is the same step: stepping the copy reproduces the path exactly
  for (size_t k = 0; k < path.size(); ++k) {
    const double t = (k + 1) * m.dt;
    rod_step(m, copy, {live.input.insertion_m + rate.insertion_m * t, live.input.rotation_rad + rate.rotation_rad * t},
             &c);
    ASSERT_EQ(copy.x.back(), path[k]) << k;
  }
  // it moved forward by ≈ 200 ms × 50 mm/s along the tube
  EXPECT_NEAR(path.back().x() - live.x.back().x(), 0.01, 2e-3);
}

TEST(RodDriving, NoAllocationInSteadyStateSteps) {
  g_ss_malloc = SuiteSparse_config.malloc_func;
  g_ss_calloc = SuiteSparse_config.calloc_func;
  g_ss_realloc = SuiteSparse_config.realloc_func;
  SuiteSparse_config.malloc_func = counting_malloc;
  SuiteSparse_config.calloc_func = counting_calloc;
  SuiteSparse_config.realloc_func = counting_realloc;
  {
    const RodModel m = make_rod_model(angled_wire(0.3), 61, 1e-3, Sheath{});
    RodState s = make_rod_state(m, {0.0, 0.0});
    RodState scratch = make_rod_state(m);
    ContactSet c(m.n_nodes);
    std::vector<Vec3> path(50);
    for (int k = 1; k <= 20; ++k) rod_step(m, s, {0.05 * k * m.dt, 0.0}, &c);  // warm-up
    g_allocs = 0;
    g_counting = true;
    for (int k = 21; k <= 1020; ++k) {
      tube_contacts(m, s, 2e-3, 2000.0, c);
      rod_step(m, s, {0.05 * k * m.dt, 0.5 * k * m.dt}, &c);
    }
    predict_tip_path(m, s, scratch, {0.05, 0.0}, &c, path);
    g_counting = false;
    EXPECT_EQ(g_allocs.load(), 0);
    // the counter does count (a test that cannot fail is a defect)
    g_counting = true;
    std::vector<double>* probe = new std::vector<double>(3);
    g_counting = false;
    delete probe;
    EXPECT_GE(g_allocs.load(), 1);
  }
  SuiteSparse_config.malloc_func = g_ss_malloc;
  SuiteSparse_config.calloc_func = g_ss_calloc;
  SuiteSparse_config.realloc_func = g_ss_realloc;
}
