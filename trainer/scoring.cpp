// Scoring from the rubric (see scoring.h).
#include "trainer/scoring.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/error.h"

namespace endo::trainer {

const char* metric_group_name(MetricGroup group) {
  return group == MetricGroup::Efficiency ? "efficiency" : "safety";
}

const char* direction_name(Direction direction) {
  return direction == Direction::LowerIsBetter ? "lower" : "higher";
}

namespace {

bool passes(double value, double threshold, Direction d) {
  if (std::isnan(value)) return false;
  return d == Direction::LowerIsBetter ? value <= threshold : value >= threshold;
}

double item_score(const RubricItem& item, double value, bool passed) {
  if (passed) return 100.0;
  if (!item.zero_score_at || std::isnan(value)) return 0.0;
  const double zero = *item.zero_score_at;
  const double span = item.threshold - zero;  // from zero-score value to threshold
  if (span == 0.0) return 0.0;
  return std::clamp(100.0 * (value - zero) / span, 0.0, 100.0);
}

}  // namespace

Score score_session(const Metrics& metrics, const Rubric& rubric) {
  constexpr double nan = std::numeric_limits<double>::quiet_NaN();
  Score out;
  out.passed = true;
  double group_sum[2] = {0.0, 0.0}, group_weight[2] = {0.0, 0.0};
  for (const RubricItem& item : rubric.items) {
    const MetricInfo* info = find_metric(item.metric);
    if (!info) throw InputError("rubric: metric '" + item.metric + "'", "an unknown metric", "a metric_catalogue() name");
    ItemScore s;
    s.metric = item.metric;
    s.group = item.group;
    s.value = metrics.*(info->member);
    s.threshold = item.threshold;
    s.direction = item.direction;
    s.weight = item.weight;
    s.required = item.required;
    s.passed = passes(s.value, item.threshold, item.direction);
    s.score = item_score(item, s.value, s.passed);
    if (item.required && !s.passed) out.passed = false;
    const int g = item.group == MetricGroup::Efficiency ? 0 : 1;
    group_sum[g] += item.weight * s.score;
    group_weight[g] += item.weight;
    out.items.push_back(std::move(s));
  }
  out.efficiency = group_weight[0] > 0.0 ? group_sum[0] / group_weight[0] : nan;
  out.safety = group_weight[1] > 0.0 ? group_sum[1] / group_weight[1] : nan;
  double sum = 0.0, weight = 0.0;
  if (group_weight[0] > 0.0) {
    sum += rubric.efficiency_weight * out.efficiency;
    weight += rubric.efficiency_weight;
  }
  if (group_weight[1] > 0.0) {
    sum += rubric.safety_weight * out.safety;
    weight += rubric.safety_weight;
  }
  out.overall = weight > 0.0 ? sum / weight : nan;
  return out;
}

}  // namespace endo::trainer
