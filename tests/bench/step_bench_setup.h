// The set-up shared by bench_step (Google Benchmark timings) and
// bench_step_profile (callgrind instruction counts): the small renal phantom
// (decimated to 3,000 facets, tests/step/step_fixtures.h) with a 200-node
// 0.4 m wire, and the PressedIntoBranch state: inserted 300 mm at 20 mm/s
// (15 s simulated), past ~255 mm the tip meets the capped end of the branch
// and the wire buckles along the vessel wall (tens of nodes in contact); then
// ±0.5 mm at 1 Hz around 300 mm (pressed_insertion).
#pragma once

#include <cmath>
#include <cstdint>

#include "tests/step/step_fixtures.h"

namespace endo::step_bench {

inline const Model& model200() {
  static const Model model = [] {
    ModelParams mp;
    mp.rod_nodes = 200;
    return make_model(step_testing::renal_anatomy(), step_testing::test_wire(0.4), mp);
  }();
  return model;
}

// The pressed state (15,000 steps of insertion from the straight wire).
inline State make_pressed_state(const Model& model) {
  State st = make_state(model);
  for (int i = 1; i <= 15000; ++i) step(model, st, Input{0.02 * i * 1e-3, 0.0});
  return st;
}

// Insertion of the i-th step after the pressed state: ±0.5 mm at 1 Hz around 300 mm.
inline double pressed_insertion(std::int64_t i) {
  return 0.300 + 0.5e-3 * std::sin(2.0 * 3.14159265358979 * static_cast<double>(i) * 1e-3);
}

}  // namespace endo::step_bench
