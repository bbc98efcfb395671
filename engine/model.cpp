#include "engine/model.h"

#include <cmath>
#include <string>

#include "engine/contact/stability.h"
#include "engine/error.h"

namespace endo {

namespace {

void require(bool ok, const std::string& field, const std::string& found, const std::string& expected) {
  if (!ok) throw InputError("ModelParams: " + field, found, expected);
}

// A unit vector ⊥ d (the rod's initial reference director).
Eigen::Vector3d perpendicular(const Eigen::Vector3d& d) {
  const Eigen::Vector3d a = std::abs(d.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  return (a - a.dot(d) * d).normalized();
}

}  // namespace

Model make_model(std::shared_ptr<const anatomy::AnatomyModel> anatomy, const guidewire::DeviceParams& device,
                 const ModelParams& params) {
  if (!anatomy) throw InputError("make_model: anatomy", "null", "a baked AnatomyModel");
  if (!anatomy->centerline_lookup) throw InputError("make_model: anatomy.centerline_lookup", "null", "a built lookup");
  if (anatomy->lumen.facets.empty()) throw InputError("make_model: anatomy.lumen", "no facets", "a lumen surface");
  require(params.rod_nodes >= 3, "rod_nodes", std::to_string(params.rod_nodes), ">= 3");
  require(params.dt > 0.0 && std::isfinite(params.dt), "dt", std::to_string(params.dt), "> 0");
  require(params.stability_fraction > 0.0 && params.stability_fraction <= 1.0, "stability_fraction",
          std::to_string(params.stability_fraction), "in (0, 1]");
  require(params.coupling_stiffness >= 0.0 && std::isfinite(params.coupling_stiffness), "coupling_stiffness",
          std::to_string(params.coupling_stiffness), ">= 0 (0: from the stability bound)");
  require(params.wall_law.beta >= 0.0 && std::isfinite(params.wall_law.beta), "wall_law.beta",
          std::to_string(params.wall_law.beta), ">= 0");
  guidewire::check_device(device, "make_model: device '" + device.name + "'");
  const Eigen::Vector3d dir = anatomy->entry_direction;
  if (!(dir.allFinite() && dir.norm() > 0.0) || !anatomy->entry_point.allFinite())
    throw InputError("make_model: anatomy.entry_direction", "zero or non-finite", "a finite entry point and direction");

  Model m;
  m.anatomy = anatomy;
  m.device = device;
  m.params = params;

  // Coupling stiffness below the 1 kHz haptic limits (VERIFICATION.md G): the
  // Colgate & Schenkel passivity bound 2(b − |B|)/T and the exact sampled-loop
  // stability bound (Gil et al. 2004), whichever is lower.
  const double passive = contact::passivity_max_stiffness(params.device_damping, params.virtual_damping, params.dt);
  const double stable = contact::sampled_stability_max_stiffness(params.device_mass, params.device_damping,
                                                                 params.virtual_damping, params.dt);
  m.coupling_stiffness_bound = std::min(passive, stable);
  require(m.coupling_stiffness_bound > 0.0, "device_damping/device_mass",
          "no positive stable stiffness (bound " + std::to_string(m.coupling_stiffness_bound) + " N/m)",
          "b > |B| and positive mass");
  if (params.coupling_stiffness > 0.0) {
    require(params.coupling_stiffness < m.coupling_stiffness_bound, "coupling_stiffness",
            std::to_string(params.coupling_stiffness) + " N/m",
            "below the haptic bound " + std::to_string(m.coupling_stiffness_bound) + " N/m");
    m.coupling_stiffness = params.coupling_stiffness;
  } else {
    m.coupling_stiffness = params.stability_fraction * m.coupling_stiffness_bound;
  }

  guidewire::Sheath sheath;
  sheath.entry_point = anatomy->entry_point;
  sheath.direction = dir.normalized();
  sheath.up = perpendicular(sheath.direction);
  m.rod = guidewire::make_rod_model(device, params.rod_nodes, params.dt, sheath);

  // Broad phase: one box tree per centerline branch (seed 1 II.B), each facet
  // labelled with the branch of its centroid's nearest centerline point.
  const anatomy::TriangleMesh& lumen = anatomy->lumen;
  m.facet_branch.resize(lumen.facets.size());
  for (size_t f = 0; f < lumen.facets.size(); ++f) {
    const auto& F = lumen.facets[f];
    const Eigen::Vector3d c = (lumen.vertices[F[0]] + lumen.vertices[F[1]] + lumen.vertices[F[2]]) / 3.0;
    m.facet_branch[f] = std::max(0, anatomy->centerline_lookup->nearest(c).branch);
  }
  m.boxes = contact::build_space_boxes(lumen.vertices, lumen.facets, m.facet_branch, params.box_leaf_size);
  m.wall = contact::condense_wall(anatomy->wall, anatomy->topology);
  return m;
}

}  // namespace endo
