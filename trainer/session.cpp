// The threaded session and replay verification (see session.h).
#include "trainer/session.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <thread>

#include <time.h>

#include "engine/error.h"
#include "haptics/exchange.h"
#include "haptics/pipeline.h"
#include "trainer/haptic_stepper.h"
#include "trainer/offline.h"
#include "trainer/sampling.h"
#include "trainer/snapshot.h"
#include "trainer/visual.h"

namespace endo::trainer {

namespace {

using Ring = haptics::SpscRing<StepRecord, kSessionRingCapacity>;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// run_offline's step count for a time limit (the same rounding).
std::int64_t steps_for(double max_time_s, double dt) {
  return static_cast<std::int64_t>(std::floor(max_time_s / dt + 1e-9));
}

// What the haptic thread shares with the session thread about how it ended.
struct HapticEnd {
  std::atomic<bool> done{false};
  StopReason reason = StopReason::TimeLimit;  // written before done (release)
  int signal = 0;
  std::uint64_t dropped = 0;                  // the record a full ring had no room for
};

// Fills r (its sample already set) with the events of the previous sample and
// pushes it. A full ring (`limit` records) drops it: the detector is restored
// to before this sample, so the session thread's final EventDetector::finish
// gives the events of the last sample that was recorded.
bool push_record(Ring& ring, std::size_t limit, EventDetector& detector, StepRecord& r, HapticEnd& end) noexcept {
  const EventDetector before = detector;
  r.event_count = static_cast<std::uint8_t>(detector.push(r.sample, r.events.data()));
  if (ring.size() < limit && ring.try_push(r)) return true;
  detector = before;
  end.dropped = 1;
  return false;
}

// The stops every haptic-side driver checks before a step besides its own:
// SIGINT/SIGTERM (the signal is recorded in `end`) and a recorder failure.
std::optional<StopReason> external_stop(const std::atomic<int>* stop_signal, const std::atomic<bool>& abort,
                                        HapticEnd& end) noexcept {
  if (stop_signal) {
    const int s = stop_signal->load(std::memory_order_relaxed);
    if (s != 0) {
      end.signal = s;
      return StopReason::Interrupted;
    }
  }
  if (abort.load(std::memory_order_acquire)) return StopReason::RecorderError;
  return std::nullopt;
}

// The per-step sequence of a controller session: run_offline's, plus the ring
// and the publisher. tick() returns false once the session must end (nothing
// stepped then).
class ControllerCore {
 public:
  ControllerCore(const Model& model, State& state, Controller& controller, Ring& ring, std::size_t ring_limit,
                 const SessionConfig& config, std::int64_t max_steps, SampleContext sc, const MetricParams& mp,
                 bool wait_for_room, const std::atomic<bool>& abort, HapticEnd& end)
      : model_(model), state_(state), controller_(controller), ring_(ring), ring_limit_(ring_limit),
        publisher_(config.publisher), stop_signal_(config.stop_signal), max_steps_(max_steps), sc_(sc),
        detector_(mp), wait_for_room_(wait_for_room), abort_(abort), end_(end) {}

  bool tick() noexcept {
    if (n_ >= max_steps_) return finish(StopReason::TimeLimit);
    if (controller_.finished()) return finish(StopReason::ControllerFinished);
    if (const auto why = external_stop(stop_signal_, abort_, end_)) return finish(*why);
    Aux aux;
    const ControlContext ctx{model_, state_, last_, static_cast<std::uint64_t>(n_), static_cast<double>(n_) * model_.params.dt};
    const Input in = controller_.next(ctx, aux);
    last_ = step(model_, state_, in);
    StepRecord r;
    r.step = static_cast<std::uint64_t>(n_);
    r.sample = make_sample(model_, state_, last_, in, aux, last_.axial_force_N, sc_);
    if (wait_for_room_) {
      // Fast mode: no real time to keep; wait for the session thread.
      while (ring_.size() >= ring_limit_) {
        if (abort_.load(std::memory_order_acquire)) return finish(StopReason::RecorderError);
        std::this_thread::yield();
      }
    }
    if (!push_record(ring_, ring_limit_, detector_, r, end_)) return finish(StopReason::RingOverflow);
    if (publisher_) publisher_->publish(StepView{model_, state_, last_, r.sample, r.step});
    ++n_;
    return true;
  }
  std::int64_t steps() const noexcept { return n_; }
  EventDetector& detector() noexcept { return detector_; }  // the session thread's, once this thread ended

