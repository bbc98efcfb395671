#include "trainer/autopilot.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "engine/error.h"

namespace endo::trainer {

namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kHandSpeed = 0.05;   // m/s, a hand's insertion speed limit (issue 6)
constexpr double kHandRotation = kPi; // rad/s

Eigen::Vector3d branch_tangent(const anatomy::CenterlineBranch& br, int i) {
  const int n = static_cast<int>(br.points.size());
  if (n < 2) return Eigen::Vector3d::UnitZ();
  const int a = std::clamp(i - 2, 0, n - 1), b = std::clamp(i + 2, 0, n - 1);
  const Eigen::Vector3d d = br.points[static_cast<std::size_t>(b)].position - br.points[static_cast<std::size_t>(a)].position;
  const double len = d.norm();
  return len > 0.0 ? Eigen::Vector3d(d / len) : Eigen::Vector3d::UnitZ();
}

// Signed angle from a to b about the unit axis (a, b ⊥ axis).
double signed_angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& axis) {
  return std::atan2(axis.dot(a.cross(b)), a.dot(b));
}

Eigen::Vector3d perpendicular_unit(const Eigen::Vector3d& v, const Eigen::Vector3d& axis) {
  const Eigen::Vector3d p = v - v.dot(axis) * axis;
  const double n = p.norm();
  return n > 1e-12 ? Eigen::Vector3d(p / n) : Eigen::Vector3d::Zero();
}

double wrap_angle(double a) { return std::remainder(a, 2.0 * kPi); }

double median_radius(const anatomy::CenterlineBranch& br) {
  std::vector<double> r;
  r.reserve(br.points.size());
  for (const anatomy::CenterlinePoint& p : br.points) r.push_back(p.radius);
  if (r.empty()) return 0.0;
  std::nth_element(r.begin(), r.begin() + static_cast<std::ptrdiff_t>(r.size() / 2), r.end());
  return r[r.size() / 2];
}

Eigen::Vector3d polyline_point(const std::vector<PathPoint>& pl, double sigma) noexcept {
  if (sigma <= pl.front().sigma) return pl.front().position;
  if (sigma >= pl.back().sigma) return pl.back().position;
  const auto it = std::upper_bound(pl.begin(), pl.end(), sigma, [](double s, const PathPoint& p) { return s < p.sigma; });
  const PathPoint& b = *it;
  const PathPoint& a = *(it - 1);
  const double t = b.sigma > a.sigma ? (sigma - a.sigma) / (b.sigma - a.sigma) : 0.0;
  return a.position + t * (b.position - a.position);
}

