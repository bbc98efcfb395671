// endo::Model — the immutable part of a simulation (DESIGN.md "Model, State,
// step"; MuJoCo's mjModel): the baked anatomy, the guidewire's rod model built
// from a device preset and the anatomy's entry site, the contact bake products
// (per-branch space boxes, condensed wall) and the step parameters.
//
// Built once by make_model (allocates, may throw InputError), then shared
// read-only by every thread and session.
#pragma once

#include <memory>

#include "engine/anatomy/bake.h"
#include "engine/contact/broad_phase.h"
#include "engine/contact/proxy.h"
#include "engine/contact/wall_response.h"
#include "engine/guidewire/device.h"
#include "engine/guidewire/rod.h"

namespace endo {

struct ModelParams {
  int rod_nodes = 200;     // guidewire discretisation (uniform edges over the whole wire)
  double dt = 1e-3;        // s, the fixed haptic step
  // Haptic device for the coupling-stiffness bound (VERIFICATION.md G; stability.h).
  double device_mass = 0.1;        // kg
  double device_damping = 1.0;     // N·s/m, physical damping b
  double virtual_damping = 0.0;    // N·s/m, B
  // Coupling stiffness k_c of the HIP–SSP spring (N/m). 0: stability_fraction ×
  // the bound. A positive value above the bound is rejected.
  double coupling_stiffness = 0.0;
  double stability_fraction = 0.5;
  contact::WallLaw wall_law;
  contact::BisectionParams bisection;
  contact::ProxyParams proxy;
  int box_leaf_size = 8;           // broad-phase leaf size (facets)
};

struct Model {
  std::shared_ptr<const anatomy::AnatomyModel> anatomy;
  guidewire::DeviceParams device;
  guidewire::RodModel rod;
  std::vector<int> facet_branch;   // per lumen facet: nearest centerline branch of its centroid
  contact::SpaceBoxes boxes;
  contact::CondensedWall wall;
  double coupling_stiffness = 0.0;        // k_c used (N/m)
  double coupling_stiffness_bound = 0.0;  // min(passivity bound, sampled-loop stability bound) (N/m)
  ModelParams params;
};

// Throws endo::InputError for a null/unfinished anatomy (no lookup), bad device
// parameters, bad step parameters, or a coupling stiffness above the bound.
Model make_model(std::shared_ptr<const anatomy::AnatomyModel> anatomy, const guidewire::DeviceParams& device,
                 const ModelParams& params = {});

}  // namespace endo
