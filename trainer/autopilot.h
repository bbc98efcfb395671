// The autopilot (issue 6 item 3): a controller that takes the wire from the
// entry to a scenario target the way a careful operator would — advance along
// the vessel, slow down before a bifurcation, turn the angled tip into the
// branch the path takes, feel for resistance, pull back and try again when the
// tip goes the wrong way — and holds the tip at the target.
//
// What it reads (what a clinician has): the tip's position and the shape of
// the distal wire (fluoroscopy: the rod's node positions and the material
// frame of the shaped tip, i.e. which way the tip's bend points), the tip's
// nearest centerline branch and arclength (the operator's reading of the image
// against the roadmap: which vessel the tip is in and how far along), and the
// axial force felt at the hand. It does not read contact internals, the wall
// response or anything through the walls; its commands respect a hand's limits
// (insertion speed ≤ 50 mm/s, rotation rate ≤ π rad/s) and are rate limited.
//
// Plan (constructor; may allocate, throws endo::InputError). The target point's
// nearest centerline point gives the target branch; its parent chain up to the
// root (which starts at the entry) is the branch path. Path coordinate σ:
// centerline distance from the entry along the path (the arclength on a path
// branch plus the arclengths at which the earlier path branches were left, as
// trainer/scenario_model.h centerline_path_length). The path polyline is the
// path branches' points, each parent cut where its path child leaves. Each
// change of path branch is a junction J at σ_J (the parent point the child
// leaves from). Extracted centerlines start a child at the parent's centre and
// run inside the parent's lumen for a while, so the junction's ostium is the
// child's first point at least the parent's radius r_J from the junction point
// (σ_ost), and the ostium's level along the parent is σ_ost − r_J. The parent's
// direction of approach t_J is from its point max(r_J, 5 mm) before J to J;
// the steering direction D_J is the direction J → ostium with its component
// along t_J removed: where the tip's bend has to point to enter the child.
// A junction is steered when that direction turns by more than steer_min_angle.
//
// Per step (next(); no allocation, no exception, deterministic):
//   tip σ        the tip node's nearest point on the path polyline (σ, distance
//                d, interpolated radius r): where the image shows the tip on the
//                roadmap.
//   wrong branch the step's nearest centerline branch (Output.tip_branch) is off
//                the path and d > r + wrong_branch_margin for wrong_branch_dwell:
//                pull back to retract_distance before the ostium level.
//   bend         measured bend direction b = m1 of the shaped tip's most curved
//                edge (the rest curvature κ̄ = (κ, 0) of device.h bends the
//                tangent towards m1), projected on the plane ⊥ the shaft tangent
//                t_s (the edge two nodes proximal to the shaped tip).
//   rotation     towards D_J (plus the retry offset) within approach_distance of
//                the next steered ostium level; elsewhere, when the tip is
//                farther than centering_band·r from the path, towards the path
//                point centering_lookahead ahead (the tip lifted off the wall);
//                otherwise held. Error e = atan2(t_s·(b × D), b·D); rate
//                clamp(rotation_gain·e, ±max_rotation_rate) outside a deadband,
//                acceleration-limited. Lag: when the commanded rotation leads
//                the tip's measured rotation by more than max_rotation_lead, the
//                command waits for the tip.
//   insertion    cruise_speed in a vessel, approach_speed near a steered ostium
//                and within final_distance of the target, half the approach
//                speed while the hand feels more than half the force threshold;
//                stopped (Align) while misaligned by more than align_tolerance
//                within align_distance of the ostium level (after align_timeout
//                without success: pull back and retry); acceleration-limited.
//   resistance   axial force above force_threshold or a stalled tip (the
//                insertion advances stall_window, the tip's σ less than
//                stall_ratio of it: the wire buckles) before the last junction:
//                pull back retract_distance at retract_speed and retry with the
//                next rotation offset (0, +Δ, −Δ, +2Δ, −2Δ, … with Δ =
//                retry_rotation_step). A stalled tip past the last junction (in
//                the target branch) ends the run (given up): pulling back there
//                would lose the cannulation and pushing on only buckles the wire.
//   target       |tip − target| ≤ reach_fraction · success radius: stop, hold
//                hold_time, finished. Gives up (finished, not reached) after
//                give_up_time or max_retries retries.
//   imaging      fluoroscopy on while the wire moves and fluoro_tail after; a
//                contrast puff (contrast_puff_volume at contrast_rate) on
//                entering the approach zone of each steered junction (for a
//                pull-back junction: when the tip turns to the roof).
//
// Pull-back selection (the femoral approach to the great vessels of the arch:
// over the arch into the ascending aorta, the angled tip turned cranially,
// pulled back along the roof until it drops into the wanted ostium). Plan: a
// steered junction J whose parent goes on past it gets a reference polyline
// `over`: the path up to J, then the parent's continuation (the rest of the
// parent branch, then at each branch end its widest child by median radius —
// the main vessel going on), long enough to reach overshoot_distance past the
// ostium level. With t0 the direction over the 2 r_J before J and t1 over the
// 2 r_J after it, the parent turns by acos(t0·t1) towards N̂ = (t1 − t0)/|t1 − t0|.
// J is selected by pull-back when the parent turns by ≥ pullback_min_turn, the
// child leaves from the outer curvature (D_J · (−N̂) ≥ pullback_outer_alignment)
// and the child is a side branch (median radius < pullback_radius_ratio × the
// continuation's). Per step, with σ_o the tip's σ on `over`:
//   overshoot    from avoid_distance before the ostium level (of the first such
//                junction ahead: the other ostia on the way are passed too) at
//                approach_speed, the tip's bend aimed at the point
//                overshoot_lookahead ahead on `over` (the inner curvature,
//                away from the roof), to σ_o = level + overshoot_distance.
//                Off `over` (another side branch) deeper than
//                overshoot_wrong_margin: pull back retract_distance, go on.
//   turn         stopped; the bend turned to D_J (cranial: the roof) within
//                align_tolerance/2 or for at most align_timeout.
//   pull-back    at pullback_speed, holding the bend on D_J; a wrong vessel the
//                tip drops into is pulled out of by the pull-back itself. Past
//                level − pullback_past without engaging: overshoot again with
//                the next retry rotation offset.
//   engaged      (in any of the three) the step's nearest centerline branch is
//                a path branch past J and the tip is more than engage_margin
//                outside `over`'s lumen: J counts as passed and the advance
//                goes on along the path (centering in the branch). Should the
//                tip come back out into the main vessel (prolapse), J is
//                selected again from the overshoot.
// The target counts as reached at reach_fraction × the success radius, or
// within the success radius once the tip's σ has passed the target's (a tip
// riding the wall passes beside the centerline point).
#pragma once

