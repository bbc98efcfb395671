// The session tests' model: the small renal phantom of tests/step/step_fixtures.h
// (same source, bake parameters, test wire and 151 rod nodes), baked through a
// cache under the test temporary folder (testing::TempDir(), $TEST_TMPDIR or
// /tmp), one per user and source tree, never in the working folder. ctest runs
// each test of a file as its own process; the cache lets all but the first load
// the bake instead of redoing it (the cache's writes are atomic, so parallel
// processes may share it).
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <functional>
#include <memory>
#include <string>

#include "../step/step_fixtures.h"
#include "engine/anatomy/bake.h"
#include "trainer/scenario_model.h"

namespace endo::session_testing {

// <temp>/endo_session_test_cache_<uid>_<hash of the source tree's path>.
inline std::string bake_cache_dir() {
  char tag[48];
  std::snprintf(tag, sizeof tag, "%u_%016zx", static_cast<unsigned>(getuid()), std::hash<std::string>{}(ENDO_SOURCE_DIR));
  std::string dir = ::testing::TempDir();
  if (!dir.empty() && dir.back() != '/') dir += '/';
  return dir + "endo_session_test_cache_" + tag;
}

inline std::shared_ptr<const anatomy::AnatomyModel> renal_anatomy() {
  static const std::shared_ptr<const anatomy::AnatomyModel> model = [] {
    anatomy::BakeParams p;
    p.grading = {1e-3, 1e-3};
    p.decimate_to_facets = 3000;
    anatomy::BakeOptions o;
    o.cache_dir = bake_cache_dir();
    return anatomy::bake_anatomy(step_testing::small_renal(), p, o).model;
  }();
  return model;
}

inline const Model& renal_model() {
  static const Model model = [] {
    ModelParams mp;
    mp.rod_nodes = 151;
    return make_model(renal_anatomy(), step_testing::test_wire(), mp);
  }();
  return model;
}

// The small renal phantom model (tests/step/step_fixtures.h) as a ScenarioModel
// with a hand-written scenario: one target (the phantom's first named target),
// a rubric with a required and a failing item.
inline const trainer::ScenarioModel& small_scenario_model() {
  using namespace trainer;
  static const ScenarioModel sm = [] {
    ScenarioModel m;
    m.model = std::shared_ptr<const Model>(&renal_model(), [](const Model*) {});
    Scenario& s = m.scenario;
    s.path = "tests/small_renal.yaml";
    s.id = "small_renal_test";
    s.digest = 0x0123456789abcdefull;
    s.limits.time = 20.0;
    s.limits.max_force = 1.0;
    s.limits.perforation_force = 2.0;
    s.limits.perforation_dwell = 0.1;
    const auto& targets = renal_anatomy()->targets;
    if (!targets.empty()) {
      ScenarioTarget t;
      t.name = targets.front().first;
      t.point = targets.front().second;
      t.success_radius = 5e-3;
      s.targets.push_back(t);
    }
    RubricItem fluoro;
    fluoro.metric = "fluoroscopy_time_s";
    fluoro.threshold = 60.0;
    fluoro.required = true;
    RubricItem contrast;
    contrast.metric = "contrast_ml";
    contrast.threshold = 1e-6;  // 1 ml: the script injects 2 ml
    contrast.zero_score_at = 3e-6;
    s.rubric.items = {fluoro, contrast};
    return m;
  }();
  return sm;
}

}  // namespace endo::session_testing
