// The session tests' model: the small renal phantom of tests/step/step_fixtures.h
// (same source, bake parameters, test wire and 151 rod nodes), baked through a
// cache in the tests' working folder. ctest runs each test of a file as its own
// process; the cache lets all but the first load the bake instead of redoing it
// (the cache's writes are atomic, so parallel processes may share it).
#pragma once

#include <memory>

#include "../step/step_fixtures.h"
#include "engine/anatomy/bake.h"

namespace endo::session_testing {

inline std::shared_ptr<const anatomy::AnatomyModel> renal_anatomy() {
  static const std::shared_ptr<const anatomy::AnatomyModel> model = [] {
    anatomy::BakeParams p;
    p.grading = {1e-3, 1e-3};
    p.decimate_to_facets = 3000;
    anatomy::BakeOptions o;
    o.cache_dir = "session_test_cache";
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

}  // namespace endo::session_testing
