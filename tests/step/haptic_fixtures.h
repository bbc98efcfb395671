// Shared by the haptic step tests (tests/step, tests/trainer): the small renal phantom of
// tests/step/step_fixtures.h with the sheath moved 12 mm into the iliac and
// turned round, so the wire runs into the iliac's capped end (a wall met
// head-on: axial feedback of tens of mN within 2 mm of compression).
#pragma once

#include <memory>

#include "tests/step/step_fixtures.h"

namespace endo::haptic_testing {

inline const Model& capped_iliac_model() {
  static const Model model = [] {
    const anatomy::AnatomyModel& src = *step_testing::renal_anatomy();
    auto a = std::make_shared<anatomy::AnatomyModel>();
    a->lumen = src.lumen;
    a->topology = src.topology;
    a->wall = src.wall;
    a->centerline = src.centerline;
    a->centerline_lookup = std::make_unique<anatomy::CenterlineLookup>(a->centerline);
    a->grading = src.grading;
    a->entry_direction = -src.entry_direction.normalized();
    a->entry_point = src.entry_point - 0.012 * a->entry_direction;
    ModelParams mp;
    mp.rod_nodes = 151;
    return make_model(a, step_testing::test_wire(), mp);
  }();
  return model;
}

}  // namespace endo::haptic_testing