 private:
  bool finish(StopReason reason) noexcept {
    end_.reason = reason;
    end_.done.store(true, std::memory_order_release);
    return false;
  }
  const Model& model_;
  State& state_;
  Controller& controller_;
  Ring& ring_;
  std::size_t ring_limit_;
  SnapshotPublisher* publisher_;
  const std::atomic<int>* stop_signal_;
  std::int64_t max_steps_;
  SampleContext sc_;
  EventDetector detector_;
  bool wait_for_room_;
  const std::atomic<bool>& abort_;
  HapticEnd& end_;
  Output last_;
  std::int64_t n_ = 0;
};

class CoreTickable final : public haptics::Tickable {
 public:
  explicit CoreTickable(ControllerCore& core, const HapticEnd& end) : core_(core), end_(end) {}
  void tick(const haptics::TickInfo&) noexcept override {
    if (!end_.done.load(std::memory_order_relaxed)) core_.tick();
  }

 private:
  ControllerCore& core_;
  const HapticEnd& end_;
};

// The physics behind HapticPipeline for a live device: device pose → Input,
// buttons → Aux, endo::step, the sample into the ring; returns the feedback
// force (the pipeline passes it through ForceSafety to the device). The
// sample's feedback_force is the commanded force here; the session thread
// replaces it with the rendered one from the pipeline's HapticSample ring.
class DeviceStepper final : public haptics::Stepper {
 public:
  DeviceStepper(const Model& model, State& state, Ring& ring, std::size_t ring_limit, const SessionConfig& config,
                std::int64_t max_steps, SampleContext sc, const MetricParams& mp, double target_radius,
                const std::atomic<bool>& abort, HapticEnd& end)
      : model_(model), state_(state), ring_(ring), ring_limit_(ring_limit), publisher_(config.publisher),
        stop_signal_(config.stop_signal), buttons_(config.buttons), max_steps_(max_steps), sc_(sc), detector_(mp),
        target_radius_(target_radius),
        hold_steps_(config.target_hold_s > 0.0 ? std::max<std::int64_t>(1, steps_for(config.target_hold_s, model.params.dt)) : 0),
        abort_(abort), end_(end) {}

  haptics::HapticOutput step(const haptics::HapticInput& in) noexcept override {
    haptics::HapticOutput out;  // zero force once the session has ended
    if (end_.done.load(std::memory_order_relaxed)) return out;
    if (n_ >= max_steps_) return finish(StopReason::TimeLimit);
    if (const auto why = external_stop(stop_signal_, abort_, end_)) return finish(*why);
    const Input input{in.device.insertion_m, in.device.rotation_rad};
    const Aux aux = aux_from_buttons(in.device.buttons, buttons_);
    const StepFaults before = state_.faults;
    last_ = endo::step(model_, state_, input);
    const std::uint32_t faults = HapticStepper::fault_flags(before, state_.faults, last_);
    StepRecord r;
    r.step = static_cast<std::uint64_t>(n_);
    r.sample = make_sample(model_, state_, last_, input, aux, last_.axial_force_N, sc_);
    if (!push_record(ring_, ring_limit_, detector_, r, end_)) return finish(StopReason::RingOverflow);
    if (publisher_) publisher_->publish(StepView{model_, state_, last_, r.sample, r.step});
    ++n_;
    if (hold_steps_ > 0 && sc_.has_target && r.sample.target_distance <= target_radius_) {
      if (++held_ >= hold_steps_) {
        end_.reason = StopReason::TargetHeld;
        end_.done.store(true, std::memory_order_release);
      }
    } else {
      held_ = 0;
    }
    out.force = HapticStepper::to_force(last_);  // the device's sign convention (haptic_stepper.h)
    out.faults = faults;  // a zeroed step makes force safety zero the device at once
    return out;
  }
  EventDetector& detector() noexcept { return detector_; }  // the session thread's, once the loop stopped