// Pull-back selection of junction j (see the header): the parent's
// continuation past the junction — the rest of the parent branch, then at each
// branch end its widest child (the main vessel going on) — appended to the path
// up to the junction, and whether the child is a narrower side branch leaving
// from the outer curvature of a parent that turns there.
void plan_pullback(const anatomy::CenterlineGraph& g, const AutopilotPlan& plan, PathJunction& j,
                   const AutopilotParams& params) {
  j.level = j.ostium_sigma - j.parent_radius;
  j.child_radius = median_radius(g.branches[static_cast<std::size_t>(j.child)]);
  j.over.clear();
  for (const PathPoint& p : plan.polyline)
    if (p.sigma <= j.sigma) j.over.push_back(p);
  j.over_branch.assign(g.branches.size(), 0);
  for (int b : plan.branches) {
    j.over_branch[static_cast<std::size_t>(b)] = 1;
    if (b == j.parent) break;
  }
  const double needed = j.level + params.overshoot_distance + 0.010;  // σ the continuation must reach
  int br = j.parent;
  int from = g.branches[static_cast<std::size_t>(j.child)].parent_point;
  double sigma0 = j.sigma;  // σ of point `from` of branch br
  bool first = true;
  for (int guard = 0; guard <= static_cast<int>(g.branches.size()) && !j.over.empty() && j.over.back().sigma < needed; ++guard) {
    const anatomy::CenterlineBranch& b = g.branches[static_cast<std::size_t>(br)];
    const int last = static_cast<int>(b.points.size()) - 1;
    const double s_from = b.points[static_cast<std::size_t>(std::clamp(from, 0, last))].arclength;
    for (int i = from + 1; i <= last; ++i) {
      const anatomy::CenterlinePoint& cp = b.points[static_cast<std::size_t>(i)];
      j.over.push_back(PathPoint{cp.position, sigma0 + cp.arclength - s_from, cp.radius});
    }
    sigma0 += b.points[static_cast<std::size_t>(last)].arclength - s_from;
    // The widest child leaving at the branch's end (not the path's child).
    int next = -1;
    double widest = 0.0;
    for (std::size_t c = 0; c < g.branches.size(); ++c) {
      const anatomy::CenterlineBranch& cb = g.branches[c];
      if (cb.parent != br || cb.parent_point != last || static_cast<int>(c) == j.child) continue;
      const double r = median_radius(cb);
      if (r > widest) {
        widest = r;
        next = static_cast<int>(c);
      }
    }
    if (first) j.continuation_radius = last > from ? median_radius(b) : widest;
    first = false;
    if (next < 0) break;
    j.over_branch[static_cast<std::size_t>(next)] = 1;
    br = next;
    from = 0;
  }
  j.overshoot_sigma = std::min(j.level + params.overshoot_distance, j.over.back().sigma - 0.005);
  const double L = 2.0 * j.parent_radius;
  if (!j.steered || j.over.size() < 2 || j.over.back().sigma < j.sigma + L || j.overshoot_sigma < j.level + 0.5 * params.overshoot_distance) {
    j.pullback = false;
    return;
  }
  const Eigen::Vector3d p0 = polyline_point(j.over, j.sigma - L), p1 = polyline_point(j.over, j.sigma),
                        p2 = polyline_point(j.over, j.sigma + L);
  const Eigen::Vector3d t0 = (p1 - p0).normalized(), t1 = (p2 - p1).normalized();
  j.continuation_turn = std::acos(std::clamp(t0.dot(t1), -1.0, 1.0));
  const Eigen::Vector3d dn = t1 - t0;
  j.outer_alignment = dn.norm() > 1e-9 ? -j.steer.dot(dn.normalized()) : 0.0;
  j.pullback = j.continuation_turn >= params.pullback_min_turn && j.outer_alignment >= params.pullback_outer_alignment &&
               j.child_radius < params.pullback_radius_ratio * j.continuation_radius;
}

}  // namespace

