// Scoring from a rubric: a hand-computed case (scoring.h's rules).
#include <gtest/gtest.h>

#include <cmath>

#include "engine/error.h"
#include "trainer/scenario.h"
#include "trainer/scoring.h"

namespace endo::trainer {
namespace {

RubricItem item(const char* metric, double threshold, Direction d, double weight, MetricGroup g, bool required,
                std::optional<double> zero = std::nullopt) {
  RubricItem i;
  i.metric = metric;
  i.threshold = threshold;
  i.direction = d;
  i.weight = weight;
  i.group = g;
  i.required = required;
  i.zero_score_at = zero;
  return i;
}

struct Fixture {
  Metrics m;
  Rubric r;
  Fixture() {
    m.path_length = 0.35;        // ≤ 0.4 m: pass → 100
    m.procedure_time = 150.0;    // ≤ 120 s: fail, zero at 240 → 100·(150−240)/(120−240) = 75
    m.max_contact_force = 2.0;   // ≤ 1.5 N: fail, required → 0
    m.cathsim_safety = 0.99;     // ≥ 0.95: pass → 100
    m.sparc = -3.0;              // ≥ −2: fail, zero at −4 → 100·(−3+4)/(−2+4) = 50
    r.items = {
        item("path_length_mm", 0.4, Direction::LowerIsBetter, 2.0, MetricGroup::Efficiency, false),
        item("procedure_time_s", 120.0, Direction::LowerIsBetter, 1.0, MetricGroup::Efficiency, false, 240.0),
        item("max_contact_force_n", 1.5, Direction::LowerIsBetter, 1.0, MetricGroup::Safety, true),
        item("cathsim_safety", 0.95, Direction::HigherIsBetter, 3.0, MetricGroup::Safety, false),
        item("sparc", -2.0, Direction::HigherIsBetter, 1.0, MetricGroup::Safety, false, -4.0),
    };
  }
};

TEST(Scoring, HandComputedRubric) {
  Fixture f;
  const Score s = score_session(f.m, f.r);
  ASSERT_EQ(s.items.size(), 5u);
  const bool passed[] = {true, false, false, true, false};
  const double scores[] = {100.0, 75.0, 0.0, 100.0, 50.0};
  for (std::size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(s.items[i].passed, passed[i]) << s.items[i].metric;
    EXPECT_NEAR(s.items[i].score, scores[i], 1e-12) << s.items[i].metric;
  }
  EXPECT_NEAR(s.efficiency, (2.0 * 100.0 + 75.0) / 3.0, 1e-12);   // 91.667
  EXPECT_NEAR(s.safety, (0.0 + 300.0 + 50.0) / 5.0, 1e-12);        // 70
  EXPECT_NEAR(s.overall, (275.0 / 3.0 + 70.0) / 2.0, 1e-12);      // 80.833
  EXPECT_FALSE(s.passed);  // the required force item fails

  f.r.efficiency_weight = 1.0;
  f.r.safety_weight = 3.0;
  EXPECT_NEAR(score_session(f.m, f.r).overall, (275.0 / 3.0 + 3.0 * 70.0) / 4.0, 1e-12);

  f.m.max_contact_force = 1.5;  // exactly at the threshold passes
  const Score t = score_session(f.m, f.r);
  EXPECT_TRUE(t.passed);
  EXPECT_NEAR(t.safety, (100.0 + 300.0 + 50.0) / 5.0, 1e-12);
}

TEST(Scoring, PartialCreditIsClampedAndNaNFails) {
  Metrics m;
  m.procedure_time = 500.0;  // beyond zero_score_at → 0
  m.time_to_target = std::nan("");
  Rubric r;
  r.items = {item("procedure_time_s", 120.0, Direction::LowerIsBetter, 1.0, MetricGroup::Efficiency, false, 240.0),
             item("time_to_target_s", 60.0, Direction::LowerIsBetter, 1.0, MetricGroup::Efficiency, true, 120.0)};
  const Score s = score_session(m, r);
  EXPECT_EQ(s.items[0].score, 0.0);
  EXPECT_FALSE(s.items[1].passed);
  EXPECT_EQ(s.items[1].score, 0.0);
  EXPECT_FALSE(s.passed);
  EXPECT_EQ(s.efficiency, 0.0);
  EXPECT_TRUE(std::isnan(s.safety));  // no safety items
  EXPECT_EQ(s.overall, 0.0);          // only the efficiency group counts
  m.procedure_time = 60.0;
  m.time_to_target = 30.0;
  const Score t = score_session(m, r);
  EXPECT_TRUE(t.passed);
  EXPECT_EQ(t.overall, 100.0);
}

TEST(Scoring, UnknownMetricThrows) {
  Rubric r;
  r.items = {item("no_such_metric", 1.0, Direction::LowerIsBetter, 1.0, MetricGroup::Safety, false)};
  EXPECT_THROW(score_session(Metrics{}, r), InputError);
  EXPECT_TRUE(std::isnan(score_session(Metrics{}, Rubric{}).overall));
  EXPECT_TRUE(score_session(Metrics{}, Rubric{}).passed);
}

// The library rubric orders a careful and a novice sample stream the right way
// round (directions and thresholds are consistent): synthetic 90 s streams, the
// same path, the novice jerky (3 Hz speed modulation), pushing into the wall
// (contact half the time at 1.2 N, two 0.5 s pushes at 3.5 N) and in the
// dangerous grade for 10 s.
TEST(Scoring, LibraryRubricPrefersCarefulOverNovice) {
  ValidateOptions options;
  options.devices_dir = std::string(ENDO_SOURCE_DIR) + "/assets/devices";
  const Scenario sc = load_scenario(std::string(ENDO_SOURCE_DIR) + "/scenarios/renal_artery_cannulation.yaml", options);
  constexpr double kPi = 3.14159265358979323846;
  auto stream = [&](bool novice) {
    const int n = 90000;
    std::vector<Sample> s(static_cast<std::size_t>(n));
    double path = 0.0;
    for (int i = 0; i < n; ++i) {
      Sample& x = s[static_cast<std::size_t>(i)];
      const double t = i * 1e-3;
      double v = 0.006 * std::pow(std::sin(kPi * t / 90.0), 2);
      if (novice) v *= 1.0 + 0.8 * std::sin(2.0 * kPi * 3.0 * t);
      x.time = t;
      x.tip_speed = v;
      path += v * 1e-3;
      x.tip_position = {0.0, 0.0, path};
      x.target_distance = std::max(0.0, 0.26 - path);
      x.fluoroscopy_on = std::fmod(t, 10.0) < 4.0;
      const bool careful_contact = std::fmod(t, 10.0) < 1.0;
      const bool novice_contact = std::fmod(t, 2.0) < 1.0;
      if (!novice && careful_contact) {
        x.contact_count = 1;
        x.contact_force = 0.4;
        x.grade = anatomy::Grade::Warning;
      }
      if (novice && novice_contact) {
        x.contact_count = 3;
        x.contact_force = (t > 30.0 && t < 30.5) || (t > 60.0 && t < 60.5) ? 3.5 : 1.2;
        x.grade = t > 40.0 && t < 50.0 ? anatomy::Grade::Dangerous : anatomy::Grade::Warning;
      }
    }
    return s;
  };
  const MetricParams p = metric_params(sc);
  const Metrics careful = compute_metrics(stream(false), p), novice = compute_metrics(stream(true), p);
  const Score a = score_session(careful, sc.rubric), b = score_session(novice, sc.rubric);
  EXPECT_TRUE(a.passed);
  EXPECT_FALSE(b.passed);
  EXPECT_GT(a.safety, b.safety);
  EXPECT_GT(a.overall, b.overall);
  EXPECT_GT(careful.sparc, novice.sparc);
  EXPECT_EQ(novice.suspected_perforations, 2.0);
  for (std::size_t i = 0; i < a.items.size(); ++i) {
    if (a.items[i].group != MetricGroup::Safety) continue;
    EXPECT_GE(a.items[i].score, b.items[i].score) << a.items[i].metric;
  }
}

}  // namespace
}  // namespace endo::trainer
