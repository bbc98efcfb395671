// Device presets and their discretisation into a RodModel (see device.h).
#include "engine/guidewire/device.h"

#include <yaml-cpp/yaml.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/error.h"

namespace endo::guidewire {

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string num(double v) {
  std::ostringstream os;
  os.precision(10);
  os << v;
  return os.str();
}

struct NumField {
  const char* key;
  double DeviceParams::*member;
  double scale;  // file unit → SI
};

const NumField kNumFields[] = {
    {"length_mm", &DeviceParams::length, 1e-3},
    {"outer_diameter_mm", &DeviceParams::outer_diameter, 1e-3},
    {"core_radius_mm", &DeviceParams::core_radius, 1e-3},
    {"tip_radius_mm", &DeviceParams::tip_radius, 1e-3},
    {"tip_length_mm", &DeviceParams::tip_length, 1e-3},
    {"youngs_modulus_GPa", &DeviceParams::youngs_modulus, 1e9},
    {"tip_youngs_modulus_GPa", &DeviceParams::tip_youngs_modulus, 1e9},
    {"poisson_ratio", &DeviceParams::poisson_ratio, 1.0},
    {"density_kg_m3", &DeviceParams::density, 1.0},
    {"tip_angle_deg", &DeviceParams::tip_angle, kPi / 180.0},
    {"tip_bend_radius_mm", &DeviceParams::tip_bend_radius, 1e-3},
    {"tip_straight_length_mm", &DeviceParams::tip_straight_length, 1e-3},
    {"friction", &DeviceParams::friction, 1.0},
    {"friction_velocity_mm_s", &DeviceParams::friction_velocity, 1e-3},
    {"damping_mass_per_s", &DeviceParams::damping_mass, 1.0},
    {"damping_stiffness_s", &DeviceParams::damping_stiffness, 1.0},
    {"torsional_drag_Nms_per_m", &DeviceParams::torsional_drag, 1.0},
};

const NumField* find_field(const std::string& key) {
  for (const NumField& f : kNumFields)
    if (key == f.key) return &f;
  return nullptr;
}

std::string field_list() {
  std::string s = "one of name, tip_shape";
  for (const NumField& f : kNumFields) s += std::string(", ") + f.key;
  return s;
}

TipShape parse_shape(const std::string& v, const std::string& where) {
  if (v == "straight") return TipShape::straight;
  if (v == "angled" || v == "angle") return TipShape::angled;
  if (v == "j" || v == "J") return TipShape::j;
  throw InputError(where + ": tip_shape", "'" + v + "'", "straight, angled or j");
}

double parse_number(const std::string& text, const std::string& where) {
  const char* b = text.c_str();
  char* end = nullptr;
  const double v = std::strtod(b, &end);
  if (end == b || *end != '\0') throw InputError(where, "'" + text + "'", "a number");
  return v;
}

void set_field(DeviceParams& p, const std::string& key, const std::string& value, const std::string& where) {
  if (key == "name") {
    p.name = value;
    return;
  }
  if (key == "tip_shape") {
    p.tip_shape = parse_shape(value, where);
    return;
  }
  const NumField* f = find_field(key);
  if (!f) throw InputError(where, "unknown field '" + key + "'", field_list());
  const double v = parse_number(value, where + ": " + key);
  if (!std::isfinite(v)) throw InputError(where + ": " + key, "'" + value + "'", "a finite number");
  p.*(f->member) = v * f->scale;
}

// Which field a check failure belongs to, for the "file:line:col" location.
struct CheckFailure {
  std::string field, found, expected;
};

bool check_values(const DeviceParams& p, CheckFailure& fail) {
  auto positive = [&](const char* field, double v, double scale) {
    if (std::isfinite(v) && v > 0.0) return true;
    fail = {field, num(v / scale), "a positive finite value"};
    return false;
  };
  auto nonneg = [&](const char* field, double v, double scale) {
    if (std::isfinite(v) && v >= 0.0) return true;
    fail = {field, num(v / scale), "a non-negative finite value"};
    return false;
  };
  if (!positive("length_mm", p.length, 1e-3) || !positive("outer_diameter_mm", p.outer_diameter, 1e-3) ||
      !positive("core_radius_mm", p.core_radius, 1e-3) || !positive("tip_radius_mm", p.tip_radius, 1e-3) ||
      !nonneg("tip_length_mm", p.tip_length, 1e-3) || !positive("youngs_modulus_GPa", p.youngs_modulus, 1e9) ||
      !positive("tip_youngs_modulus_GPa", p.tip_youngs_modulus, 1e9) ||
      !positive("density_kg_m3", p.density, 1.0) || !nonneg("tip_angle_deg", p.tip_angle, kPi / 180.0) ||
      !nonneg("tip_bend_radius_mm", p.tip_bend_radius, 1e-3) ||
      !nonneg("tip_straight_length_mm", p.tip_straight_length, 1e-3) || !nonneg("friction", p.friction, 1.0) ||
      !positive("friction_velocity_mm_s", p.friction_velocity, 1e-3) ||
      !nonneg("damping_mass_per_s", p.damping_mass, 1.0) || !nonneg("damping_stiffness_s", p.damping_stiffness, 1.0) ||
      !nonneg("torsional_drag_Nms_per_m", p.torsional_drag, 1.0))
    return false;
  if (!(p.poisson_ratio > -1.0 && p.poisson_ratio < 0.5)) {
    fail = {"poisson_ratio", num(p.poisson_ratio), "a value in (−1, 0.5)"};
    return false;
  }
  if (2.0 * p.core_radius > p.outer_diameter * (1.0 + 1e-12)) {
    fail = {"core_radius_mm", num(p.core_radius * 1e3), "at most half the outer diameter " + num(p.outer_diameter * 1e3) + " mm"};
    return false;
  }
  if (p.tip_length >= p.length) {
    fail = {"tip_length_mm", num(p.tip_length * 1e3), "shorter than the wire (" + num(p.length * 1e3) + " mm)"};
    return false;
  }
  const double arc = p.tip_bend_radius * p.tip_angle;
  if (p.tip_shape == TipShape::straight) {
    if (p.tip_angle != 0.0) {
      fail = {"tip_angle_deg", num(p.tip_angle * 180.0 / kPi), "0 for a straight tip"};
      return false;
    }
  } else {
    if (!(p.tip_angle > 0.0 && p.tip_angle <= 1.5 * kPi)) {
      fail = {"tip_angle_deg", num(p.tip_angle * 180.0 / kPi), "a value in (0, 270] for a shaped tip"};
      return false;
    }
    if (!(p.tip_bend_radius > 0.0)) {
      fail = {"tip_bend_radius_mm", num(p.tip_bend_radius * 1e3), "a positive radius for a shaped tip"};
      return false;
    }
  }
  if (arc + p.tip_straight_length >= p.length) {
    fail = {"tip_bend_radius_mm", num(p.tip_bend_radius * 1e3), "a shaped tip shorter than the wire"};
    return false;
  }
  return true;
}

YAML::Mark node_mark(const YAML::Node& n) { return n.Mark(); }

std::string at(const std::string& path, const YAML::Mark& mk) {
  return path + ":" + std::to_string(mk.line + 1) + ":" + std::to_string(mk.column + 1);
}

}  // namespace

