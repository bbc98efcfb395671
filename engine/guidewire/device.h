// Guidewire device presets (issue 3 item 2): physical parameters of a wire as data
// (assets/devices/*.yaml), and the discretisation into a RodModel.
//
// Units: SI inside (m, Pa, kg/m³, rad). Preset files use millimetres, GPa and degrees
// (clinicians' units) and are converted once at load.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "engine/guidewire/rod.h"

namespace endo::guidewire {

enum class TipShape { straight, angled, j };

struct DeviceParams {
  std::string name;
  double length = 1.5;              // m, whole wire
  double outer_diameter = 0.89e-3;  // m (0.035" = 0.89 mm): contact geometry
  double core_radius = 0.2e-3;      // m, mechanical core radius (stiffness)
  double tip_radius = 0.1e-3;       // m, mechanical radius of the soft distal part
  double tip_length = 0.05;         // m, distal part with tip_radius/tip_youngs_modulus
  double youngs_modulus = 60e9;     // Pa, core (nitinol ≈ 60 GPa)
  double tip_youngs_modulus = 60e9; // Pa
  double poisson_ratio = 0.33;      // G = E/(2(1+ν))
  double density = 6450.0;          // kg/m³ (nitinol)
  TipShape tip_shape = TipShape::straight;
  double tip_angle = 0.0;           // rad: total turning of the shaped tip
  double tip_bend_radius = 0.0;     // m: radius of the shaped arc (J: ~12 mm)
  double tip_straight_length = 0.0; // m: straight stub distal to the arc
  double friction = 0.1;            // Coulomb coefficient against the wall
  double friction_velocity = 1e-3;  // m/s, regularisation scale
  double damping_mass = 5.0;        // Rayleigh α, 1/s
  double damping_stiffness = 1e-5;  // Rayleigh β, s
  double torsional_drag = 0.0;      // N·m·s/m
};

// Throws endo::InputError naming `where` and the field for bad values: non-positive
// length/radius/modulus/density, NaN, tip longer than the wire, shaped arc longer than
// the tip, Poisson ratio outside (−1, ½), negative friction/damping.
void check_device(const DeviceParams& p, const std::string& where);

struct Sheath {
  Vec3 entry_point = Vec3::Zero();
  Vec3 direction = Vec3::UnitX();  // unit, into the body
  Vec3 up = Vec3::UnitY();         // initial reference director (⊥ direction)
};

// Discretise a device into n_nodes uniform edges (lumped masses, per-edge EA = Eπr²,
// EI = Eπr⁴/4, GJ = Gπr⁴/2 — seed 0 eq. 2 prints EI = Eπr²/4, a misprint), rest
// curvature from the tip shape: node i turns by the exact integral of the arc's
// curvature over its Voronoi region, φ_i, i.e. κ̄_i = (2 tan(φ_i/2), 0) (the end nodes
// carry no bending: their half edges count for nodes 1 and N−2), so Σ φ_i = tip angle.
RodModel make_rod_model(const DeviceParams& p, int n_nodes, double dt, const Sheath& sheath);

// Preset files (YAML). Fields (mm, GPa, deg at the file edge):
//   name, length_mm, outer_diameter_mm, core_radius_mm, tip_radius_mm, tip_length_mm,
//   youngs_modulus_GPa, tip_youngs_modulus_GPa, poisson_ratio, density_kg_m3,
//   tip_shape (straight|angled|j), tip_angle_deg, tip_bend_radius_mm,
//   tip_straight_length_mm, friction, friction_velocity_mm_s, damping_mass_per_s,
//   damping_stiffness_s, torsional_drag_Nms_per_m.
// Unknown fields, wrong types and bad values throw InputError "file:line:col: field".
DeviceParams load_device_preset(const std::string& path);
// Finds "<name>.yaml" in `directory` (or a file whose `name:` field equals name).
DeviceParams load_device_preset_by_name(const std::string& directory, const std::string& name);
// Field overrides in file units, e.g. {"tip_angle_deg", "60"}; checked like a file.
DeviceParams apply_device_overrides(const DeviceParams& base,
                                    const std::vector<std::pair<std::string, std::string>>& overrides,
                                    const std::string& where);

}  // namespace endo::guidewire