void check_autopilot_params(const AutopilotParams& p) {
  auto fail = [](const char* field, double v, const std::string& expected) {
    throw InputError(std::string("AutopilotParams.") + field, std::to_string(v), expected);
  };
  auto positive = [&](const char* f, double v) {
    if (!(v > 0.0) || !std::isfinite(v)) fail(f, v, "a finite value > 0");
  };
  auto nonneg = [&](const char* f, double v) {
    if (!(v >= 0.0) || !std::isfinite(v)) fail(f, v, "a finite value ≥ 0");
  };
  positive("cruise_speed", p.cruise_speed);
  positive("approach_speed", p.approach_speed);
  positive("retract_speed", p.retract_speed);
  for (auto [f, v] : {std::pair{"cruise_speed", p.cruise_speed}, std::pair{"approach_speed", p.approach_speed},
                      std::pair{"retract_speed", p.retract_speed}})
    if (v > kHandSpeed) fail(f, v, "≤ 0.05 m/s (a hand's insertion speed)");
  positive("acceleration", p.acceleration);
  nonneg("approach_distance", p.approach_distance);
  nonneg("align_distance", p.align_distance);
  positive("align_tolerance", p.align_tolerance);
  positive("align_timeout", p.align_timeout);
  nonneg("steer_min_angle", p.steer_min_angle);
  nonneg("final_distance", p.final_distance);
  if (!(p.reach_fraction > 0.0 && p.reach_fraction <= 1.0)) fail("reach_fraction", p.reach_fraction, "a value in (0, 1]");
  nonneg("hold_time", p.hold_time);
  positive("force_threshold", p.force_threshold);
  positive("stall_window", p.stall_window);
  if (!(p.stall_ratio >= 0.0 && p.stall_ratio < 1.0)) fail("stall_ratio", p.stall_ratio, "a value in [0, 1)");
  nonneg("wrong_branch_margin", p.wrong_branch_margin);
  nonneg("wrong_branch_dwell", p.wrong_branch_dwell);
  positive("centering_lookahead", p.centering_lookahead);
  if (!(p.centering_band > 0.0 && p.centering_band < 1.0)) fail("centering_band", p.centering_band, "a value in (0, 1)");
  positive("retract_distance", p.retract_distance);
  nonneg("retry_rotation_step", p.retry_rotation_step);
  if (p.max_retries < 0) fail("max_retries", p.max_retries, "≥ 0");
  positive("max_rotation_rate", p.max_rotation_rate);
  if (p.max_rotation_rate > kHandRotation) fail("max_rotation_rate", p.max_rotation_rate, "≤ π rad/s (a hand's rotation rate)");
  positive("rotation_acceleration", p.rotation_acceleration);
  positive("rotation_gain", p.rotation_gain);
  nonneg("rotation_deadband", p.rotation_deadband);
  positive("max_rotation_lead", p.max_rotation_lead);
  positive("give_up_time", p.give_up_time);
  nonneg("fluoro_tail", p.fluoro_tail);
  nonneg("contrast_puff_volume", p.contrast_puff_volume);
  positive("contrast_rate", p.contrast_rate);
  nonneg("pullback_min_turn", p.pullback_min_turn);
  if (!(p.pullback_outer_alignment >= -1.0 && p.pullback_outer_alignment <= 1.0))
    fail("pullback_outer_alignment", p.pullback_outer_alignment, "a value in [−1, 1]");
  if (!(p.pullback_radius_ratio >= 0.0) || !std::isfinite(p.pullback_radius_ratio))
    fail("pullback_radius_ratio", p.pullback_radius_ratio, "a finite value ≥ 0 (0: never select by pull-back)");
  nonneg("avoid_distance", p.avoid_distance);
  positive("overshoot_distance", p.overshoot_distance);
  positive("overshoot_lookahead", p.overshoot_lookahead);
  nonneg("overshoot_wrong_margin", p.overshoot_wrong_margin);
  positive("pullback_speed", p.pullback_speed);
  if (p.pullback_speed > kHandSpeed) fail("pullback_speed", p.pullback_speed, "≤ 0.05 m/s (a hand's insertion speed)");
  positive("pullback_past", p.pullback_past);
  nonneg("engage_margin", p.engage_margin);
}

