// The whole step behind the haptic device (trainer/haptic_stepper.h):
// determinism of a 10 s scripted session with wall contact, and passivity of
// the coupled step over closed insertion loops against the wall.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <vector>

#include "engine/contact/stability.h"
#include "haptics/scripted_device.h"
#include "tests/step/haptic_fixtures.h"
#include "tests/step/step_fixtures.h"
#include "trainer/haptic_stepper.h"

namespace eh = endo::haptics;

namespace endo {
namespace {

constexpr double kT = 1e-3;

// 10 s in the scripted-device format: insert 60 mm (the wire meets the
// iliac wall past ~42 mm) with rotation sweeps, pull back and push again.
const char* kTenSeconds =
    "# t_s insertion_mm rotation_deg\n"
    "0    0   0\n"
    "3    60  90\n"
    "4.5  55  -120\n"
    "6    65  45\n"
    "7.5  50  180\n"
    "9    62  -30\n"
    "10   58  0\n";

struct ScriptRun {
  std::vector<std::uint64_t> digests;
  std::vector<double> force, torque;
  long contacts = 0;
  std::int64_t faults = 0;
};

ScriptRun run_script(const Model& m, const eh::Script& script, int steps) {
  trainer::HapticStepper st(m);
  eh::ScriptedDevice dev(script, kT);
  dev.open();
  ScriptRun r;
  r.digests.reserve(static_cast<size_t>(steps));
  eh::HapticInput in;
  for (int i = 0; i < steps; ++i) {
    in.step = static_cast<std::uint64_t>(i);
    in.fresh = dev.read(in.device);
    const eh::HapticOutput o = st.step(in);
    r.digests.push_back(state_digest(st.state()));
    r.force.push_back(o.force.axial_force_n);
    r.torque.push_back(o.force.torque_nm);
    r.contacts += st.last().contact_count;
  }
  r.faults = st.state().faults.total();
  return r;
}

TEST(StepHaptic, TenSecondsOfTheSameScriptAreBitIdentical) {
  const eh::Script script = eh::parse_script(kTenSeconds, eh::DeviceKind::Coaxial2Dof, "ten_seconds.script");
  ASSERT_DOUBLE_EQ(script.duration_s(), 10.0);
  const int steps = 10000;
  const ScriptRun a = run_script(step_testing::renal_model(), script, steps);
  const ScriptRun b = run_script(step_testing::renal_model(), script, steps);
  for (int i = 0; i < steps; ++i) {
    ASSERT_EQ(a.digests[static_cast<size_t>(i)], b.digests[static_cast<size_t>(i)]) << "step " << i;
    ASSERT_EQ(std::memcmp(&a.force[static_cast<size_t>(i)], &b.force[static_cast<size_t>(i)], sizeof(double)), 0) << i;
    ASSERT_EQ(std::memcmp(&a.torque[static_cast<size_t>(i)], &b.torque[static_cast<size_t>(i)], sizeof(double)), 0) << i;
  }
  // The wall was part of what was compared, and the feedback was not zero.
  EXPECT_GT(a.contacts, 1000);
  double peak = 0.0;
  for (const double f : a.force) peak = std::max(peak, std::abs(f));
  EXPECT_GT(peak, 0.0);
  // A different script gives a different state (the digest sees the change).
  const eh::Script other = eh::parse_script("0 0 0\n3 60 91\n10 58 0\n", eh::DeviceKind::Coaxial2Dof, "other");
  const ScriptRun c = run_script(step_testing::renal_model(), other, 3000);
  EXPECT_NE(c.digests.back(), a.digests[2999]);
}

// Passivity of the whole step (Colgate & Schenkel 1997, VERIFICATION.md G).
//
// The hand moves q_k (insertion); the step returns the device force F_k, held
// over [kT, (k+1)T]. The energy the simulation gives the hand over a closed
// path is E = Σ_k F_k (q_{k+1} − q_k). For a sampled virtual spring of
// stiffness K seen at the hand, F_k = −K q_k, and over a closed path
//   E = Σ −K q_k Δq_k = (K/2) Σ Δq_k²  > 0,
// the zero-order hold's energy leak; the device's physical damping b dissipates
// (b/T) Σ Δq_k², so the pair is passive for K < 2b/T — the bound the Model's
// coupling stiffness k_c sits under. A dissipative environment (the rod's
// damping, wall friction, the wall's viscous envelope) gives E < 0 on top. The
// hand sees at most the coupling springs of the nodes in contact in parallel,
// each k_eff = k_c k_w/(k_c + k_w) ≤ k_c, so
//   E ≤ (n_max k_c / 2) Σ Δq_k²,
// with n_max the most nodes in contact at once: the leak bound asserted, and
// E ≤ (b/T) Σ Δq_k² (the device damping absorbs it) when n_max k_c < 2b/T.
TEST(StepHaptic, ClosedInsertionLoopsAgainstTheWallDoNotGainEnergy) {
  const Model& m = haptic_testing::capped_iliac_model();
  const double b = m.params.device_damping;
  const double colgate = contact::passivity_max_stiffness(b, m.params.virtual_damping, kT);
  EXPECT_NEAR(colgate, 2.0 * b / kT, 1e-9);
  EXPECT_LT(m.coupling_stiffness, colgate);
  EXPECT_LE(m.coupling_stiffness, m.coupling_stiffness_bound);

  trainer::HapticStepper st(m);
  eh::HapticInput in;
  auto step_to = [&](double q) {
    in.device.insertion_m = q;
    const eh::HapticOutput o = st.step(in);
    ++in.step;
    return o.force.axial_force_n;
  };
  // Approach to 14 mm (the cap is met near 15.5 mm), then 5 cycles of
  // q = q0 + A (1 − cos 2πt/P)/2: 2.5 mm into the cap and back, P = 1 s.
  const double q0 = 0.014, A = 0.0025, P = 1.0;
  const int approach = 1400, per_cycle = static_cast<int>(P / kT), cycles = 5;
  for (int i = 1; i <= approach; ++i) step_to(q0 * i / approach);
  double q = q0, F = step_to(q);
  std::vector<double> energy(cycles, 0.0), dq2(cycles, 0.0);
  int n_max = 0;
  double peak = 0.0;
  for (int c = 0; c < cycles; ++c) {
    for (int i = 1; i <= per_cycle; ++i) {
      const double qn = q0 + 0.5 * A * (1.0 - std::cos(2.0 * std::numbers::pi * i / per_cycle));
      energy[c] += F * (qn - q);
      dq2[c] += (qn - q) * (qn - q);
      q = qn;
      F = step_to(q);
      n_max = std::max(n_max, st.last().contact_count);
      peak = std::max(peak, std::abs(F));
    }
  }
  EXPECT_GT(peak, 0.02);  // N: the wall was felt
  ASSERT_GE(n_max, 1);
  double total = 0.0;
  for (int c = 0; c < cycles; ++c) {
    const double leak = 0.5 * n_max * m.coupling_stiffness * dq2[c];
    EXPECT_LE(energy[c], leak) << "cycle " << c << ": " << energy[c] << " J";
    if (n_max * m.coupling_stiffness < colgate) {
      EXPECT_LE(energy[c], (b / kT) * dq2[c]) << c;
    }
    total += energy[c];
  }
  EXPECT_LT(total, 0.0) << "closed loops against the wall dissipate";
  const StepFaults& sf = st.state().faults;
  EXPECT_EQ(sf.nonfinite_input + sf.nonfinite_state, 0);
  std::printf("passivity: n_max %d, energy per cycle (J):", n_max);
  for (int c = 0; c < cycles; ++c) std::printf(" %.3e (leak bound %.3e)", energy[c], 0.5 * n_max * m.coupling_stiffness * dq2[c]);
  std::printf("\n");
}

// Spin-friction torque at the sheath, known answer (step.h's feedback:
// τ = −[Σ_k (x_k − e) × (f_k + f_t,k)·d + Σ_e τ_e (t_e·d)]; rod.h's law).
// A wire spinning at ω about its own axis with a normal load N pressed on its
// surface (radius r) slips all round the contact: Coulomb friction μN acts
// at lever arm r against the surface velocity rω, regularised as in rod.h,
//   τ_spin = μ N r · rω / sqrt((rω)² + v_s²),
// about the wire's local axis t_e, of which the sheath feels the component
// along d: τ_spin (t_e·d). This holds whichever node carries the load, so
// for the tip held against the capped iliac (the only node in contact) and
// spun at 20 rad/s (rω ≈ 9 v_s) the spin part of the feedback,
// −τ_e (t_e·d) on the last edge, must equal μ N r sat (t_e·d).
//
// (This found the tip's spin friction halved: an end node gave only half its
// torque to its one edge. rod.h's spin_friction_share now gives it all.)
TEST(StepHaptic, SpinFrictionTorqueOfTheTipAgainstTheCapIsMuNR) {
  const Model& m = haptic_testing::capped_iliac_model();
  State s = make_state(m);
  for (int i = 1; i <= 1650; ++i) step(m, s, Input{0.01 * i * 1e-3, 0.0});  // 16.5 mm: the tip on the cap
  const size_t tip = s.proxies.size() - 1, edge = s.spin_torque.size() - 1;
  const double mu = m.rod.friction_mu, r = m.rod.radius[edge], vs = m.rod.friction_velocity;
  ASSERT_GT(mu, 0.0);
  const double omega = 20.0;  // rad/s
  int checked = 0;
  for (int j = 1; j <= 300; ++j) {
    const Output o = step(m, s, Input{0.0165, omega * j * 1e-3});
    ASSERT_FALSE(o.fault);
    if (j < 50 || o.contact_count != 1 || !s.in_contact[tip]) continue;  // spun up, tip alone on the wall
    const double N = std::abs(s.contacts.force[tip].dot(s.contacts.normal[tip]));
    const double v = r * s.rod.omega[edge];
    if (!(std::abs(v) > 5.0 * vs)) continue;
    const double sat = v / std::sqrt(v * v + vs * vs);
    const double td = (s.rod.x[tip] - s.rod.x[tip - 1]).normalized().dot(m.rod.entry_direction);
    const double spin_feedback = -s.spin_torque[edge] * td;  // its share of Output::torque_Nm
    EXPECT_NEAR(spin_feedback, mu * N * r * sat * td, 1e-9 * mu * N * r) << "step " << j;
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

}  // namespace
}  // namespace endo