#include <cstddef>
#include <numbers>
#include <vector>

#include <Eigen/Core>

#include "engine/model.h"
#include "trainer/controller.h"
#include "trainer/scenario.h"

namespace endo::trainer {

struct AutopilotParams {
  double cruise_speed = 0.015;         // m/s, insertion speed in a vessel (careful expert 5–20 mm/s)
  double approach_speed = 0.006;       // m/s, near a junction and near the target
  double retract_speed = 0.010;        // m/s, pulling back
  double acceleration = 0.05;          // m/s², insertion speed changes at most this fast
  double approach_distance = 0.020;    // m before the next ostium level to slow down and steer
  double align_distance = 0.006;       // m before the ostium level: stop until aligned
  double align_tolerance = 0.5;        // rad, |rotation error| allowed when passing a junction
  double align_timeout = 3.0;          // s stopped for alignment before pulling back to retry
  double steer_min_angle = 0.35;       // rad, a junction is steered when the child leaves the parent's tangent by more
  double final_distance = 0.015;       // m from the target: approach speed
  double reach_fraction = 0.6;         // stop when |tip − target| ≤ this × the success radius (or
                                       // within the success radius once the tip's σ has passed the target's)
  double hold_time = 1.0;              // s held at the target before finished()
  double force_threshold = 0.6;        // N, axial force at the hand that stops the advance
  double stall_window = 0.008;         // m of insertion over which the tip must progress
  double stall_ratio = 0.25;           // minimum tip progress per insertion over the window
  double wrong_branch_margin = 0.002;  // m: the tip is in a wrong branch when its nearest centerline
                                       // branch is off the path and it is this far outside the path's lumen
  double wrong_branch_dwell = 0.05;    // s the tip stays there before it counts
  double centering_lookahead = 0.006;  // m ahead along the path the tip is aimed at in a vessel
  double centering_band = 0.34;        // fraction of the radius: the tip is steered back to the
                                       // centre when it is farther out than this (eq. 4's safe band ≈ 1/3)
  double retract_distance = 0.010;     // m pulled back per retry
  double retry_rotation_step = 0.6;    // rad, rotation offset between retries
  int max_retries = 12;
  double max_rotation_rate = std::numbers::pi / 2.0;  // rad/s (≤ π: a hand's limit)
  double rotation_acceleration = 20.0;  // rad/s²
  double rotation_gain = 2.5;          // 1/s, rotation rate per rad of error
  double rotation_deadband = 0.08;     // rad, no rotation below this error
  double max_rotation_lead = 1.5;      // rad the command may lead the tip's measured rotation
  double give_up_time = 240.0;         // s
  double fluoro_tail = 0.3;            // s fluoroscopy stays on after the wire stops
  double contrast_puff_volume = 1e-6;  // m³ per steering junction (1 ml; 0: none)
  double contrast_rate = 2e-6;         // m³/s (2 ml/s)
  // Selection by pull-back (a side branch off the outer curvature of a curved
  // main vessel, e.g. a great vessel off the aortic arch's roof; see the header).
  double pullback_min_turn = 0.35;     // rad, the parent's turn over ±2 r_J around the junction
  double pullback_outer_alignment = 0.5;  // minimum D_J · (−N̂): the child leaves from the outer curvature
  double pullback_radius_ratio = 0.8;  // the child's median radius below this × the continuation's
  double avoid_distance = 0.050;       // m before the ostium level: the tip turned away from the roof
  double overshoot_distance = 0.040;   // m past the ostium level the tip is taken before pulling back
  double overshoot_lookahead = 0.015;  // m ahead on the continuation the tip is aimed at while overshooting
  double overshoot_wrong_margin = 0.006;  // m: wrong_branch_margin while overshooting (the tip slides
                                       // over the other ostia's mouths; it is in a side branch only this deep)
  double pullback_speed = 0.004;       // m/s, pulling back along the roof
  double pullback_past = 0.015;        // m below the ostium level: the pull-back missed the ostium
  double engage_margin = 0.001;        // m outside the parent's lumen: the tip has dropped into the ostium
  bool engage_on_overshoot = true;     // take the branch when the tip drops into it already on the way over
                                       // (off: backed out of like another side branch. On the library's carotid
                                       // phantom the wire drops into the left common carotid on every pass, so off
                                       // gives up at max_retries there; tests/trainer/test_autopilot_pullback.cpp)
};

// Checks the ranges (hand limits included); throws endo::InputError naming the field.
void check_autopilot_params(const AutopilotParams& params);

// A point of the path polyline (the path branches' centerline points, each
// parent cut at the point its path child leaves from).
struct PathPoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // m
  double sigma = 0.0;                  // m
  double radius = 0.0;                 // m
};

