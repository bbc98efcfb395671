// One step's Sample (trainer/metrics.h) from the step's result: what the
// session records at 1 kHz and the metrics read. Shared by the live session,
// replay and the offline runs of the tests, so every path measures the same.
#pragma once

#include <limits>

#include <Eigen/Core>

#include "engine/model.h"
#include "engine/state.h"
#include "engine/step.h"
#include "trainer/controller.h"
#include "trainer/metrics.h"

namespace endo::trainer {

struct SampleContext {
  Eigen::Vector3d previous_tip = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  Eigen::Vector3d target = Eigen::Vector3d::Zero();  // active target point (m)
  bool has_target = false;
};

// The sample of the step that just ran (state and output after it, input and
// aux that drove it). feedback_force_n: magnitude of the force actually sent to
// the device (after force safety); headless runs pass |output.axial_force_N|.
// tip_speed is |tip − previous tip| / dt (0 for the first step, when
// previous_tip is NaN); context.previous_tip is updated. Allocation-free.
Sample make_sample(const Model& model, const State& state, const Output& output, const Input& input,
                   const Aux& aux, double feedback_force_n, SampleContext& context) noexcept;

// Σ_k |f_k| over the nodes in contact (N): the wall's total contact load.
double total_contact_force(const State& state) noexcept;

}  // namespace endo::trainer
