// Robustness of endo::step against a rod step the rod rejects (issues 3/4): the
// fault is counted, the device gets zero force, no stale contact load is
// reported or applied again, and the simulation moves on.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>

#include "tests/allocation_counter.h"
#include "tests/step/step_fixtures.h"
#include "trainer/autopilot.h"
#include "trainer/offline.h"
#include "trainer/sampling.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"

namespace endo {
namespace {

using step_testing::renal_model;

// The scripted insertion of test_step.cpp (25 mm/s with a rotation sweep).
Input script(int i) {
  const double t = i * 1e-3;
  return Input{0.025 * t, 0.5 * std::sin(2.0 * 3.14159265358979 * t)};
}

// A contact set the rod cannot integrate (an infinite load on every node in
// contact, standing in for whatever made rod_step's guard reject a step): the step
// is a fault with zero force and no contact, the rod keeps its configuration at
// rest, and the next steps integrate from there without the rejected loads.
TEST(StepRobustness, ARejectedRodStepIsAFaultWithZeroForceAndTheNextStepMovesOn) {
  const Model& m = renal_model();
  State s = make_state(m);
  int i = 0;
  Output o;
  while (++i < 4000) {
    o = step(m, s, script(i));
    if (o.contact_count >= 2 && std::abs(o.axial_force_N) > 1e-4) break;
  }
  ASSERT_LT(i, 4000) << "the script reaches the wall";
  ASSERT_FALSE(o.fault);
  ASSERT_EQ(s.faults.total(), 0);
  ASSERT_GT(trainer::total_contact_force(s), 0.0);
  for (std::size_t k = 0; k < s.contacts.force.size(); ++k)
    if (s.in_contact[k]) s.contacts.force[k].setConstant(std::numeric_limits<double>::infinity());
  const std::vector<Eigen::Vector3d> x0 = s.rod.x;
  const std::int64_t guards = s.rod.counters.nonfinite_guards;

  o = step(m, s, script(++i));
  EXPECT_EQ(s.rod.counters.nonfinite_guards, guards + 1);
  EXPECT_TRUE(o.fault);
  EXPECT_EQ(o.axial_force_N, 0.0);
  EXPECT_EQ(o.torque_Nm, 0.0);
  EXPECT_EQ(o.contact_count, 0);
  EXPECT_EQ(s.faults.rod_rejected, 1);
  EXPECT_EQ(s.faults.total(), 1);
  EXPECT_EQ(trainer::total_contact_force(s), 0.0);
  for (std::size_t k = 0; k < s.contacts.force.size(); ++k) {
    ASSERT_EQ(s.in_contact[k], 0) << k;
    ASSERT_EQ(s.contacts.force[k], Eigen::Vector3d::Zero()) << k;
    ASSERT_EQ(s.contacts.stiffness[k], Eigen::Matrix3d::Zero()) << k;
    ASSERT_EQ(s.friction[k], Eigen::Vector3d::Zero()) << k;
  }
  for (std::size_t k = 0; k < x0.size(); ++k) {
    ASSERT_EQ(s.rod.x[k], x0[k]) << k;  // the rejected step kept the configuration,
    ASSERT_EQ(s.rod.v[k], Eigen::Vector3d::Zero()) << k;  // at rest
  }
  EXPECT_EQ(o.tip_position, x0.back());  // the tip is still reported

  // Next step: no fault, the rod moves, the contacts are rebuilt from where it is.
  o = step(m, s, script(++i));
  EXPECT_FALSE(o.fault);
  EXPECT_EQ(s.faults.total(), 1);
  double moved = 0.0;
  for (std::size_t k = 0; k < x0.size(); ++k) {
    ASSERT_TRUE(s.rod.x[k].allFinite());
    moved = std::max(moved, (s.rod.x[k] - x0[k]).norm());
  }
  EXPECT_GT(moved, 1e-6);
  const double tip_arclength = o.tip_arclength;
  for (int k = 0; k < 200; ++k) {
    o = step(m, s, script(++i));
    ASSERT_FALSE(o.fault) << k;
  }
  EXPECT_EQ(s.faults.total(), 1);
  EXPECT_GT(o.contact_count, 0);
  EXPECT_GT(o.tip_arclength, tip_arclength + 1e-3);  // 200 ms at 25 mm/s: the tip advances again
}

// The renal scenario on the step tests' small phantom (as tests/trainer/test_autopilot.cpp).
const trainer::ScenarioModel& small_renal_scenario() {
  static const trainer::ScenarioModel sm = [] {
    trainer::Scenario sc = trainer::load_scenario(std::string(ENDO_SOURCE_DIR) + "/scenarios/renal_artery_cannulation.yaml");
    sc.anatomy = step_testing::small_renal();
    sc.bake.decimate_to_facets = 3000;
    trainer::ScenarioModelOptions mo;
    mo.cache_dir = "";
    return trainer::build_scenario_model(sc, mo);
  }();
  return sm;
}

// The freeze of docs/skill_separation.md ("Two physics defects"): the autopilot's
// run on the renal scenario (it then gave up in the left renal artery at ~24.9 s;
// now it stops at the scenario's target, 15 mm past the ostium), then
// the wire pulled back out at 30 mm/s while turned at 1 rad/s. Before the contact
// correction (step.h) the tip chattered (jumps of 3–17 mm per step, 20–60
// contacts), the rod exploded out of the anatomy at t = 25.986 s (tip jump 57 mm,
// 102 contacts, 228 N) and from t = 25.989 s every step was rejected by the rod's
// guard with a frozen, non-zero output. Known answers: no rejected step, no
// fault, no allocation (corrected steps included), no explosion (tip jump per step < 6 mm, < 40 contacts, wall load
// < 6 N). Not yet met: one release snap remains where the angled tip leaves
// the renal ostium (k ≈ 971–973: tip jumps 1.5, 3.9, 4.6 mm, 23 contacts,
// 4.3 N), so the tighter bounds (1 mm per step, the scenario's 1.5 N) are not
// asserted. (From the target, where the autopilot now stops, the pull-back
// measured 0.82 mm, 0.37 N, 9 contacts on 2026-12-12.)
TEST(StepRobustness, PullingTheWireOutOfTheRenalWhileTurningItNeitherSnapsNorFreezes) {
  const trainer::ScenarioModel& sm = small_renal_scenario();
  const Model& m = *sm.model;
  trainer::Autopilot pilot(m, sm.scenario);
  State st = make_state(m);
  trainer::OfflineOptions o;
  o.max_time_s = 60.0;
  trainer::run_offline(m, st, pilot, o);
  ASSERT_TRUE(pilot.finished());
  ASSERT_GT(st.input.insertion_m, 0.15);  // the tip is in the left renal artery (at the target since it moved there)
  const std::int64_t guards = st.rod.counters.nonfinite_guards, faults = st.faults.total();
  Input in = st.input;
  Eigen::Vector3d tip = st.rod.x.back();
  double max_jump = 0.0, max_force = 0.0;
  int max_contacts = 0;
  long allocations = 0;
  const std::int64_t corrections = st.corrections;
  for (int k = 0; k < 1500; ++k) {
    in.insertion_m -= 0.03 * m.params.dt;
    in.rotation_rad += 1.0 * m.params.dt;
    const long before = test_support::heap_allocations();
    const Output out = step(m, st, in);
    allocations += test_support::heap_allocations() - before;
    ASSERT_FALSE(out.fault) << k;
    max_jump = std::max(max_jump, (st.rod.x.back() - tip).norm());
    max_force = std::max(max_force, trainer::total_contact_force(st));
    max_contacts = std::max(max_contacts, out.contact_count);
    tip = st.rod.x.back();
  }
  std::printf("pull-back: max tip jump %.3f mm, max contact force %.3f N, max contacts %d, corrections %ld\n",
              max_jump * 1e3, max_force, max_contacts, static_cast<long>(st.corrections));
  EXPECT_GT(st.corrections, corrections);  // the corrected steps are part of what is checked
  EXPECT_EQ(allocations, 0);
  EXPECT_EQ(st.rod.counters.nonfinite_guards, guards);
  EXPECT_EQ(st.faults.total(), faults);
  EXPECT_LT(max_jump, 6e-3);
  EXPECT_LT(max_contacts, 40);
  EXPECT_LT(max_force, 6.0);
}

}  // namespace
}  // namespace endo