// One change of branch along the planned path.
struct PathJunction {
  int parent = -1;                     // branch index the path leaves
  int child = -1;                      // branch index it enters
  double sigma = 0.0;                  // m, path coordinate of the junction point
  double ostium_sigma = 0.0;           // m, σ of the child's first point outside the parent's lumen
  Eigen::Vector3d point = Eigen::Vector3d::Zero();       // junction point (parent's centerline), m
  Eigen::Vector3d tangent = Eigen::Vector3d::UnitZ();    // parent's direction of approach
  Eigen::Vector3d steer = Eigen::Vector3d::Zero();       // D_J: unit, ⊥ tangent (zero when not steered)
  double parent_radius = 0.0;          // m, r_p at the junction
  double turn_angle = 0.0;             // rad, between the parent's approach and the child's direction
  bool steered = false;                // turn_angle > steer_min_angle
  // Pull-back selection (steered junctions whose parent goes on past the junction):
  double level = 0.0;                  // m, σ of the ostium level, ostium_sigma − parent_radius
  double continuation_turn = 0.0;      // rad, the parent's turn from 2 r_J before to 2 r_J after the junction
  double outer_alignment = 0.0;        // D_J · (−N̂), N̂ the direction the parent turns to
  double child_radius = 0.0;           // m, median radius of the child branch
  double continuation_radius = 0.0;    // m, median radius of the continuation's first branch
  bool pullback = false;               // selected by pull-back (see the header)
  std::vector<PathPoint> over;         // the path up to the junction, then the parent's continuation
  std::vector<unsigned char> over_branch;  // per centerline branch: 1 when on `over`
  double overshoot_sigma = 0.0;        // m, σ on `over` the tip is taken to before pulling back
};

