// endo::State — everything one step changes (DESIGN.md "Model, State, step";
// MuJoCo's mjData). Preallocated once by make_state; step() never allocates.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/anatomy/grading.h"
#include "engine/contact/proxy.h"
#include "engine/contact/wall_response.h"
#include "engine/guidewire/rod.h"
#include "engine/model.h"

namespace endo {

// Device input of a coaxial 2-DOF device: insertion of the wire past the sheath
// tip (m) and axial rotation of its proximal end (rad).
struct Input {
  double insertion_m = 0.0;
  double rotation_rad = 0.0;
};

// Cumulative counts of recovered problems (never thrown in the step).
struct StepFaults {
  std::int64_t nonfinite_input = 0;     // Input not finite: step skipped
  std::int64_t nonfinite_state = 0;     // rod or contact result not finite: forces zeroed
  std::int64_t proxy_faults = 0;        // update_proxy Fault: node's contact dropped
  std::int64_t relocalisations = 0;     // walk failed, broad phase placed the SSP
  std::int64_t bisection_unconverged = 0;
  // rod_step rejected the step (RodCounters::nonfinite_guards rose: every substep
  // and regularisation failed, the rod kept its configuration at rest): forces
  // zeroed, contact set cleared (step.h).
  std::int64_t rod_rejected = 0;
  std::int64_t total() const {
    return nonfinite_input + nonfinite_state + proxy_faults + bisection_unconverged + rod_rejected;
  }
};

struct State {
  guidewire::RodState rod;
  // Per rod node: its proxy (HIP = node position, SSP on or in the lumen), whether
  // the node is past the sheath tip (tracked), and its wall response (the local
  // wall displacement for the renderer).
  std::vector<contact::Proxy> proxies;
  std::vector<std::uint8_t> tracked;
  std::vector<contact::WallContact> wall_contacts;
  std::vector<std::uint8_t> in_contact;
  // Contact set for the next rod step (force, stiffness block, wall normal).
  guidewire::ContactSet contacts;
  // Regularised Coulomb friction the next rod step applies at each node, and the
  // spin-friction torque on each edge (rod.h's law, evaluated for the feedback).
  std::vector<Eigen::Vector3d> friction;
  std::vector<double> spin_torque;
  Input input;
  double time = 0.0;
  std::int64_t steps = 0;
  StepFaults faults;
  // Scratch of the contact correction (step.h), preallocated, not part of the
  // state carried between steps: the rod and the collision stage's data at the
  // start of the step, and the contact set linearised at the predicted end.
  guidewire::RodState rod_start;
  std::vector<contact::Proxy> proxies_start;
  std::vector<std::uint8_t> tracked_start, in_contact_start;
  std::vector<contact::WallContact> wall_contacts_start;
  guidewire::ContactSet contacts_predicted, contacts_corrected;
  StepFaults faults_start;
  std::int64_t corrections = 0;  // steps redone with the corrected contact set (diagnostic)
};

// A straight wire lying in the sheath (insertion 0), no contact.
State make_state(const Model& model, const Input& initial = {});

// FNV-1a 64 over the bytes of everything step() carries from one step to the
// next (rod positions, velocities, angles and frames, proxies, contact set,
// friction, input, time, step count): two states with the same digest are,
// for replay and determinism checks, bit-identical. Allocation-free.
std::uint64_t state_digest(const State& state) noexcept;

}  // namespace endo
