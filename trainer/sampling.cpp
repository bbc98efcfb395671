#include "trainer/sampling.h"

#include <cmath>

namespace endo::trainer {

double total_contact_force(const State& state) noexcept {
  double sum = 0.0;
  for (std::size_t k = 0; k < state.in_contact.size(); ++k)
    if (state.in_contact[k]) sum += state.contacts.force[k].norm();
  return sum;
}

Sample make_sample(const Model& model, const State& state, const Output& output, const Input& input,
                   const Aux& aux, double feedback_force_n, SampleContext& context) noexcept {
  Sample s;
  s.time = state.time - model.params.dt;  // the step covered [time − dt, time)
  s.insertion = input.insertion_m;
  s.rotation = input.rotation_rad;
  const Eigen::Vector3d tip = output.tip_position;
  for (int i = 0; i < 3; ++i) s.tip_position[static_cast<std::size_t>(i)] = tip[i];
  s.tip_speed = context.previous_tip.allFinite() ? (tip - context.previous_tip).norm() / model.params.dt : 0.0;
  context.previous_tip = tip;
  s.feedback_force = std::abs(feedback_force_n);
  s.contact_force = total_contact_force(state);
  s.contact_count = output.contact_count;
  s.grade = output.tip_grade;
  s.fluoroscopy_on = aux.fluoroscopy_on;
  s.contrast_flow = aux.contrast_flow;
  if (context.has_target) s.target_distance = (tip - context.target).norm();
  return s;
}

}  // namespace endo::trainer
