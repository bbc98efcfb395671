// Robustness of endo::step against a rod step the rod rejects (issues 3/4): the
// fault is counted, the device gets zero force, no stale contact load is
// reported or applied again, and the simulation moves on.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "tests/step/step_fixtures.h"
#include "trainer/sampling.h"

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

}  // namespace
}  // namespace endo
