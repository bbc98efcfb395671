// The threaded training session (issue 6 items 4, 6): a haptic thread steps
// the simulation once per 1 ms step from an input source, a session thread
// records every step's Sample into SQLite, and an optional per-step
// SnapshotPublisher feeds the visual thread (DESIGN.md "Threads and what they
// share").
//
//   input source ─► haptic thread: controller.next / device read → endo::step
//                   → make_sample [→ force safety → device write]
//                   ├─► SPSC ring of StepRecords ─► session thread ─► SessionWriter (SQLite, WAL)
//                   └─► SnapshotPublisher (e.g. a TripleBuffer<render::RenderSnapshot> for the visual thread)
//
// Input sources: a Controller (the autopilot, a script — ScriptController —,
// or the recorded inputs of a session — RecordedInputController), or a live
// haptics::Device through haptics::HapticPipeline with ForceSafety between the
// step and the device.
//
// Modes. Realtime: the haptic thread is a FixedRateLoop<MonotonicClock> at
// 1/dt (1 kHz); the ring never blocks it: a push into a full ring ends the
// session as `failed` (the record would have a hole and could not be
// replayed), with the count in the message. Fast (controller sources only):
// the same per-step sequence in a haptic thread that does not sleep; there is
// no real time to keep, so the producer waits for room in the ring instead.
// In both modes a controller session runs exactly the per-step sequence of
// run_offline (trainer/offline.h): controller → step → make_sample with
// |axial force| as the feedback, so its samples and final state are
// bit-identical to the threadless run and replay can verify them.
//
// A device session records the force actually sent to the device (after force
// safety) as feedback_force; that depends on wall-clock timing (watchdog,
// ramp-in), so replay compares every field of such a session but that one.
//
// Stops: the controller is finished; the time limit (SessionConfig::max_time_s,
// else the scenario's limits.time); a device session's tip has stayed within
// the target's success radius for target_hold_s; *stop_signal became non-zero
// (SIGINT/SIGTERM: the session is finished cleanly, status `incomplete`); a
// ring overflow (status `failed`). The first three end `complete`.
//
// Events stream with the samples: the haptic thread runs an EventDetector
// (detect_events' rules, allocation-free) and each StepRecord carries the
// events of the sample before it (a sample's events are known once the next
// sample closes its interval). The session thread appends a sample's events to
// the writer just before the sample itself, so they are committed in the same
// batch: a session killed with SIGKILL keeps its events up to its last
// committed batch with the samples. The metrics are accumulated as the samples
// arrive (MetricsAccumulator); the session keeps no copy of the stream unless
// SessionConfig::keep_samples (memory grows with the session's length, never
// with its time limit).
//
// At the end: the last sample's events, the metrics, score_session with the
// scenario's rubric, the final state digest; all stored with the session.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "engine/model.h"
#include "engine/state.h"
#include "engine/step.h"
#include "haptics/device.h"
#include "haptics/force_safety.h"
#include "haptics/loop.h"
#include "haptics/scripted_device.h"
#include "trainer/controller.h"
#include "trainer/metrics.h"
#include "trainer/recorder.h"
#include "trainer/report.h"
#include "trainer/sampling.h"
#include "trainer/scenario_model.h"
#include "trainer/scoring.h"

namespace endo::trainer {

// ---------------------------------------------------------------------------
// Input sources as Controllers.

// Device/script buttons → Aux: bit `fluoroscopy_bit` is the fluoroscopy
// pedal, bit `contrast_bit` the contrast injector (injecting at contrast_flow).
struct ButtonMap {
  std::uint32_t fluoroscopy_bit = 1u << 0;
  std::uint32_t contrast_bit = 1u << 1;
  double contrast_flow = 4e-6;  // m³/s (4 ml/s, a hand injection)
};
Aux aux_from_buttons(std::uint32_t buttons, const ButtonMap& map) noexcept;

// A coaxial script (haptics/scripted_device.h format: t_s insertion_mm
// rotation_deg [buttons]) as a Controller: the pose at t = step·dt, linearly
// interpolated; finished once t has passed the last key (the same rule as
// ScriptedDevice's kDeviceEnded).
class ScriptController final : public Controller {
 public:
  // Throws InputError for a stylus script or one without keys.
  explicit ScriptController(haptics::Script script, ButtonMap buttons = {});
  Input next(const ControlContext& context, Aux& aux) noexcept override;
  bool finished() const noexcept override { return ended_; }
  const char* source_name() const noexcept override { return "script"; }
  double duration_s() const noexcept { return script_.duration_s(); }

 private:
  haptics::Script script_;
  ButtonMap buttons_;
  std::size_t hint_ = 0;
  bool ended_ = false;
};

// The recorded inputs of a session (insertion, rotation, fluoroscopy, contrast
// of every sample) played back one per step; finished after the last.
class RecordedInputController final : public Controller {
 public:
  explicit RecordedInputController(const std::vector<Sample>& recorded);
  Input next(const ControlContext& context, Aux& aux) noexcept override;
  bool finished() const noexcept override { return next_ >= inputs_.size(); }
  const char* source_name() const noexcept override { return "replay"; }

