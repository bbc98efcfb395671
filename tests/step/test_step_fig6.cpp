// Seed 0 Fig. 6 in simulation: the feedback force when the wire meets the wall
// rises with the insertion velocity and with the included angle between wire and wall.
#include <gtest/gtest.h>


#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <string>
#include <vector>

#include "engine/file_util.h"

#include "tests/step/step_fixtures.h"

namespace endo {
namespace {

using Eigen::Vector3d;

// The renal model with the sheath on the iliac centerline 15 mm from the entry,
// aimed at `angle` (rad) off the vessel axis.
Model aimed_model(double angle) {
  Model m = step_testing::renal_model();
  const auto& pts = m.anatomy->centerline.branches[0].points;
  size_t i = 0;
  while (i + 1 < pts.size() && pts[i].arclength < 0.015) ++i;
  const Vector3d p = pts[i].position;
  const Vector3d t = (pts[i + 1].position - pts[i - 1].position).normalized();
  const Vector3d a = t.cross(Vector3d::UnitZ()).normalized();  // a fixed axis ⊥ the vessel
  const Vector3d d = Eigen::AngleAxisd(angle, a) * t;
  guidewire::Sheath sh;
  sh.entry_point = p;
  sh.direction = d;
  sh.up = d.cross(a).normalized();
  m.rod = guidewire::make_rod_model(m.device, m.rod.n_nodes, m.params.dt, sh);
  return m;
}

// Mean axial feedback over insertion 0.5–1.0 mm past the first contact.
double contact_force(const Model& m, double velocity) {
  State s = make_state(m);
  double contact_at = -1.0, sum = 0.0;
  int n = 0;
  for (int i = 1; i <= 20000; ++i) {
    const double d = velocity * i * m.params.dt;
    const Output o = step(m, s, Input{d, 0.0});
    if (contact_at < 0.0 && o.contact_count > 0) contact_at = d;
    if (contact_at < 0.0) continue;
    const double past = d - contact_at;
    if (past > 1.0e-3) break;
    if (past >= 0.5e-3) {
      sum += o.axial_force_N;
      ++n;
    }
  }
  return n > 0 ? sum / n : NAN;
}

std::vector<double> ranks(const std::vector<double>& v) {
  std::vector<size_t> idx(v.size());
  std::iota(idx.begin(), idx.end(), 0);
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return v[a] < v[b]; });
  std::vector<double> r(v.size());
  for (size_t k = 0; k < idx.size(); ++k) r[idx[k]] = static_cast<double>(k);
  return r;
}
// Spearman's ρ (no ties): Pearson correlation of the ranks.
double spearman(const std::vector<double>& x, const std::vector<double>& y) {
  const std::vector<double> rx = ranks(x), ry = ranks(y);
  const double n = static_cast<double>(x.size());
  double d2 = 0.0;
  for (size_t i = 0; i < x.size(); ++i) d2 += (rx[i] - ry[i]) * (rx[i] - ry[i]);
  return 1.0 - 6.0 * d2 / (n * (n * n - 1.0));
}

TEST(StepFig6, FeedbackRisesWithVelocityAndIncludedAngle) {
  const double deg = 3.14159265358979 / 180.0;
  std::vector<double> v, fv, ang, fa;
  const Model m40 = aimed_model(40 * deg);
  for (double vel : {5e-3, 10e-3, 20e-3, 30e-3, 40e-3, 50e-3}) {
    v.push_back(vel);
    fv.push_back(contact_force(m40, vel));
    std::printf("v %.0f mm/s F %.5f N\n", vel * 1e3, fv.back());
  }
  for (double a : {10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0}) {
    ang.push_back(a);
    fa.push_back(contact_force(aimed_model(a * deg), 20e-3));
    std::printf("angle %.0f deg F %.5f N\n", a, fa.back());
  }
  EXPECT_GE(spearman(v, fv), 0.9);
  EXPECT_GE(spearman(ang, fa), 0.9);
  // ENDO_FIG6_CSV=path writes the two sweeps (scripts/plot_fig6 draws them).
  if (const char* csv = std::getenv("ENDO_FIG6_CSV")) {
    std::string text = "sweep,x,x_unit,axial_force_n\n";
    char line[128];
    for (size_t i = 0; i < v.size(); ++i) {
      std::snprintf(line, sizeof line, "velocity,%.0f,mm/s,%.9g\n", v[i] * 1e3, fv[i]);
      text += line;
    }
    for (size_t i = 0; i < ang.size(); ++i) {
      std::snprintf(line, sizeof line, "angle,%.0f,deg,%.9g\n", ang[i], fa[i]);
      text += line;
    }
    write_file_atomic(csv, text);
  }
}

}  // namespace
}  // namespace endo