void check_device(const DeviceParams& p, const std::string& where) {
  CheckFailure f;
  if (!check_values(p, f)) throw InputError(where + ": " + f.field, f.found, f.expected);
}

RodModel make_rod_model(const DeviceParams& p, int n_nodes, double dt, const Sheath& sh) {
  check_device(p, "device '" + p.name + "'");
  if (n_nodes < 3) throw InputError("rod discretisation: n_nodes", std::to_string(n_nodes), "at least 3");
  if (!(dt > 0.0) || !std::isfinite(dt)) throw InputError("rod discretisation: dt", num(dt), "a positive step");
  RodModel m;
  m.n_nodes = n_nodes;
  m.dt = dt;
  const size_t N = static_cast<size_t>(n_nodes), Ne = N - 1;
  const double l = p.length / static_cast<double>(Ne);
  m.arclength.resize(N);
  for (size_t k = 0; k < N; ++k) m.arclength[k] = p.length * static_cast<double>(k) / static_cast<double>(Ne);
  m.arclength.back() = p.length;
  m.rest_length.resize(Ne);
  for (size_t k = 0; k < Ne; ++k) m.rest_length[k] = m.arclength[k + 1] - m.arclength[k];
  m.EA.resize(Ne);
  m.EI.resize(Ne);
  m.GJ.resize(Ne);
  m.radius.assign(Ne, 0.5 * p.outer_diameter);
  m.inertia.resize(Ne);
  m.mass.assign(N, 0.0);
  for (size_t k = 0; k < Ne; ++k) {
    const double mid = 0.5 * (m.arclength[k] + m.arclength[k + 1]);
    const bool tip = mid > p.length - p.tip_length;
    const double r = tip ? p.tip_radius : p.core_radius;
    const double E = tip ? p.tip_youngs_modulus : p.youngs_modulus;
    const double G = E / (2.0 * (1.0 + p.poisson_ratio));
    const double r2 = r * r, r4 = r2 * r2;
    m.EA[k] = E * kPi * r2;         // EA = E π r²
    m.EI[k] = E * kPi * r4 / 4.0;   // EI = E π r⁴/4 (seed 0 eq. 2 misprints r²)
    m.GJ[k] = G * kPi * r4 / 2.0;   // GJ = G π r⁴/2
    const double me = p.density * kPi * r2 * m.rest_length[k];
    m.mass[k] += 0.5 * me;
    m.mass[k + 1] += 0.5 * me;
    m.inertia[k] = p.density * kPi * r4 / 2.0 * m.rest_length[k];
  }
  // Rest curvature: arc of curvature 1/R over s ∈ [s_a, s_b] (s_b = L − straight stub).
  m.kappa_bar.assign(N, Eigen::Vector2d::Zero());
  if (p.tip_shape != TipShape::straight) {
    const double sb = p.length - p.tip_straight_length;
    const double sa = sb - p.tip_bend_radius * p.tip_angle;
    for (size_t i = 1; i + 1 < N; ++i) {
      // the end nodes carry no bending: their half edges belong to nodes 1 and N−2
      const double lo = i == 1 ? 0.0 : m.arclength[i] - 0.5 * m.rest_length[i - 1];
      const double hi = i + 2 == N ? p.length : m.arclength[i] + 0.5 * m.rest_length[i];
      const double overlap = std::max(0.0, std::min(hi, sb) - std::max(lo, sa));
      const double phi = overlap / p.tip_bend_radius;  // exact turning over the Voronoi region
      m.kappa_bar[i] = Eigen::Vector2d(2.0 * std::tan(0.5 * phi), 0.0);
    }
  }
  m.alpha = p.damping_mass;
  m.beta = p.damping_stiffness;
  m.torsional_drag = p.torsional_drag;
  m.friction_mu = p.friction;
  m.friction_velocity = p.friction_velocity;
  m.entry_point = sh.entry_point;
  m.entry_direction = sh.direction.normalized();
  Vec3 up = sh.up - sh.up.dot(m.entry_direction) * m.entry_direction;
  if (up.norm() < 1e-6) up = m.entry_direction.unitOrthogonal();
  m.frame_up = up.normalized();
  (void)l;
  check_rod_model(m, ("rod model of '" + p.name + "'").c_str());
  return m;
}