 private:
  struct Recorded {
    Input input;
    Aux aux;
  };
  std::vector<Recorded> inputs_;
  std::size_t next_ = 0;
};

// ---------------------------------------------------------------------------
// The visual thread's hook: called in the haptic thread after every step.
// Must not block, allocate, throw or do I/O (fill a preallocated snapshot and
// publish it through a TripleBuffer).
struct StepView {
  const Model& model;
  const State& state;
  const Output& output;
  const Sample& sample;
  std::uint64_t step;
};
class SnapshotPublisher {
 public:
  virtual ~SnapshotPublisher() = default;
  virtual void publish(const StepView& view) noexcept = 0;
};

class VisualThread;    // trainer/visual.h
struct SnapshotExtras;  // trainer/snapshot.h

// The snapshot extras a session starts with: the C-arm at the scenario's
// imaging angles, centred on the lumen's bounding box, and the active target
// (none when target_index is past the scenario's targets). Fluoroscopy time
// and contrast start at 0 / off.
SnapshotExtras session_snapshot_extras(const ScenarioModel& sm, std::size_t target_index);

// The visual thread's publisher (trainer/visual.h, trainer/snapshot.h): every
// `every` steps it fills the VisualThread's snapshot slot from the live state
// (fill_render_snapshot: allocation-free once prepared) and publishes it;
// between publications it only accumulates the fluoroscopy time. The C-arm
// takes the scenario's imaging angles, centred on the lumen's bounding box;
// the active target is drawn.
class VisualPublisher final : public SnapshotPublisher {
 public:
  // The VisualThread's prototype must come from prepare_render_snapshot(*sm.model, …).
  VisualPublisher(VisualThread& visual, const ScenarioModel& sm, std::size_t target_index, std::uint32_t every = 8);
  void publish(const StepView& view) noexcept override;

 private:
  VisualThread& visual_;
  std::uint32_t every_;
  double dt_;
  struct Extras;
  std::shared_ptr<Extras> extras_;
};

// ---------------------------------------------------------------------------

enum class SessionMode { Fast, Realtime };
const char* session_mode_name(SessionMode mode);

enum class StopReason { ControllerFinished, TimeLimit, TargetHeld, Interrupted, RingOverflow, RecorderError };
const char* stop_reason_name(StopReason reason);

// What the session thread reports while it runs (about 10 times a second).
struct SessionProgress {
  double sim_time_s = 0.0;        // simulated time recorded so far
  double max_time_s = 0.0;        // the time limit
  double wall_s = 0.0;            // since the haptic thread started
  std::int64_t samples = 0;
  std::int64_t committed_batches = 0;
};

// One step as it travels through the ring: its sample, and the events of the
// previous step's sample (EventDetector::push; none with the first step).
struct StepRecord {
  std::uint64_t step = 0;
  Sample sample;
  std::uint8_t event_count = 0;
  std::array<Event, kMaxEventsPerSample> events{};
};
inline constexpr std::size_t kSessionRingCapacity = 8192;  // 8 s at 1 kHz

struct SessionConfig {
  SessionMode mode = SessionMode::Fast;
  // The input: exactly one of controller (any mode) and device (realtime only).
  Controller* controller = nullptr;
  haptics::Device* device = nullptr;         // opened, calibrated and closed by the session
  haptics::ForceLimits force_limits;         // device sessions; max_force_n defaults to the scenario's limits.max_force_n
  ButtonMap buttons;                         // device sessions (a script carries its own)
  double target_hold_s = 1.0;                // device sessions; 0: never stop at the target
  std::size_t target_index = 0;              // the active target (target_distance, metrics)
  double max_time_s = 0.0;                   // 0: the scenario's limits.time (600 s when that is 0)

  // Recording (nullptr: nothing recorded; metrics and score are still computed).
  SessionDatabase* db = nullptr;
  std::int64_t trainee_id = 0;
  std::string input_detail;                  // stored with the session (script path, port, …)
  std::size_t batch_samples = 100;
  // Keep every sample in SessionResult::samples (grown by the session thread).
  // Off: only the database holds the stream (e.g. `endotrainer run`, whose
  // report loads it from there); the metrics and events do not need it.
  bool keep_samples = true;
  // Records the ring may hold, in [1, kSessionRingCapacity]; 0:
  // kSessionRingCapacity. Realtime: one more ends the session with a ring
  // overflow (a smaller ring fails sooner when the session thread stalls);
  // fast: the haptic thread waits for room.
  std::size_t ring_capacity = 0;