AutopilotPlan plan_path(const Model& model, const Eigen::Vector3d& target, double success_radius,
                        const AutopilotParams& params) {
  if (!model.anatomy || !model.anatomy->centerline_lookup)
    throw InputError("autopilot plan", "a model without a centerline lookup", "a baked anatomy");
  const anatomy::CenterlineGraph& g = model.anatomy->centerline;
  const anatomy::CenterlineLookup::Nearest np = model.anatomy->centerline_lookup->nearest(target);
  if (np.branch < 0) throw InputError("autopilot plan", "no centerline point near the target", "a target in a vessel");

  AutopilotPlan plan;
  plan.target = target;
  plan.success_radius = success_radius;
  plan.target_branch = np.branch;
  // Parent chain, target → root.
  for (int b = np.branch, guard = 0; b >= 0; b = g.branches[static_cast<std::size_t>(b)].parent, ++guard) {
    if (guard > static_cast<int>(g.branches.size()))
      throw InputError("autopilot plan", "a cycle in the centerline's branch parents", "a tree");
    plan.branches.push_back(b);
  }
  std::reverse(plan.branches.begin(), plan.branches.end());

  plan.offset.assign(plan.branches.size(), 0.0);
  for (std::size_t k = 0; k + 1 < plan.branches.size(); ++k) {
    const anatomy::CenterlineBranch& parent = g.branches[static_cast<std::size_t>(plan.branches[k])];
    const anatomy::CenterlineBranch& child = g.branches[static_cast<std::size_t>(plan.branches[k + 1])];
    const int pp = std::clamp(child.parent_point, 0, static_cast<int>(parent.points.size()) - 1);
    const anatomy::CenterlinePoint& jp = parent.points[static_cast<std::size_t>(pp)];
    PathJunction j;
    j.parent = plan.branches[k];
    j.child = plan.branches[k + 1];
    j.sigma = plan.offset[k] + jp.arclength;
    j.point = jp.position;
    // The parent's direction of approach: from its point a tip length
    // (≥ the parent's radius) before the junction to the junction.
    const double back = std::max(jp.radius, 0.005);
    int ia = pp;
    while (ia > 0 && jp.arclength - parent.points[static_cast<std::size_t>(ia)].arclength < back) --ia;
    const Eigen::Vector3d approach = jp.position - parent.points[static_cast<std::size_t>(ia)].position;
    j.tangent = approach.norm() > 1e-9 ? Eigen::Vector3d(approach.normalized()) : branch_tangent(parent, pp);
    j.parent_radius = jp.radius;
    // The child's first point outside the parent's lumen: where the tip has to point.
    Eigen::Vector3d ostium = child.points.back().position;
    double ostium_s = child.points.back().arclength;
    for (const anatomy::CenterlinePoint& cp : child.points)
      if ((cp.position - j.point).norm() >= jp.radius) {
        ostium = cp.position;
        ostium_s = cp.arclength;
        break;
      }
    j.ostium_sigma = j.sigma + ostium_s;
    const Eigen::Vector3d dir = (ostium - j.point).normalized();
    j.turn_angle = std::acos(std::clamp(dir.dot(j.tangent), -1.0, 1.0));
    j.steered = j.turn_angle > params.steer_min_angle;
    j.steer = j.steered ? perpendicular_unit(dir, j.tangent) : Eigen::Vector3d::Zero();
    if (j.steer.isZero()) j.steered = false;
    plan.junctions.push_back(j);
    plan.offset[k + 1] = j.sigma;
  }
  // The polyline: each path branch up to the point its path child leaves from.
  for (std::size_t k = 0; k < plan.branches.size(); ++k) {
    const anatomy::CenterlineBranch& br = g.branches[static_cast<std::size_t>(plan.branches[k])];
    int last = static_cast<int>(br.points.size()) - 1;
    if (k + 1 < plan.branches.size())
      last = std::clamp(g.branches[static_cast<std::size_t>(plan.branches[k + 1])].parent_point, 0, last);
    for (int i = (k == 0 ? 0 : 1); i <= last; ++i) {
      const anatomy::CenterlinePoint& cp = br.points[static_cast<std::size_t>(i)];
      plan.polyline.push_back(PathPoint{cp.position, plan.offset[k] + cp.arclength, cp.radius});
    }
  }
  if (plan.polyline.size() < 2) throw InputError("autopilot plan", "a path of fewer than 2 centerline points", "a path");
  for (PathJunction& j : plan.junctions) plan_pullback(g, plan, j, params);
  const anatomy::CenterlineBranch& tb = g.branches[static_cast<std::size_t>(np.branch)];
  const auto i = static_cast<std::size_t>(np.segment);
  const double s1 = i + 1 < tb.points.size() ? tb.points[i + 1].arclength : tb.points[i].arclength;
  plan.target_sigma = plan.offset.back() + tb.points[i].arclength + np.t * (s1 - tb.points[i].arclength);
  return plan;
}

PathProjection project_on_polyline(const std::vector<PathPoint>& pl, const Eigen::Vector3d& x) noexcept {
  PathProjection best;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i + 1 < pl.size(); ++i) {
    const Eigen::Vector3d ab = pl[i + 1].position - pl[i].position;
    const double len2 = ab.squaredNorm();
    const double t = len2 > 0.0 ? std::clamp((x - pl[i].position).dot(ab) / len2, 0.0, 1.0) : 0.0;
    const Eigen::Vector3d q = pl[i].position + t * ab;
    const double d2 = (x - q).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best.point = q;
      best.sigma = pl[i].sigma + t * (pl[i + 1].sigma - pl[i].sigma);
      best.radius = pl[i].radius + t * (pl[i + 1].radius - pl[i].radius);
    }
  }
  best.distance = std::sqrt(best_d2);
  return best;
}

PathProjection project_on_path(const AutopilotPlan& plan, const Eigen::Vector3d& x) noexcept {
  return project_on_polyline(plan.polyline, x);
}

Eigen::Vector3d path_point(const AutopilotPlan& plan, double sigma) noexcept { return polyline_point(plan.polyline, sigma); }

