// From a scenario to a runnable Model (issue 6 item 4): bake the anatomy
// (cached), load the device preset with the scenario's overrides, choose the
// simulated working length of the wire, and make the Model. One entry point
// for `endotrainer run`, replay, the autopilot checks and the benchmarks, so
// they all simulate the same thing.
//
// Working length. Only the distal part of a 1.5 m wire is ever inside the
// patient; the rest runs straight through the introducer sheath and the
// trainee's hand. The rod simulates the distal working length
//   L_w = min(device length, longest entry→target path along the centerline
//             + working_margin)
// with the preset's tip (tip length, shape, stiffness) unchanged, so with
// rod_nodes nodes the edge is L_w/(n − 1) (≈ 1.5 mm on the renal scenario
// rather than 7.5 mm for the whole wire). What this leaves out: the torsional
// and axial compliance of the proximal shaft between the hand and the sheath
// (a real wire's rotation lag is larger).
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "engine/anatomy/bake.h"
#include "engine/model.h"
#include "engine/model_cache.h"
#include "trainer/scenario.h"

namespace endo::trainer {

struct ScenarioModelOptions {
  // Bake cache (anatomy-<hash>.bin) and contact cache (contact-<hash>.bin,
  // engine/model_cache.h: the condensed wall and space boxes); "" disables both.
  std::string cache_dir = "out/cache";
  // Folder of the device presets; "" = "<scenario folder>/../assets/devices".
  std::string devices_dir;
  int rod_nodes = 200;
  double working_margin = 0.06;          // m, beyond the farthest target along the centerline
  ModelParams model;                     // rod_nodes is taken from above
  std::function<void(const anatomy::BakeStage&, int index, int count, bool done)> bake_progress;
};

struct ScenarioModel {
  Scenario scenario;
  anatomy::BakeResult bake;
  guidewire::DeviceParams device;        // as simulated (working length)
  double working_length = 0.0;           // m
  std::vector<double> target_path_length;  // m, entry → target along the centerline, per target
  std::shared_ptr<const Model> model;
  double model_seconds = 0.0;            // make_model's wall time (contact bake products or their cache)
  ModelCacheInfo model_cache;            // contact cache entry, from_cache, warning, make_model's phases
  // Wall and CPU time of each part of the start: "anatomy" (bake or cache
  // load), "device preset", "target paths", then make_model's phases.
  std::vector<ModelPhase> phases;
};

// Centerline distance (m) from the entry (the start of the root branch) to the
// nearest centerline point of `point`: its arclength on its branch plus the
// arclengths of the branch points it leaves from, up the parent chain.
double centerline_path_length(const anatomy::CenterlineGraph& graph, const anatomy::CenterlineLookup& lookup,
                              const Eigen::Vector3d& point);

// Throws endo::InputError (bad preset, failed bake, a target the centerline
// does not reach, …).
ScenarioModel build_scenario_model(const Scenario& scenario, const ScenarioModelOptions& options = {});

}  // namespace endo::trainer