struct AutopilotPlan {
  std::vector<int> branches;           // root … target branch
  std::vector<double> offset;          // per path branch: σ of its arclength 0
  std::vector<PathJunction> junctions;
  std::vector<PathPoint> polyline;
  int target_branch = -1;
  double target_sigma = 0.0;           // m, σ of the target's nearest centerline point
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  double success_radius = 0.0;         // m
};

// Nearest point of the path polyline to x: σ, distance and interpolated radius.
struct PathProjection {
  double sigma = 0.0, distance = 0.0, radius = 0.0;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
};
PathProjection project_on_path(const AutopilotPlan& plan, const Eigen::Vector3d& x) noexcept;
// The same on any polyline of path points (e.g. PathJunction::over); a polyline of ≥ 2 points.
PathProjection project_on_polyline(const std::vector<PathPoint>& polyline, const Eigen::Vector3d& x) noexcept;
// The polyline point at path coordinate σ (clamped to the path).
Eigen::Vector3d path_point(const AutopilotPlan& plan, double sigma) noexcept;

// The branch path from the entry to the target point's nearest centerline point.
AutopilotPlan plan_path(const Model& model, const Eigen::Vector3d& target, double success_radius,
                        const AutopilotParams& params = {});

class Autopilot final : public Controller {
 public:
  enum class Phase { Advance, Align, Retract, Hold, Done, GaveUp, Overshoot, Turn, PullBack };

  Autopilot(const Model& model, const Scenario& scenario, std::size_t target_index = 0, AutopilotParams params = {});
  Input next(const ControlContext& context, Aux& aux) noexcept override;
  bool finished() const noexcept override { return phase_ == Phase::Done || phase_ == Phase::GaveUp; }
  const char* source_name() const noexcept override { return "autopilot"; }

  const AutopilotPlan& plan() const noexcept { return plan_; }
  Phase phase() const noexcept { return phase_; }
  bool reached() const noexcept { return phase_ == Phase::Hold || phase_ == Phase::Done; }
  int retries() const noexcept { return retries_; }
  double reach_time() const noexcept { return reach_time_; }  // s, NaN until reached

  // The tip's bend direction (unit, ⊥ the shaft tangent; zero for a straight tip)
  // and the shaft tangent just proximal to the shaped tip, from the rod state.
  void tip_bend(const State& state, Eigen::Vector3d& bend, Eigen::Vector3d& shaft) const noexcept;

 private:
  void start_retract(double to_sigma) noexcept;
  void next_retry_offset() noexcept;

  const Model* model_;
  AutopilotParams p_;
  AutopilotPlan plan_;
  std::vector<int> on_path_;           // per branch: index in plan_.branches or −1
  int bend_edge_ = -1;                 // most curved edge of the shaped tip
  int shaft_edge_ = -1;                // edge just proximal to the shaped tip
  double dt_ = 1e-3;

  Phase phase_ = Phase::Advance;
  double insertion_ = 0.0, rotation_ = 0.0;
  double speed_ = 0.0, rotation_rate_ = 0.0;
  double retract_to_sigma_ = 0.0, retract_to_insertion_ = 0.0;
  int retries_ = 0;
  double offset_angle_ = 0.0;
  double last_sigma_ = 0.0;
  double wrong_since_ = -1.0;
  double align_since_ = 0.0;
  double stall_insertion_ = 0.0, stall_sigma_ = 0.0;
  double tip_angle_accum_ = 0.0, rotation_at_ref_ = 0.0;  // measured tip rotation vs command (lead limit)
  Eigen::Vector3d last_bend_ = Eigen::Vector3d::Zero();
  double hold_start_ = 0.0;
  double reach_time_;
  double last_motion_time_ = -1e9;
  std::vector<unsigned char> puffed_;  // per junction
  double puff_end_ = -1.0;
  // Pull-back selection.
  int tech_ = -1;                      // junction being selected by pull-back (its `over` is the reference)
  int engaged_ = -1;                   // last junction entered by pull-back (passed)
  Phase resume_ = Phase::Advance;      // phase after a Retract
  double turn_since_ = 0.0;
};

}  // namespace endo::trainer