Autopilot::Autopilot(const Model& model, const Scenario& scenario, std::size_t target_index, AutopilotParams params)
    : model_(&model), p_(params), reach_time_(std::numeric_limits<double>::quiet_NaN()) {
  check_autopilot_params(p_);
  if (target_index >= scenario.targets.size())
    throw InputError(scenario.path + ": targets", "target index " + std::to_string(target_index) + " of " +
                                                      std::to_string(scenario.targets.size()) + " targets",
                     "an existing target");
  const ScenarioTarget& t = scenario.targets[target_index];
  plan_ = plan_path(model, t.point, t.success_radius, p_);
  on_path_.assign(model.anatomy->centerline.branches.size(), -1);
  for (std::size_t k = 0; k < plan_.branches.size(); ++k) on_path_[static_cast<std::size_t>(plan_.branches[k])] = static_cast<int>(k);
  puffed_.assign(plan_.junctions.size(), 0);
  dt_ = model.params.dt;

  // The shaped tip: the most curved node's distal edge, and the edge proximal to
  // the first curved node (the shaft's direction as it enters the shaped part).
  const guidewire::RodModel& rod = model.rod;
  int first_curved = -1;
  double best = 0.0;
  for (int i = 0; i < rod.n_nodes; ++i) {
    const double k = rod.kappa_bar[static_cast<std::size_t>(i)].norm();
    if (k > 0.0 && first_curved < 0) first_curved = i;
    if (k > best) {
      best = k;
      bend_edge_ = std::min(i, rod.n_edges() - 1);
    }
  }
  if (first_curved >= 0) shaft_edge_ = std::max(0, first_curved - 2);
}

void Autopilot::tip_bend(const State& state, Eigen::Vector3d& bend, Eigen::Vector3d& shaft) const noexcept {
  bend.setZero();
  shaft = Eigen::Vector3d::UnitZ();
  if (bend_edge_ < 0 || shaft_edge_ < 0) return;
  shaft = state.rod.tangent[static_cast<std::size_t>(shaft_edge_)];
  Eigen::Vector3d m1, m2;
  guidewire::material_frame(state.rod, bend_edge_, m1, m2);
  bend = perpendicular_unit(m1, shaft);
}

void Autopilot::next_retry_offset() noexcept {
  ++retries_;
  // Next rotation offset: 0, +Δ, −Δ, +2Δ, −2Δ, …
  const int k = (retries_ + 1) / 2;
  offset_angle_ = (retries_ % 2 == 1 ? 1.0 : -1.0) * k * p_.retry_rotation_step;
}

void Autopilot::start_retract(double to_sigma) noexcept {
  resume_ = phase_ == Phase::Overshoot ? Phase::Overshoot : Phase::Advance;
  phase_ = Phase::Retract;
  retract_to_sigma_ = to_sigma;
  retract_to_insertion_ = insertion_;  // where the pull-back started
  wrong_since_ = -1.0;
  next_retry_offset();
}

