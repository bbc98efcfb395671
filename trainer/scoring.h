// Scoring a session against its scenario's rubric (issue 6 item 5).
//
// The pattern of the commercial proficiency scores (Mimic MScore, REFERENCES.md):
// metrics grouped into "efficiency" and "safety", each with a threshold (from an
// expert benchmark) and a direction; a session passes when every required
// metric passes.
//
//   item passes   : lower-is-better value ≤ threshold, higher-is-better value ≥ threshold
//                   (a NaN value, e.g. time_to_target when never reached, fails)
//   item score    : 100 if it passes; otherwise 0, or — when the item gives
//                   zero_score_at — linear from 100 at the threshold to 0 at
//                   zero_score_at (clamped to [0, 100])
//   group score   : Σ w·score / Σ w over the group's items (NaN for an empty group)
//   overall score : Σ W_g·group_g / Σ W_g over the non-empty groups (W_g the
//                   rubric's group weights)
//   passed        : every required item passes
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "trainer/metrics.h"

namespace endo::trainer {

enum class MetricGroup { Efficiency, Safety };
const char* metric_group_name(MetricGroup group);

enum class Direction { LowerIsBetter, HigherIsBetter };
const char* direction_name(Direction direction);

struct RubricItem {
  std::string metric;                   // a metric_catalogue() name, e.g. "path_length_mm"
  double threshold = 0.0;               // SI (the file gives the metric name's unit)
  Direction direction = Direction::LowerIsBetter;
  double weight = 1.0;                  // > 0
  MetricGroup group = MetricGroup::Efficiency;
  bool required = false;
  std::optional<double> zero_score_at;  // SI, on the failing side of the threshold
};

struct Rubric {
  std::vector<RubricItem> items;
  double efficiency_weight = 1.0;       // W_efficiency, ≥ 0
  double safety_weight = 1.0;           // W_safety, ≥ 0
};

struct ItemScore {
  std::string metric;
  MetricGroup group = MetricGroup::Efficiency;
  double value = 0.0;                   // SI
  double threshold = 0.0;               // SI
  Direction direction = Direction::LowerIsBetter;
  double weight = 1.0;
  bool required = false;
  bool passed = false;
  double score = 0.0;                   // 0–100
};

struct Score {
  std::vector<ItemScore> items;         // in rubric order
  double efficiency = 0.0;              // 0–100 or NaN
  double safety = 0.0;                  // 0–100 or NaN
  double overall = 0.0;                 // 0–100 or NaN (empty rubric)
  bool passed = false;
};

// Throws endo::InputError for a rubric item naming an unknown metric (the
// scenario loader rejects those first, with the file position).
Score score_session(const Metrics& metrics, const Rubric& rubric);

}  // namespace endo::trainer