  haptics::LoopConfig loop;                  // realtime mode (rate_hz is set to 1/dt)
  const std::atomic<int>* stop_signal = nullptr;  // non-zero: stop (the value names the signal)
  SnapshotPublisher* publisher = nullptr;    // the visual thread's hook (optional)
  std::function<void(const SessionProgress&)> on_progress;  // from the session thread
  // Device sessions: called once the device is opened and calibrated, before
  // the haptic loop starts (e.g. to read a UdpDevice's bound_port()).
  std::function<void(haptics::Device&)> on_device_open;
};

struct SessionResult {
  std::int64_t session_id = 0;               // 0 when not recorded
  SessionStatus status = SessionStatus::Complete;
  StopReason reason = StopReason::TimeLimit;
  std::string message;
  int signal = 0;                            // the stop signal, when interrupted
  std::int64_t steps = 0;
  double sim_time_s = 0.0;
  double wall_s = 0.0;
  double haptic_cpu_s = 0.0;                 // fast mode: CPU time of the haptic thread
  std::uint64_t final_digest = 0;            // state_digest after the last step
  std::uint64_t ring_dropped = 0;            // samples the ring had no room for
  std::vector<Sample> samples;               // the recorded stream (empty without keep_samples)
  std::vector<Event> events;                 // detect_events of the recorded stream
  Metrics metrics;
  Score score;
  StepFaults faults;                         // the engine's recovered faults
  haptics::LoopReport loop;                  // realtime mode
  std::string loop_warnings;                 // real-time settings that were refused
  bool completed_and_passed() const { return status == SessionStatus::Complete && score.passed; }
};

// Runs one session on `sm` (its model, scenario limits, rubric and targets).
// Throws InputError for a bad configuration (no or two inputs, a device in
// fast mode, a target index or ring capacity out of range) and for a database that cannot
// record; a recorder failure during the run ends it `failed` instead.
SessionResult run_session(const ScenarioModel& sm, const SessionConfig& config);

// The scenario's metric parameters for a model (sample_period = dt).
MetricParams session_metric_params(const ScenarioModel& sm, std::size_t target_index);

// The report of a session run_session recorded in `db` (`endotrainer run`):
// its SessionInfo and stored samples (the result's own when it kept them) with
// the result's events, metrics and score — those of the stream it recorded.
// After a recorder error (result.reason == RecorderError) the database holds
// only the committed batches while the result covers every step the session
// thread saw, so the report is then built from the stored stream alone, as
// `endotrainer report` does: detect_events, compute_metrics and the rubric's
// score of the loaded samples, and ReportInput::note says that the record is
// truncated (samples stored of steps run). scenario/centerline/lumen/key
// frames are left to the caller. Throws what the database throws (e.g. the
// disk that failed the recorder cannot be read either).
ReportInput session_report_input(SessionDatabase& db, const ScenarioModel& sm, const SessionResult& result,
                                 std::size_t target_index);

// ---------------------------------------------------------------------------
// Replay verification (`endotrainer replay`).

struct ReplayCheck {
  std::int64_t recorded_samples = 0;
  std::int64_t replayed_samples = 0;
  std::int64_t first_mismatch = -1;          // step of the first differing sample, -1 if none
  std::string mismatch_detail;               // "insertion: recorded … replayed …"
  std::int64_t mismatched_samples = 0;
  bool feedback_force_compared = true;       // false for device sessions (see the top of this file)
  bool digest_checked = false;               // the session stored a final digest
  bool digest_match = false;
  std::uint64_t recorded_digest = 0, replayed_digest = 0;
  bool metrics_checked = false;              // the session stored metrics
  bool metrics_match = false;
  std::string metrics_detail;                // the first differing metric
  Metrics metrics;                           // of the replayed stream
  std::vector<Sample> samples;               // the replayed stream
  bool ok() const {
    return first_mismatch < 0 && recorded_samples == replayed_samples && (!digest_checked || digest_match) &&
           (!metrics_checked || metrics_match);
  }
};

// The sample context of a session on sm with this active target (none when
// target_index is past the scenario's targets): what make_sample measures
// target_distance to.
SampleContext sample_context(const ScenarioModel& sm, std::size_t target_index);

// The first field where two samples differ bit for bit, as "name: recorded
// …, replayed …" ("" when they are identical).
std::string sample_difference(const Sample& recorded, const Sample& replayed);

// Throws InputError when the scenario file is not the one the session ran
// (FNV-1a digest differs) or has another id.
void check_replay_scenario(const Scenario& scenario, const SessionInfo& session);

// Re-runs the recorded inputs through run_offline on sm and compares every
// recorded sample with the replayed one bit for bit (all fields), the final
// state digest and the stored metrics (exactly; NaN equals NaN). `progress`
// (optional) is called every 1000 replayed steps with (steps, recorded count).
ReplayCheck replay_recorded(const ScenarioModel& sm, const SessionInfo& session, const std::vector<Sample>& recorded,
                            const std::vector<std::pair<std::string, double>>& stored_metrics,
                            const std::function<void(std::int64_t, std::int64_t)>& progress = {});

}  // namespace endo::trainer