Input Autopilot::next(const ControlContext& ctx, Aux& aux) noexcept {
  const double now = ctx.time_s;
  const Output& out = ctx.last;
  const bool have_output = ctx.step > 0;
  const Eigen::Vector3d tip = ctx.state.rod.x.back();
  const PathProjection proj = project_on_path(plan_, tip);
  const double sigma = proj.sigma;
  const double target_distance = (tip - plan_.target).norm();

  // The next junction whose ostium the tip has not passed (junctions entered
  // by pull-back count as passed), and the level of its ostium along the
  // parent (σ of the ostium point less the parent's radius).
  const PathJunction* J = nullptr;
  int jn = -1;
  for (std::size_t j = 0; j < plan_.junctions.size(); ++j)
    if (static_cast<int>(j) > engaged_ && sigma < plan_.junctions[j].ostium_sigma) {
      J = &plan_.junctions[j];
      jn = static_cast<int>(j);
      break;
    }
  const double level = J ? J->level : std::numeric_limits<double>::infinity();
  const bool approaching = J && J->steered && !J->pullback && sigma > level - p_.approach_distance;
  // Pull-back selection starts avoid_distance before the ostium level of the
  // first pull-back junction ahead, whichever junction comes next: the ostia
  // before it (e.g. the arch's other great vessels) are passed with the tip
  // aimed along the continuation, away from them. From then on the tip's place
  // is read on the junction's `over` (the path up to it and the parent going on).
  if (phase_ == Phase::Advance && J)
    for (std::size_t j = static_cast<std::size_t>(jn); j < plan_.junctions.size(); ++j) {
      const PathJunction& P = plan_.junctions[j];
      if (!P.pullback) continue;
      if (sigma > P.level - p_.avoid_distance) {
        phase_ = Phase::Overshoot;
        tech_ = static_cast<int>(j);
        stall_insertion_ = insertion_;
        stall_sigma_ = project_on_polyline(P.over, tip).sigma;
      }
      break;
    }
  const bool on_over = tech_ >= 0 && (phase_ == Phase::Overshoot || phase_ == Phase::Turn || phase_ == Phase::PullBack ||
                                      (phase_ == Phase::Retract && resume_ == Phase::Overshoot));
  const PathJunction* T = on_over ? &plan_.junctions[static_cast<std::size_t>(tech_)] : nullptr;
  PathProjection over = T ? project_on_polyline(T->over, tip) : proj;
  const bool moving_phase = phase_ == Phase::Advance || phase_ == Phase::Align || phase_ == Phase::Retract ||
                            phase_ == Phase::Overshoot || phase_ == Phase::Turn || phase_ == Phase::PullBack;

  // --- phase transitions ---------------------------------------------------------
  if (moving_phase) {
    if (now > p_.give_up_time || retries_ > p_.max_retries) {
      phase_ = Phase::GaveUp;
    } else if (target_distance <= p_.reach_fraction * plan_.success_radius ||
               (target_distance <= plan_.success_radius && sigma >= plan_.target_sigma)) {
      phase_ = Phase::Hold;
      hold_start_ = now;
      reach_time_ = now;
    }
  }
  if ((phase_ == Phase::PullBack || ((phase_ == Phase::Overshoot || phase_ == Phase::Turn) && p_.engage_on_overshoot)) && T) {
    // Engaged: the image shows the tip in a path branch past the junction,
    // outside the parent's lumen (dropped into the ostium while pulled back
    // along the roof, or already while taken over it). A wrong vessel engaged
    // on the pull-back is pulled out of by the pull-back itself.
    const int k = have_output && out.tip_branch >= 0 ? on_path_[static_cast<std::size_t>(out.tip_branch)] : -1;
    if (k > on_path_[static_cast<std::size_t>(T->parent)] && over.distance > over.radius + p_.engage_margin) {
      engaged_ = tech_;
      tech_ = -1;
      T = nullptr;
      over = proj;
      phase_ = Phase::Advance;
      stall_insertion_ = insertion_;
      stall_sigma_ = sigma;
      wrong_since_ = -1.0;
    }
  }
  if (phase_ == Phase::Advance || phase_ == Phase::Align || phase_ == Phase::Overshoot) {
    // Wrong branch: the image shows the tip in a vessel off the path (off the
    // path and the parent's continuation while overshooting), outside its lumen.
    const bool off_path = have_output && out.tip_branch >= 0 &&
                          (T ? T->over_branch[static_cast<std::size_t>(out.tip_branch)] == 0
                             : on_path_[static_cast<std::size_t>(out.tip_branch)] < 0) &&
                          over.distance > over.radius + (T ? p_.overshoot_wrong_margin : p_.wrong_branch_margin);
    if (!off_path) {
      wrong_since_ = -1.0;
    } else if (wrong_since_ < 0.0) {
      wrong_since_ = now;
    }
    const double s_ref = over.sigma;
    if (wrong_since_ >= 0.0 && now - wrong_since_ >= p_.wrong_branch_dwell) {
      if (T) {  // into a side branch before the continuation: back out a little, go on
        start_retract(s_ref - p_.retract_distance);
      } else if (engaged_ >= 0 && (J == nullptr || jn > engaged_)) {
        // The tip came back out of a branch entered by pull-back (the wire
        // prolapsed into the main vessel): select it again.
        tech_ = engaged_;
        engaged_ = -1;
        phase_ = Phase::Overshoot;
        wrong_since_ = -1.0;
        next_retry_offset();
        stall_insertion_ = insertion_;
        stall_sigma_ = project_on_polyline(plan_.junctions[static_cast<std::size_t>(tech_)].over, tip).sigma;
      } else if (J != nullptr || !plan_.junctions.empty()) {
        const PathJunction& W = J ? *J : plan_.junctions.back();
        start_retract(W.level - p_.retract_distance);
      } else {  // a target on the root branch: no junction to back out to
        start_retract(sigma - p_.retract_distance);
      }
    } else if (have_output && out.axial_force_N > p_.force_threshold) {
      start_retract(s_ref - p_.retract_distance);
    } else if (insertion_ - stall_insertion_ >= p_.stall_window) {
      const bool stalled = s_ref - stall_sigma_ < p_.stall_ratio * (insertion_ - stall_insertion_);
      stall_insertion_ = insertion_;
      stall_sigma_ = s_ref;
      // Before the last junction a stalled tip is pulled back and steered
      // again. Past it the tip is in the target branch and pulling back would
      // lose the cannulation: a careful operator stops pushing a wire that
      // only buckles and gives up there.
      if (stalled && (J || T)) start_retract(s_ref - p_.retract_distance);
      else if (stalled) phase_ = Phase::GaveUp;
    }
  }
  if (phase_ == Phase::Overshoot && T && over.sigma >= T->overshoot_sigma) {
    phase_ = Phase::Turn;
    turn_since_ = now;
  }
  if (phase_ == Phase::PullBack && T && (over.sigma < T->level - p_.pullback_past || insertion_ <= 0.0)) {
    // Pulled back past the ostium without engaging it: take the tip over again, turned a little differently.
    phase_ = Phase::Overshoot;
    next_retry_offset();
    stall_insertion_ = insertion_;
    stall_sigma_ = over.sigma;
  }
  if (phase_ == Phase::Retract) {
    const double pulled = retract_to_insertion_ - insertion_;
    const double s_ref = resume_ == Phase::Overshoot && T ? over.sigma : sigma;
    if ((s_ref <= retract_to_sigma_ && pulled >= 0.3 * p_.retract_distance) || pulled >= 3.0 * p_.retract_distance ||
        insertion_ <= 0.0) {
      phase_ = resume_ == Phase::Overshoot && tech_ >= 0 ? Phase::Overshoot : Phase::Advance;
      stall_insertion_ = insertion_;
      stall_sigma_ = s_ref;
    }
  }
  if (phase_ == Phase::Hold && now - hold_start_ >= p_.hold_time) phase_ = Phase::Done;
  // The pull-back junction's state after the transitions.
  const PathJunction* TS = tech_ >= 0 && (phase_ == Phase::Overshoot || phase_ == Phase::Turn || phase_ == Phase::PullBack ||
                                          (phase_ == Phase::Retract && resume_ == Phase::Overshoot))
                               ? &plan_.junctions[static_cast<std::size_t>(tech_)]
                               : nullptr;

  // --- rotation: the tip's bend towards the branch to enter, or back to the centre ---
  double want_rate = 0.0;
  bool steering = false;
  Eigen::Vector3d bend, shaft;
  tip_bend(ctx.state, bend, shaft);
  const bool rotating_phase = phase_ == Phase::Advance || phase_ == Phase::Align || phase_ == Phase::Retract ||
                              phase_ == Phase::Overshoot || phase_ == Phase::Turn || phase_ == Phase::PullBack;
  if (have_output && !bend.isZero() && rotating_phase) {
    Eigen::Vector3d want = Eigen::Vector3d::Zero();
    double offset = 0.0;
    if (TS && (phase_ == Phase::Turn || phase_ == Phase::PullBack)) {
      want = perpendicular_unit(TS->steer, shaft);  // the tip up against the roof, towards the ostia
      offset = offset_angle_;
    } else if (TS) {
      // Over the curve and past the ostia: the tip towards the continuation
      // ahead (the inner curvature), away from the roof.
      want = perpendicular_unit(polyline_point(TS->over, over.sigma + p_.overshoot_lookahead) - tip, shaft);
      offset = offset_angle_;
    } else if (approaching) {
      want = perpendicular_unit(J->steer, shaft);
      offset = offset_angle_;
    } else if (phase_ != Phase::Retract && proj.distance > p_.centering_band * proj.radius) {
      want = perpendicular_unit(path_point(plan_, sigma + p_.centering_lookahead) - tip, shaft);
    }
    if (!want.isZero()) {
      steering = true;
      if (!last_bend_.isZero()) tip_angle_accum_ += signed_angle(perpendicular_unit(last_bend_, shaft), bend, shaft);
      last_bend_ = bend;
      const double error = wrap_angle(signed_angle(bend, want, shaft) + offset);
      if (std::abs(error) > p_.rotation_deadband) {
        want_rate = std::clamp(p_.rotation_gain * error, -p_.max_rotation_rate, p_.max_rotation_rate);
        const double lead = (rotation_ - rotation_at_ref_) - tip_angle_accum_;
        if ((lead > p_.max_rotation_lead && want_rate > 0.0) || (lead < -p_.max_rotation_lead && want_rate < 0.0))
          want_rate = 0.0;  // wait for the tip to follow (torsional lag)
      } else {
        rotation_at_ref_ = rotation_;
        tip_angle_accum_ = 0.0;
      }
      if (approaching && phase_ == Phase::Advance && sigma > level - p_.align_distance &&
          std::abs(error) > p_.align_tolerance) {
        phase_ = Phase::Align;
        align_since_ = now;
      } else if (phase_ == Phase::Align && std::abs(error) <= 0.5 * p_.align_tolerance) {
        phase_ = Phase::Advance;
      } else if (phase_ == Phase::Align && now - align_since_ > p_.align_timeout) {
        start_retract(level - p_.approach_distance);  // the tip does not turn here: try again from below
      } else if (phase_ == Phase::Turn && (std::abs(error) <= 0.5 * p_.align_tolerance || now - turn_since_ > p_.align_timeout)) {
        phase_ = Phase::PullBack;  // pointing at the roof (or as near as it turns here): pull back along it
      }
    }
  }
  if (!steering) {
    last_bend_.setZero();
    rotation_at_ref_ = rotation_;
    tip_angle_accum_ = 0.0;
    if (phase_ == Phase::Align) phase_ = Phase::Advance;
    if (phase_ == Phase::Turn) phase_ = Phase::PullBack;
  }
  const double dw = p_.rotation_acceleration * dt_;
  rotation_rate_ = std::clamp(want_rate, rotation_rate_ - dw, rotation_rate_ + dw);
  rotation_ += rotation_rate_ * dt_;

  // --- insertion speed ------------------------------------------------------------
  double want_speed = 0.0;
  if (phase_ == Phase::Advance || phase_ == Phase::Overshoot) {
    want_speed = p_.cruise_speed;
    if (approaching || phase_ == Phase::Overshoot || target_distance < p_.final_distance + plan_.success_radius ||
        (engaged_ >= 0 && J == nullptr && sigma < plan_.junctions[static_cast<std::size_t>(engaged_)].ostium_sigma + p_.approach_distance))
      want_speed = p_.approach_speed;
    // Resistance building up: slow down before it reaches the threshold.
    if (have_output && out.axial_force_N > 0.5 * p_.force_threshold) want_speed = std::min(want_speed, p_.approach_speed * 0.5);
  } else if (phase_ == Phase::Retract) {
    want_speed = -p_.retract_speed;
  } else if (phase_ == Phase::PullBack) {
    want_speed = -p_.pullback_speed;
  }
  const double dv = p_.acceleration * dt_;
  speed_ = std::clamp(want_speed, speed_ - dv, speed_ + dv);
  insertion_ += speed_ * dt_;
  if (insertion_ <= 0.0) {
    insertion_ = 0.0;
    speed_ = std::max(speed_, 0.0);
  }

  // --- imaging --------------------------------------------------------------------
  if (std::abs(speed_) > 1e-6 || std::abs(rotation_rate_) > 1e-6) last_motion_time_ = now;
  aux.fluoroscopy_on = now - last_motion_time_ <= p_.fluoro_tail;
  // A puff on approaching each steered junction (for a pull-back junction: when
  // the tip turns to the roof, opacifying the ostia it is pulled back along).
  const int puff_j = phase_ == Phase::Turn && tech_ >= 0 ? tech_ : (approaching ? jn : -1);
  if (puff_j >= 0 && !puffed_[static_cast<std::size_t>(puff_j)] && p_.contrast_puff_volume > 0.0) {
    puffed_[static_cast<std::size_t>(puff_j)] = 1;
    puff_end_ = now + p_.contrast_puff_volume / p_.contrast_rate;
  }
  aux.contrast_flow = now < puff_end_ ? p_.contrast_rate : 0.0;
  if (aux.contrast_flow > 0.0) aux.fluoroscopy_on = true;

  return Input{insertion_, rotation_};
}

}  // namespace endo::trainer