DeviceParams load_device_preset(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw InputError(path, "cannot open the file", "a readable YAML device preset");
  } catch (const YAML::Exception& e) {
    throw InputError(at(path, e.mark), "YAML syntax error: " + e.msg, "a valid YAML mapping");
  }
  if (!root.IsMap()) throw InputError(at(path, node_mark(root)), "not a mapping", "a YAML mapping of device fields");
  DeviceParams p;
  p.name = std::filesystem::path(path).stem().string();
  // remember where each field was, to name file:line:col on a failed value check
  std::vector<std::pair<std::string, YAML::Mark>> marks;
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    const std::string where = at(path, kv.first.Mark());
    if (!kv.second.IsScalar())
      throw InputError(where + ": " + key, "a non-scalar value", "a number or a word");
    set_field(p, key, kv.second.Scalar(), where);
    marks.emplace_back(key, kv.second.Mark());
  }
  CheckFailure f;
  if (!check_values(p, f)) {
    std::string where = path;
    for (const auto& [k, mk] : marks)
      if (k == f.field) where = at(path, mk);
    throw InputError(where + ": " + f.field, f.found, f.expected);
  }
  return p;
}

DeviceParams load_device_preset_by_name(const std::string& directory, const std::string& name) {
  namespace fs = std::filesystem;
  const fs::path direct = fs::path(directory) / (name + ".yaml");
  if (fs::exists(direct)) return load_device_preset(direct.string());
  std::vector<std::string> files, names;
  if (fs::is_directory(directory))
    for (const auto& e : fs::directory_iterator(directory))
      if (e.path().extension() == ".yaml") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  for (const std::string& f : files) {
    const DeviceParams p = load_device_preset(f);
    if (p.name == name) return p;
    names.push_back(p.name);
  }
  std::string known;
  for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
  throw InputError(directory + ": device '" + name + "'", "no such preset", "one of: " + known);
}

DeviceParams apply_device_overrides(const DeviceParams& base,
                                    const std::vector<std::pair<std::string, std::string>>& overrides,
                                    const std::string& where) {
  DeviceParams p = base;
  for (const auto& [k, v] : overrides) set_field(p, k, v, where);
  CheckFailure f;
  if (!check_values(p, f)) throw InputError(where + ": " + f.field, f.found, f.expected);
  return p;
}

}  // namespace endo::guidewire
