// Device presets (assets/devices/*.yaml): loading, unit conversion at the file edge,
// discretisation (stiffness from material and radius, rest curvature of the tip), field
// overrides, and rejection of bad values with file, line and field in the message.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include "engine/error.h"
#include "engine/guidewire/device.h"

using namespace endo::guidewire;
namespace fs = std::filesystem;

namespace {
constexpr double kPi = 3.14159265358979323846;
const std::string kDir = std::string(ENDO_SOURCE_DIR) + "/assets/devices";

// Total turning of the discretised rest shape: Σ 2 atan(|κ̄_i|/2).
double total_turning(const RodModel& m) {
  double t = 0.0;
  for (const auto& k : m.kappa_bar) t += 2.0 * std::atan(0.5 * k.norm());
  return t;
}

std::string write_temp(const std::string& name, const std::string& text) {
  const fs::path dir = fs::temp_directory_path() / "endo_test_device";
  fs::create_directories(dir);
  const fs::path p = dir / name;
  std::ofstream(p) << text;
  return p.string();
}

const char* kGood =
    "name: t\n"
    "length_mm: 500\n"
    "outer_diameter_mm: 0.89\n"
    "core_radius_mm: 0.2\n"
    "tip_radius_mm: 0.1\n"
    "tip_length_mm: 30\n"
    "tip_shape: angled\n"
    "tip_angle_deg: 45\n"
    "tip_bend_radius_mm: 5\n";

// Replaces line `line` (1-based) of kGood by `text` and expects an InputError whose
// message names the file, that line and `field`.
void expect_rejected(const std::string& replacement, int line, const std::string& field) {
  std::string text = kGood;
  size_t pos = 0;
  for (int l = 1; l < line; ++l) pos = text.find('\n', pos) + 1;
  const size_t end = text.find('\n', pos);
  text.replace(pos, end - pos, replacement);
  const std::string path = write_temp("bad.yaml", text);
  try {
    load_device_preset(path);
    ADD_FAILURE() << "accepted: " << replacement;
  } catch (const endo::InputError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path + ":" + std::to_string(line) + ":"), std::string::npos) << msg;
    EXPECT_NE(msg.find(field), std::string::npos) << msg;
  }
}
}  // namespace

TEST(Device, PresetsLoadByNameInSIUnits) {
  const DeviceParams a = load_device_preset_by_name(kDir, "standard_035_angled");
  EXPECT_DOUBLE_EQ(a.length, 1.5);
  EXPECT_NEAR(a.outer_diameter, 0.89e-3, 1e-15);
  EXPECT_NEAR(a.youngs_modulus, 60e9, 1e-3);
  EXPECT_NEAR(a.tip_angle, kPi / 4, 1e-15);
  EXPECT_EQ(a.tip_shape, TipShape::angled);
  const DeviceParams j = load_device_preset_by_name(kDir, "j_tip_035");
  EXPECT_EQ(j.tip_shape, TipShape::j);
  EXPECT_NEAR(j.tip_bend_radius, 12.1e-3, 1e-15);
  EXPECT_NEAR(j.tip_angle, 0.4 * kPi, 1e-12);  // stEVE: 0.4π
  EXPECT_NEAR(j.length, 0.45, 1e-15);
  const DeviceParams u = load_device_preset_by_name(kDir, "micro_014");
  EXPECT_NEAR(u.outer_diameter, 0.36e-3, 1e-15);
  EXPECT_THROW(load_device_preset_by_name(kDir, "no_such_wire"), endo::InputError);
}

TEST(Device, DiscretisationStiffnessAndTipShape) {
  for (const char* name : {"standard_035_angled", "j_tip_035", "micro_014"}) {
    const DeviceParams p = load_device_preset_by_name(kDir, name);
    const RodModel m = make_rod_model(p, 301, 1e-3, Sheath{});
    // EI = Eπr⁴/4, GJ = Gπr⁴/2, EA = Eπr² for the core; the tip is softer
    const double rc = p.core_radius, rt = p.tip_radius;
    EXPECT_DOUBLE_EQ(m.EI.front(), p.youngs_modulus * kPi * std::pow(rc, 4) / 4);
    EXPECT_DOUBLE_EQ(m.EA.front(), p.youngs_modulus * kPi * rc * rc);
    EXPECT_DOUBLE_EQ(m.GJ.front(), p.youngs_modulus / (2 * (1 + p.poisson_ratio)) * kPi * std::pow(rc, 4) / 2);
    EXPECT_DOUBLE_EQ(m.EI.back(), p.tip_youngs_modulus * kPi * std::pow(rt, 4) / 4);
    EXPECT_LT(m.EI.back(), m.EI.front());
    // the discrete rest shape turns by exactly the tip angle
    EXPECT_NEAR(total_turning(m), p.tip_angle, 1e-12) << name;
    // total mass = ρ × volume
    double mass = 0.0, vol = 0.0;
    for (double x : m.mass) mass += x;
    for (size_t e = 0; e < m.EA.size(); ++e) vol += m.EA[e] / (m.EI[e] == m.EI.front() ? p.youngs_modulus : p.tip_youngs_modulus) * m.rest_length[e];
    EXPECT_NEAR(mass / (p.density * vol), 1.0, 1e-12);
  }
}

TEST(Device, OverridesAreChecked) {
  const DeviceParams a = load_device_preset_by_name(kDir, "standard_035_angled");
  const DeviceParams b = apply_device_overrides(a, {{"tip_angle_deg", "60"}, {"friction", "0.2"}}, "scenario.yaml");
  EXPECT_NEAR(b.tip_angle, kPi / 3, 1e-15);
  EXPECT_DOUBLE_EQ(b.friction, 0.2);
  EXPECT_DOUBLE_EQ(b.length, a.length);
  try {
    apply_device_overrides(a, {{"core_radius_mm", "-0.1"}}, "scenario.yaml");
    ADD_FAILURE();
  } catch (const endo::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("core_radius_mm"), std::string::npos);
  }
  EXPECT_THROW(apply_device_overrides(a, {{"colour", "blue"}}, "scenario.yaml"), endo::InputError);
}

TEST(Device, BadValuesRejectedWithFileLineField) {
  ASSERT_NO_THROW(load_device_preset(write_temp("good.yaml", kGood)));
  expect_rejected("core_radius_mm: -0.2", 4, "core_radius_mm");   // negative radius
  expect_rejected("length_mm: 0", 2, "length_mm");                 // zero length
  expect_rejected("tip_length_mm: 600", 6, "tip_length_mm");       // tip longer than the wire
  expect_rejected("tip_radius_mm: .nan", 5, "tip_radius_mm");      // NaN
  expect_rejected("tip_radius_mm: nan", 5, "tip_radius_mm");       // NaN
  expect_rejected("stiffness: 3", 6, "stiffness");                 // unknown field
  expect_rejected("tip_shape: spiral", 7, "tip_shape");            // unknown shape
  expect_rejected("tip_bend_radius_mm: 0", 9, "tip_bend_radius_mm");  // shaped tip without radius
  expect_rejected("length_mm: long", 2, "length_mm");              // not a number
}
