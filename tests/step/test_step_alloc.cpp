// step() allocates nothing after warm-up (DESIGN.md "Model, State, step"):
// global operator new is counted in this executable only.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>
#include <vector>

#include "tests/step/step_fixtures.h"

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

}  // namespace
}  // namespace endo
