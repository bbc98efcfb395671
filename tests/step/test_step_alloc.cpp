// step() allocates nothing after warm-up (DESIGN.md "Model, State, step"):
// global operator new is counted in this executable only.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <cstdlib>
#include <memory>
#include <new>
#include <vector>

#include "haptics/pipeline.h"
#include "haptics/scripted_device.h"
#include "tests/step/step_fixtures.h"
#include "trainer/haptic_stepper.h"

#include "tests/allocation_counter.h"

using endo::test_support::heap_allocations;

namespace endo {
namespace {

TEST(StepAlloc, ThousandStepsWithWallContactAllocateNothing) {
  const Model& m = step_testing::renal_model();
  State s = make_state(m);
  // Warm-up: 45 mm at 20 mm/s, up to where the wire meets the iliac wall.
  int i = 1;
  for (; i <= 2250; ++i) step(m, s, Input{0.02 * i * 1e-3, 0.0});
  const long before = heap_allocations();
  int contacts = 0;
  for (int j = 0; j < 1000; ++j, ++i) {
    const Output o = step(m, s, Input{0.02 * i * 1e-3, 0.3 * std::sin(i * 1e-3)});
    contacts += o.contact_count;
  }
  const long after = heap_allocations();
  EXPECT_EQ(after - before, 0);
  EXPECT_GT(contacts, 0);  // the counted steps include wall contact and the bisection
  // The counter works: an allocation here is seen.
  const long c0 = heap_allocations();
  volatile std::size_t n = 10;
  std::vector<int> v(n, 1);
  EXPECT_GT(heap_allocations(), c0);
  EXPECT_EQ(v[n - 1], 1);
}

// The two redo paths of step() inside a counted window (engine/step.cpp):
// the contact correction (the loaded contact set mispredicts the contacts at
// the step's end, so the rod step is redone with the corrected set:
// State::corrections rises) and a rod step the rod rejects (a contact load it
// cannot integrate: State::faults.rod_rejected, forces zeroed, contact set
// cleared), and the steps that rebuild the contacts after it.
TEST(StepAlloc, CorrectedAndRejectedStepsAllocateNothing) {
  const Model& m = step_testing::renal_model();
  State s = make_state(m);
  int i = 1;
  for (; i <= 2250; ++i) step(m, s, Input{0.02 * i * 1e-3, 0.0});  // to the iliac wall (45 mm), as above
  // A fast push on along the wall (100 mm/s; 8 corrections in these 1000
  // steps, the slower push above takes none).
  const std::int64_t corrections = s.corrections;
  double x = 0.02 * (i - 1) * 1e-3;
  long before = heap_allocations();
  int contacts = 0;
  for (int j = 0; j < 1000; ++j) contacts += step(m, s, Input{x += 0.1e-3, 0.0}).contact_count;
  EXPECT_EQ(heap_allocations() - before, 0) << "in steps with contact corrections";
  ASSERT_GT(contacts, 0);
  EXPECT_GT(s.corrections, corrections) << "the counted steps never took the contact-correction path";
  EXPECT_EQ(s.faults.total(), 0);

  // A contact load the rod cannot integrate (infinite on every node in
  // contact, as in test_step_robustness.cpp): the step is rejected.
  ASSERT_GT(std::count(s.in_contact.begin(), s.in_contact.end(), std::uint8_t{1}), 0);
  for (std::size_t k = 0; k < s.contacts.force.size(); ++k)
    if (s.in_contact[k]) s.contacts.force[k].setConstant(std::numeric_limits<double>::infinity());
  const std::int64_t guards = s.rod.counters.nonfinite_guards;
  before = heap_allocations();
  const Output rejected = step(m, s, Input{x, 0.0});
  const long after_rejection = heap_allocations();
  int recovered_contacts = 0;
  for (int j = 0; j < 200; ++j) recovered_contacts += step(m, s, Input{x += 0.02e-3, 0.0}).contact_count;
  const long after = heap_allocations();
  EXPECT_EQ(after_rejection - before, 0) << "in the rejected step";
  EXPECT_EQ(after - after_rejection, 0) << "in the steps after the rejection";
  EXPECT_TRUE(rejected.fault);
  EXPECT_EQ(rejected.contact_count, 0);
  EXPECT_EQ(s.faults.rod_rejected, 1);
  EXPECT_GT(s.rod.counters.nonfinite_guards, guards);
  EXPECT_GT(recovered_contacts, 0);  // the contacts were rebuilt in the counted window
}

// The whole haptic tick around the step (haptics/pipeline.h with the
// trainer's HapticStepper, a scripted device, force safety, snapshot and
// sample ring) allocates nothing either.
TEST(StepAlloc, HapticPipelineTicksAroundTheStepAllocateNothing) {
  namespace eh = endo::haptics;
  const Model& m = step_testing::renal_model();
  eh::ScriptedDevice dev(eh::parse_script("0 0 0\n3 60 90\n", eh::DeviceKind::Coaxial2Dof, "alloc.script"), 1e-3);
  dev.open();
  trainer::HapticStepper stepper(m);
  eh::ForceSafety safety(dev.spec(), eh::ForceLimits{}, 1e-3);
  eh::TripleBuffer<eh::HapticSample> snapshots;
  auto ring = std::make_unique<eh::SampleRing>();
  eh::CommandMailbox commands;
  commands.try_push({eh::CommandKind::EngageForces});
  eh::HapticPipeline pipeline(dev, stepper, safety, snapshots, *ring, commands);
  eh::TickInfo info;
  info.period_ns = 1'000'000;
  auto tick = [&](std::uint64_t n) {
    info.step = n;
    pipeline.tick(info);
    eh::HapticSample x;
    while (ring->try_pop(x)) {
    }
  };
  std::uint64_t n = 0;
  for (; n < 2300; ++n) tick(n);  // warm-up: 46 mm, the wire on the iliac wall
  const long before = heap_allocations();
  long contacts = 0;
  for (int j = 0; j < 700; ++j, ++n) {
    tick(n);
    contacts += stepper.last().contact_count;
  }
  EXPECT_EQ(heap_allocations() - before, 0);
  EXPECT_GT(contacts, 0);  // the counted ticks include wall contact
}

}  // namespace
}  // namespace endo