 private:
  haptics::HapticOutput finish(StopReason reason) noexcept {
    end_.reason = reason;
    end_.done.store(true, std::memory_order_release);
    return {};
  }
  const Model& model_;
  State& state_;
  Ring& ring_;
  std::size_t ring_limit_;
  SnapshotPublisher* publisher_;
  const std::atomic<int>* stop_signal_;
  ButtonMap buttons_;
  std::int64_t max_steps_;
  SampleContext sc_;
  EventDetector detector_;
  double target_radius_;
  std::int64_t hold_steps_;
  const std::atomic<bool>& abort_;
  HapticEnd& end_;
  Output last_;
  std::int64_t n_ = 0;
  std::int64_t held_ = 0;
};

std::string fmt(const char* format, double a, double b = 0.0) {
  char buf[160];
  std::snprintf(buf, sizeof buf, format, a, b);
  return buf;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace

SampleContext sample_context(const ScenarioModel& sm, std::size_t target_index) {
  SampleContext sc;
  if (target_index < sm.scenario.targets.size()) {
    sc.target = sm.scenario.targets[target_index].point;
    sc.has_target = true;
  }
  return sc;
}

std::string sample_difference(const Sample& rec, const Sample& rep) {
  const struct {
    const char* name;
    double a, b;
  } fields[] = {{"time", rec.time, rep.time},
                {"insertion", rec.insertion, rep.insertion},
                {"rotation", rec.rotation, rep.rotation},
                {"tip_position.x", rec.tip_position[0], rep.tip_position[0]},
                {"tip_position.y", rec.tip_position[1], rep.tip_position[1]},
                {"tip_position.z", rec.tip_position[2], rep.tip_position[2]},
                {"tip_speed", rec.tip_speed, rep.tip_speed},
                {"feedback_force", rec.feedback_force, rep.feedback_force},
                {"contact_force", rec.contact_force, rep.contact_force},
                {"contrast_flow", rec.contrast_flow, rep.contrast_flow},
                {"target_distance", rec.target_distance, rep.target_distance}};
  for (const auto& f : fields)
    if (!same_bits(f.a, f.b)) return std::string(f.name) + ": recorded " + fmt("%.17g, replayed %.17g", f.a, f.b);
  if (rec.contact_count != rep.contact_count)
    return "contact_count: recorded " + std::to_string(rec.contact_count) + ", replayed " + std::to_string(rep.contact_count);
  if (rec.grade != rep.grade)
    return "grade: recorded " + std::to_string(static_cast<int>(rec.grade)) + ", replayed " +
           std::to_string(static_cast<int>(rep.grade));
  if (rec.fluoroscopy_on != rep.fluoroscopy_on)
    return std::string("fluoroscopy_on: recorded ") + (rec.fluoroscopy_on ? "on" : "off") + ", replayed " +
           (rep.fluoroscopy_on ? "on" : "off");
  return "";
}


// ---------------------------------------------------------------------------

Aux aux_from_buttons(std::uint32_t buttons, const ButtonMap& map) noexcept {
  Aux aux;
  aux.fluoroscopy_on = (buttons & map.fluoroscopy_bit) != 0;
  aux.contrast_flow = (buttons & map.contrast_bit) != 0 ? map.contrast_flow : 0.0;
  return aux;
}

ScriptController::ScriptController(haptics::Script script, ButtonMap buttons)
    : script_(std::move(script)), buttons_(buttons) {
  if (script_.kind != haptics::DeviceKind::Coaxial2Dof)
    throw InputError("script controller", "a stylus script", "a coaxial script (t_s insertion_mm rotation_deg [buttons])");
  if (script_.keys.empty()) throw InputError("script controller", "a script without keys", "at least one key pose");
}

Input ScriptController::next(const ControlContext& context, Aux& aux) noexcept {
  const haptics::DeviceInput pose = haptics::sample_script(script_, context.time_s, &hint_);
  ended_ = context.time_s > script_.duration_s();
  aux = aux_from_buttons(pose.buttons, buttons_);
  return Input{pose.insertion_m, pose.rotation_rad};
}

RecordedInputController::RecordedInputController(const std::vector<Sample>& recorded) {
  inputs_.reserve(recorded.size());
  for (const Sample& s : recorded) {
    Recorded r;
    r.input = Input{s.insertion, s.rotation};
    r.aux.fluoroscopy_on = s.fluoroscopy_on;
    r.aux.contrast_flow = s.contrast_flow;
    inputs_.push_back(r);
  }
}

Input RecordedInputController::next(const ControlContext&, Aux& aux) noexcept {
  if (inputs_.empty()) return {};
  const Recorded& r = inputs_[std::min(next_, inputs_.size() - 1)];
  if (next_ < inputs_.size()) ++next_;
  aux = r.aux;
  return r.input;
}

struct VisualPublisher::Extras {
  SnapshotExtras value;
};

VisualPublisher::VisualPublisher(VisualThread& visual, const ScenarioModel& sm, std::size_t target_index,
                                 std::uint32_t every)
    : visual_(visual), every_(std::max<std::uint32_t>(every, 1)), dt_(sm.model->params.dt),
      extras_(std::make_shared<Extras>(Extras{session_snapshot_extras(sm, target_index)})) {}

SnapshotExtras session_snapshot_extras(const ScenarioModel& sm, std::size_t target_index) {
  SnapshotExtras e;
  e.carm.primary_rad = sm.scenario.imaging.primary_angle;
  e.carm.secondary_rad = sm.scenario.imaging.secondary_angle;
  const auto& lumen = sm.model->anatomy->lumen;
  if (!lumen.vertices.empty()) {
    Eigen::Vector3d lo = lumen.vertices.front(), hi = lo;
    for (const auto& v : lumen.vertices) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    e.carm.isocenter = 0.5 * (lo + hi);
  }
  if (target_index < sm.scenario.targets.size()) {
    e.target = sm.scenario.targets[target_index].point;
    e.target_radius_m = sm.scenario.targets[target_index].success_radius;
  }
  return e;
}

void VisualPublisher::publish(const StepView& view) noexcept {
  SnapshotExtras& e = extras_->value;
  if (view.sample.fluoroscopy_on) e.fluoro_time_s += dt_;
  e.contrast_on = view.sample.contrast_flow > 0.0;
  if (view.step % every_ != 0) return;
  fill_render_snapshot(view.model, view.state, view.output, e, visual_.write_snapshot());
  visual_.publish();
}

const char* session_mode_name(SessionMode mode) { return mode == SessionMode::Fast ? "fast" : "realtime"; }

const char* stop_reason_name(StopReason reason) {
  switch (reason) {
    case StopReason::ControllerFinished: return "controller finished";
    case StopReason::TimeLimit: return "time limit reached";
    case StopReason::TargetHeld: return "target reached and held";
    case StopReason::Interrupted: return "interrupted";
    case StopReason::RingOverflow: return "sample ring overflow (the session thread fell behind)";
    case StopReason::RecorderError: return "recorder error";
  }
  return "?";
}

MetricParams session_metric_params(const ScenarioModel& sm, std::size_t target_index) {
  MetricParams p = metric_params(sm.scenario, target_index);
  p.sample_period = sm.model->params.dt;
  return p;
}

ReportInput session_report_input(SessionDatabase& db, const ScenarioModel& sm, const SessionResult& result,
                                 std::size_t target_index) {
  ReportInput report;
  report.scenario = &sm.scenario;
  report.session = db.session(result.session_id);
  if (result.reason != StopReason::RecorderError) {
    report.samples = result.samples.empty() ? db.load_samples(result.session_id) : result.samples;
    report.events = result.events;
    report.metrics = result.metrics;
    report.score = result.score;
    return report;
  }
  // The stored stream alone: what a later `endotrainer report` shows.
  report.samples = db.load_samples(result.session_id);
  const MetricParams mp = session_metric_params(sm, target_index);
  report.events = detect_events(report.samples, mp);
  report.metrics = compute_metrics(report.samples, mp);
  report.score = score_session(report.metrics, sm.scenario.rubric);
  report.note = "the recorder failed (" + result.message + "); this report covers the " +
                std::to_string(report.samples.size()) + " stored sample(s) of the " + std::to_string(result.steps) +
                " step(s) run";
  return report;
}

SessionResult run_session(const ScenarioModel& sm, const SessionConfig& config) {
  if (!sm.model) throw InputError("run_session", "a ScenarioModel without a Model", "build_scenario_model's result");
  const Model& model = *sm.model;
  const double dt = model.params.dt;
  if ((config.controller == nullptr) == (config.device == nullptr))
    throw InputError("run_session: input", config.controller ? "both a controller and a device" : "no input source",
                     "exactly one of a controller and a device");
  if (config.device && config.mode == SessionMode::Fast)
    throw InputError("run_session: mode", "a live device in fast mode", "realtime mode for a device (a person holds it)");
  if (!sm.scenario.targets.empty() && config.target_index >= sm.scenario.targets.size())
    throw InputError("run_session: target", "index " + std::to_string(config.target_index),
                     "an index below the scenario's " + std::to_string(sm.scenario.targets.size()) + " targets");
  if (config.ring_capacity > kSessionRingCapacity)
    throw InputError("run_session: ring_capacity", std::to_string(config.ring_capacity),
                     "at most kSessionRingCapacity = " + std::to_string(kSessionRingCapacity) + " records (0: all)");
  const std::size_t ring_limit = config.ring_capacity > 0 ? config.ring_capacity : kSessionRingCapacity;

  const double max_time =
      config.max_time_s > 0.0 ? config.max_time_s : (sm.scenario.limits.time > 0.0 ? sm.scenario.limits.time : 600.0);
  const std::int64_t max_steps = steps_for(max_time, dt);
  const MetricParams mp = session_metric_params(sm, config.target_index);
  const SampleContext sc = sample_context(sm, config.target_index);

  // The device and its force safety first: a bad limit or a port that cannot
  // be bound leaves no session behind.
  std::unique_ptr<haptics::ForceSafety> safety;
  if (config.device) {
    haptics::ForceLimits limits = config.force_limits;
    if (!std::isfinite(limits.max_force_n) && sm.scenario.limits.max_force > 0.0) limits.max_force_n = sm.scenario.limits.max_force;
    safety = std::make_unique<haptics::ForceSafety>(config.device->spec(), limits, dt);
    config.device->open();
    try {
      config.device->calibrate();
      if (config.on_device_open) config.on_device_open(*config.device);
    } catch (...) {
      config.device->close();
      throw;
    }
  }
  std::unique_ptr<SessionWriter> writer;
  if (config.db) {
    SessionStart start;
    start.trainee_id = config.trainee_id;
    start.scenario_id = sm.scenario.id;
    start.scenario_digest = sm.scenario.digest;
    start.seed = sm.scenario.seed;
    start.input_source = config.controller ? config.controller->source_name() : "device";
    start.sample_period = dt;
    start.scenario_path = sm.scenario.path;
    start.input_detail = config.input_detail;
    start.target_index = static_cast<std::int64_t>(config.target_index);
    SessionWriter::Options wo;
    wo.batch_samples = config.batch_samples;
    try {
      writer = std::make_unique<SessionWriter>(*config.db, start, wo);
    } catch (...) {
      if (config.device) config.device->close();
      throw;
    }
  }

  SessionResult result;
  result.session_id = writer ? writer->session_id() : 0;

  auto ring = std::make_unique<Ring>();
  std::atomic<bool> abort{false};
  HapticEnd end;
  State state = make_state(model);

  // Device sessions: the pipeline's own exchange (its HapticSamples carry the
  // rendered force).
  std::unique_ptr<haptics::SampleRing> haptic_samples;
  std::unique_ptr<haptics::TripleBuffer<haptics::HapticSample>> haptic_snapshots;
  haptics::CommandMailbox commands;
  std::unique_ptr<DeviceStepper> stepper;
  std::unique_ptr<haptics::HapticPipeline> pipeline;
  std::unique_ptr<ControllerCore> core;
  std::unique_ptr<CoreTickable> tickable;
  haptics::MonotonicClock clock;
  std::unique_ptr<haptics::FixedRateLoop<haptics::MonotonicClock>> loop;
  std::thread fast_thread;

  haptics::LoopConfig lc = config.loop;
  lc.rate_hz = 1.0 / dt;
  lc.max_steps = 0;

  const Clock::time_point t0 = Clock::now();
  if (config.controller) {
    core = std::make_unique<ControllerCore>(model, state, *config.controller, *ring, ring_limit, config, max_steps, sc,
                                            mp, config.mode == SessionMode::Fast, abort, end);
    if (config.mode == SessionMode::Fast) {
      fast_thread = std::thread([&c = *core, &cpu = result.haptic_cpu_s] {
        while (c.tick()) {
        }
        timespec ts{};
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
        cpu = static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
      });
    } else {
      tickable = std::make_unique<CoreTickable>(*core, end);
      loop = std::make_unique<haptics::FixedRateLoop<haptics::MonotonicClock>>(*tickable, clock, lc);
      loop->start();
    }
  } else {
    haptics::Device& device = *config.device;
    haptic_samples = std::make_unique<haptics::SampleRing>();
    haptic_snapshots = std::make_unique<haptics::TripleBuffer<haptics::HapticSample>>();
    const double radius = config.target_index < sm.scenario.targets.size()
                              ? sm.scenario.targets[config.target_index].success_radius
                              : 0.0;
    stepper = std::make_unique<DeviceStepper>(model, state, *ring, ring_limit, config, max_steps, sc, mp, radius, abort,
                                              end);
    pipeline = std::make_unique<haptics::HapticPipeline>(device, *stepper, *safety, *haptic_snapshots, *haptic_samples,
                                                         commands);
    commands.try_push(haptics::Command{haptics::CommandKind::EngageForces});
    loop = std::make_unique<haptics::FixedRateLoop<haptics::MonotonicClock>>(*pipeline, clock, lc);
    loop->start();
  }

  // ---- the session thread (this one): drain the ring into the recorder ----
  std::optional<StepRecord> pending;
  haptics::HapticSample hs;
  bool have_hs = false;
  std::uint64_t unmatched_force = 0;
  std::string recorder_error;
  MetricsAccumulator metrics(mp);
  std::int64_t recorded = 0;
  // A sample waits here until the next record brings its events (or the end).
  std::optional<Sample> held;
  auto commit_sample = [&](const Sample& s, const Event* events, std::size_t n_events) {
    result.events.insert(result.events.end(), events, events + n_events);
    metrics.add(s);
    if (config.keep_samples) result.samples.push_back(s);
    ++recorded;
    if (writer && recorder_error.empty()) {
      try {
        for (std::size_t i = 0; i < n_events; ++i) writer->append_event(events[i]);  // in the sample's batch
        writer->append(s);
      } catch (const std::exception& e) {
        recorder_error = e.what();
        abort.store(true, std::memory_order_release);
      }
    }
  };
  auto record = [&](const StepRecord& r) {
    if (held) commit_sample(*held, r.events.data(), r.event_count);
    held = r.sample;
  };
  // Pops what is there; returns the number of samples recorded. `final`:
  // the haptic thread has stopped (a missing HapticSample will not come).
  auto drain = [&](bool final) {
    std::size_t n = 0;
    for (;;) {
      if (!pending) {
        StepRecord r;
        if (!ring->try_pop(r)) break;
        pending = r;
      }
      if (haptic_samples) {
        bool resolved = false;
        for (;;) {
          if (!have_hs) {
            if (!haptic_samples->try_pop(hs)) break;
            have_hs = true;
          }
          if (hs.step < pending->step) {
            have_hs = false;
            continue;
          }
          if (hs.step == pending->step) {
            pending->sample.feedback_force = std::abs(hs.rendered.axial_force_n);
            have_hs = false;
          } else {
            ++unmatched_force;  // the pipeline's ring dropped it: keep the commanded force
          }
          resolved = true;
          break;
        }
        if (!resolved) {
          if (!final) break;  // pushed later in the same tick: wait for it
          ++unmatched_force;
        }
      }
      record(*pending);
      pending.reset();
      ++n;
    }
    return n;
  };
  auto progress = [&] {
    if (!config.on_progress) return;
    SessionProgress p;
    p.samples = recorded;
    p.sim_time_s = static_cast<double>(p.samples) * dt;
    p.max_time_s = max_time;
    p.wall_s = seconds_since(t0);
    p.committed_batches = writer ? writer->committed_batches() : 0;
    config.on_progress(p);
  };

  Clock::time_point last_progress = t0;
  const auto idle = config.mode == SessionMode::Fast ? std::chrono::microseconds(200) : std::chrono::microseconds(1000);
  try {
    while (!end.done.load(std::memory_order_acquire) && !(loop && !loop->running())) {
      const std::size_t got = drain(false);
      if (Clock::now() - last_progress >= std::chrono::milliseconds(100)) {
        last_progress = Clock::now();
        progress();
      }
      if (got == 0) std::this_thread::sleep_for(idle);
    }
  } catch (...) {
    abort.store(true, std::memory_order_release);
    if (fast_thread.joinable()) fast_thread.join();
    if (loop) loop->stop();
    if (config.device) {  // the hand gets zero force on every way out, never the last command
      config.device->write(haptics::DeviceForce{});
      config.device->enable_forces(false);
      config.device->close();
    }
    throw;
  }
  if (fast_thread.joinable()) fast_thread.join();
  if (loop) {
    loop->stop();
    result.loop = loop->report();
    result.loop_warnings = loop->status().warnings;
  }
  if (config.device) {
    config.device->write(haptics::DeviceForce{});
    config.device->enable_forces(false);
    config.device->close();
  }
  drain(true);
  if (held) {  // the haptic thread has ended: its detector is this thread's now
    Event last[kMaxEventsPerSample];
    const std::size_t n = core ? core->detector().finish(last) : stepper->detector().finish(last);
    commit_sample(*held, last, n);
    held.reset();
  }
  progress();
  result.wall_s = seconds_since(t0);

  // ---- the end: metrics, events, score, digest; stored with the session ----
  result.reason = end.reason;
  result.signal = end.signal;
  result.steps = recorded;
  result.sim_time_s = static_cast<double>(result.steps) * dt;
  result.final_digest = state_digest(state);
  result.faults = state.faults;
  result.ring_dropped = end.dropped;
  if (!recorder_error.empty()) result.reason = StopReason::RecorderError;
  switch (result.reason) {
    case StopReason::ControllerFinished:
    case StopReason::TimeLimit:
    case StopReason::TargetHeld: result.status = SessionStatus::Complete; break;
    case StopReason::Interrupted: result.status = SessionStatus::Incomplete; break;
    case StopReason::RingOverflow:
    case StopReason::RecorderError: result.status = SessionStatus::Failed; break;
  }
  result.message = stop_reason_name(result.reason);
  if (result.reason == StopReason::Interrupted) result.message += " (signal " + std::to_string(result.signal) + ")";
  if (result.reason == StopReason::RingOverflow)
    result.message += ": " + std::to_string(result.ring_dropped) + " sample(s) dropped after step " +
                      std::to_string(result.steps) + "; the record ends there";
  if (result.reason == StopReason::RecorderError) result.message += ": " + recorder_error;
  if (unmatched_force > 0)
    result.message += "; " + std::to_string(unmatched_force) + " sample(s) record the commanded, not the rendered, force";

  result.metrics = metrics.finish();
  result.score = score_session(result.metrics, sm.scenario.rubric);

  if (writer && recorder_error.empty()) {
    try {
      writer->flush();
      config.db->store_metrics(result.session_id, result.metrics);
      config.db->store_score(result.session_id, result.score);
      SessionEnd se;
      se.status = result.status;
      // A step whose record was lost (overflow) is in the state, not in the stream.
      se.has_final_digest = result.reason != StopReason::RingOverflow;
      se.final_digest = result.final_digest;
      se.message = result.message;
      writer->finish(se);
    } catch (const std::exception& e) {
      result.status = SessionStatus::Failed;
      result.reason = StopReason::RecorderError;
      result.message += std::string("; recorder error at the end: ") + e.what();
    }
  }
  if (writer && !recorder_error.empty()) {
    try {
      SessionEnd se;
      se.status = SessionStatus::Failed;
      se.message = result.message;
      writer->finish(se);
    } catch (...) {
      // The next open marks it incomplete.
    }
  }
  return result;
}

// ---------------------------------------------------------------------------

void check_replay_scenario(const Scenario& scenario, const SessionInfo& session) {
  char want[17], got[17];
  std::snprintf(want, sizeof want, "%016llx", static_cast<unsigned long long>(session.scenario_digest));
  std::snprintf(got, sizeof got, "%016llx", static_cast<unsigned long long>(scenario.digest));
  if (scenario.digest != session.scenario_digest)
    throw InputError(scenario.path, std::string("scenario file digest ") + got + " (FNV-1a 64)",
                     std::string("the file session ") + std::to_string(session.id) + " ran (digest " + want +
                         "): the scenario changed since it was recorded");
  if (scenario.id != session.scenario_id)
    throw InputError(scenario.path, "scenario id '" + scenario.id + "'", "'" + session.scenario_id + "'");
}

ReplayCheck replay_recorded(const ScenarioModel& sm, const SessionInfo& session, const std::vector<Sample>& recorded,
                            const std::vector<std::pair<std::string, double>>& stored_metrics,
                            const std::function<void(std::int64_t, std::int64_t)>& progress) {
  if (!sm.model) throw InputError("replay", "a ScenarioModel without a Model", "build_scenario_model's result");
  const Model& model = *sm.model;
  if (!same_bits(session.sample_period, model.params.dt))
    throw InputError("replay: session " + std::to_string(session.id), fmt("a sample period of %.17g s", session.sample_period),
                     fmt("the model's step dt = %.17g s", model.params.dt));
  const std::size_t target = static_cast<std::size_t>(std::max<std::int64_t>(0, session.target_index));
  if (!sm.scenario.targets.empty() && target >= sm.scenario.targets.size())
    throw InputError("replay: session " + std::to_string(session.id), "target index " + std::to_string(target),
                     "a target of the scenario");

  ReplayCheck check;
  check.recorded_samples = static_cast<std::int64_t>(recorded.size());
  check.feedback_force_compared = session.input_source != "device";

  RecordedInputController controller(recorded);
  State state = make_state(model);
  OfflineOptions oo;
  oo.max_time_s = (static_cast<double>(recorded.size()) + 0.5) * model.params.dt;
  oo.stop_when_finished = true;
  oo.sample = sample_context(sm, target);
  if (progress) {
    oo.on_sample = [&progress, done = std::int64_t{0}, total = static_cast<std::int64_t>(recorded.size())](
                       const Sample&, const State&, const Output&) mutable {
      if (++done % 1000 == 0) progress(done, total);
    };
  }
  OfflineRun run = run_offline(model, state, controller, oo);
  check.replayed_samples = run.steps;
  check.replayed_digest = run.final_digest;

  const std::size_t n = std::min(recorded.size(), run.samples.size());
  unsigned char a[kSampleRecordBytes], b[kSampleRecordBytes];
  for (std::size_t i = 0; i < n; ++i) {
    Sample rep = run.samples[i];
    if (!check.feedback_force_compared) rep.feedback_force = recorded[i].feedback_force;
    encode_sample(recorded[i], a);
    encode_sample(rep, b);
    if (std::memcmp(a, b, sizeof a) == 0) continue;
    ++check.mismatched_samples;
    if (check.first_mismatch < 0) {
      check.first_mismatch = static_cast<std::int64_t>(i);
      check.mismatch_detail = sample_difference(recorded[i], rep);
    }
  }
  if (session.has_final_digest) {
    check.digest_checked = true;
    check.recorded_digest = session.final_digest;
    check.digest_match = session.final_digest == run.final_digest;
  }

  check.metrics = compute_metrics(run.samples, session_metric_params(sm, target));
  if (!stored_metrics.empty()) {
    check.metrics_checked = true;
    check.metrics_match = true;
    for (const auto& [name, value] : stored_metrics) {
      const MetricInfo* info = find_metric(name);
      if (!info) continue;  // a metric this version does not know
      const double mine = check.metrics.*(info->member);
      const bool equal = (std::isnan(mine) && std::isnan(value)) || same_bits(mine, value);
      if (!equal) {
        check.metrics_match = false;
        if (check.metrics_detail.empty())
          check.metrics_detail = name + ": stored " + fmt("%.17g, replayed %.17g", value, mine);
      }
    }
  }
  check.samples = std::move(run.samples);
  return check;
}

}  // namespace endo::trainer
