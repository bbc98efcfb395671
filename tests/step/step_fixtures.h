// Shared fixtures of the step tests: the small renal phantom (cropped, 0.8 mm;
// baked once per test executable) and a short straight test wire.
#pragma once

#include <memory>

#include "engine/anatomy/bake.h"
#include "engine/guidewire/device.h"
#include "engine/model.h"
#include "engine/state.h"
#include "engine/step.h"

namespace endo::step_testing {

inline anatomy::AnatomySource small_renal() {
  anatomy::AnatomySource s;
  s.kind = anatomy::AnatomySourceKind::Phantom;
  anatomy::PhantomParams base;
  base.kind = anatomy::PhantomKind::Renal;
  base.spacing = Eigen::Vector3d(0.8e-3, 0.8e-3, 0.8e-3);
  base.supersampling = 2;
  s.phantom = anatomy::cropped_phantom_params(base);
  return s;
}

inline std::shared_ptr<const anatomy::AnatomyModel> renal_anatomy() {
  static const std::shared_ptr<const anatomy::AnatomyModel> model = [] {
    anatomy::BakeParams p;
    p.grading = {1e-3, 1e-3};
    p.decimate_to_facets = 3000;  // condense_wall solves once per lumen vertex: keep V small
    return anatomy::bake_anatomy(small_renal(), p).model;
  }();
  return model;
}

// A straight 0.035" nitinol wire, shortened so the rod's edges (length/(nodes−1))
// are ~2 mm: fine against the phantom's vessels.
inline guidewire::DeviceParams test_wire(double length = 0.3) {
  guidewire::DeviceParams p;
  p.name = "test straight 0.035";
  p.length = length;
  p.tip_length = 0.03;
  p.tip_shape = guidewire::TipShape::straight;
  return p;
}

inline const Model& renal_model() {
  static const Model model = [] {
    ModelParams mp;
    mp.rod_nodes = 151;
    return make_model(renal_anatomy(), test_wire(), mp);
  }();
  return model;
}

}  // namespace endo::step_testing
