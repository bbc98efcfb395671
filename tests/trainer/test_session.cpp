// The threaded session (issue 6 items 4, 6): fast and real-time runs give the
// threadless run_offline's samples and final state bit for bit; what they
// record replays bit for bit with identical metrics; a tampered record or a
// changed scenario is caught; SIGINT-style stops finish cleanly as
// incomplete; a live device runs through HapticPipeline with force safety;
// a session killed with SIGKILL keeps every committed batch (end to end).
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <thread>

#include "test_session_model.h"
#include "engine/error.h"
#include "haptics/scripted_device.h"
#include "haptics/udp_bridge.h"
#include "haptics/udp_device.h"
#include "trainer/offline.h"
#include "trainer/recorder.h"
#include "trainer/session.h"

namespace {

using namespace endo;
using namespace endo::trainer;
using session_testing::small_scenario_model;

class TempDir {
 public:
  explicit TempDir(const std::string& tag) {
    path_ = std::filesystem::temp_directory_path() / ("endo_session_" + tag + "_" + std::to_string(getpid()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

// 25 mm/s insertion with a rotation sweep; fluoroscopy on over [0.5, 3) s,
// contrast over [2, 2.5) s (buttons: bit 0 pedal, bit 1 injector).
constexpr const char* kScript = R"(# t_s insertion_mm rotation_deg buttons
0.0   0.0   0  0
0.5  12.5   0  1
2.0  50.0  90  3
2.5  50.0  90  1
3.0  50.0  90  0
)";

haptics::Script script() { return haptics::parse_script(kScript, haptics::DeviceKind::Coaxial2Dof, "test script"); }

OfflineRun offline(const ScenarioModel& sm, double max_time_s = 600.0) {
  ScriptController c(script());
  State st = make_state(*sm.model);
  OfflineOptions o;
  o.max_time_s = max_time_s;
  o.sample.has_target = !sm.scenario.targets.empty();
  if (o.sample.has_target) o.sample.target = sm.scenario.targets[0].point;
  return run_offline(*sm.model, st, c, o);
}

// The whole offline run is shared by the tests (deterministic).
const OfflineRun& reference() {
  static const OfflineRun run = offline(small_scenario_model());
  return run;
}

bool bit_equal(const Sample& a, const Sample& b) {
  unsigned char x[kSampleRecordBytes], y[kSampleRecordBytes];
  encode_sample(a, x);
  encode_sample(b, y);
  return std::memcmp(x, y, sizeof x) == 0;
}

void expect_prefix_bit_equal(const std::vector<Sample>& got, const std::vector<Sample>& want, std::size_t n) {
  ASSERT_LE(n, got.size());
  ASSERT_LE(n, want.size());
  std::size_t bad = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (!bit_equal(got[i], want[i]) && bad++ < 3) ADD_FAILURE() << "sample " << i << " differs";
  EXPECT_EQ(bad, 0u);
}

bool metrics_equal(const Metrics& a, const Metrics& b) {
  for (const MetricInfo& m : metric_catalogue()) {
    const double x = a.*(m.member), y = b.*(m.member);
    if (!(x == y || (std::isnan(x) && std::isnan(y)))) return false;
  }
  return true;
}

void expect_events_equal(const std::vector<Event>& got, const std::vector<Event>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) {
    EXPECT_EQ(got[i].kind, want[i].kind) << i;
    EXPECT_EQ(got[i].time, want[i].time) << i;
    EXPECT_EQ(got[i].value, want[i].value) << i;
    EXPECT_TRUE(got[i].magnitude == want[i].magnitude) << i;
  }
}

// The tests' bake cache lives under the test temporary folder, never in the
// working folder (running a test from the repository root leaves nothing there).
TEST(Session, BakeCacheIsUnderTheTestTempFolder) {
  (void)session_testing::renal_anatomy();
  const std::string dir = session_testing::bake_cache_dir();
  EXPECT_EQ(dir.rfind(::testing::TempDir(), 0), 0u) << dir;
  ASSERT_TRUE(std::filesystem::is_directory(dir)) << dir;
  EXPECT_FALSE(std::filesystem::is_empty(dir)) << "the bake was not cached in " << dir;
}

TEST(Session, ScriptControllerFollowsTheScriptAndItsButtons) {
  const OfflineRun& ref = reference();
  // Finished once t > 3 s: the step at t = 3.001 s is the last.
  ASSERT_EQ(ref.steps, 3002);
  const double dt = small_scenario_model().model->params.dt;
  // Linear interpolation: 25 mm/s from 0.5 s (12.5 mm) to 2 s (50 mm).
  EXPECT_NEAR(ref.samples[1000].insertion, 0.0125 + 0.0375 / 3.0, 1e-15);
  EXPECT_NEAR(ref.samples[1000].rotation, 0.5 / 1.5 * 0.5 * M_PI, 1e-15);
  const Metrics m = compute_metrics(ref.samples, session_metric_params(small_scenario_model(), 0));
  EXPECT_NEAR(m.fluoroscopy_time, 2.5, 1e-9);        // [0.5, 3.0)
  EXPECT_NEAR(m.contrast_volume, 0.5 * 4e-6, 1e-15);  // [2.0, 2.5) at 4 ml/s
  EXPECT_NEAR(m.procedure_time, 3002 * dt, 1e-9);
}

TEST(Session, FastSessionRecordsAndReplaysBitForBit) {
  const ScenarioModel& sm = small_scenario_model();
  const OfflineRun& ref = reference();
  TempDir dir("fast");
  SessionDatabase db(dir.file("s.sqlite"));
  ScriptController controller(script());
  SessionConfig cfg;
  cfg.mode = SessionMode::Fast;
  cfg.controller = &controller;
  cfg.db = &db;
  cfg.trainee_id = db.trainee("tester");
  cfg.input_detail = "test script";
  const SessionResult r = run_session(sm, cfg);

  EXPECT_EQ(r.status, SessionStatus::Complete);
  EXPECT_EQ(r.reason, StopReason::ControllerFinished);
  EXPECT_EQ(r.ring_dropped, 0u);
  // The threaded run is the threadless run: same samples, same final state.
  ASSERT_EQ(r.steps, ref.steps);
  expect_prefix_bit_equal(r.samples, ref.samples, ref.samples.size());
  EXPECT_EQ(r.final_digest, ref.final_digest);
  // Score: fluoroscopy 2.5 s passes (required), 2 ml of contrast fails
  // (threshold 1 ml, zero at 3 ml: score 50).
  ASSERT_EQ(r.score.items.size(), 2u);
  EXPECT_TRUE(r.score.items[0].passed);
  EXPECT_FALSE(r.score.items[1].passed);
  EXPECT_NEAR(r.score.items[1].score, 50.0, 1e-6);
  EXPECT_TRUE(r.score.passed);
  EXPECT_TRUE(r.completed_and_passed());

  // What the database holds.
  const SessionInfo info = db.session(r.session_id);
  EXPECT_EQ(info.status, SessionStatus::Complete);
  EXPECT_EQ(info.input_source, "script");
  EXPECT_EQ(info.input_detail, "test script");
  EXPECT_EQ(info.scenario_path, sm.scenario.path);
  EXPECT_EQ(info.scenario_digest, sm.scenario.digest);
  EXPECT_TRUE(info.has_final_digest);
  EXPECT_EQ(info.final_digest, r.final_digest);
  EXPECT_EQ(info.message, "controller finished");
  EXPECT_EQ(info.samples, r.steps);
  const std::vector<Sample> stored = db.load_samples(r.session_id);
  ASSERT_EQ(stored.size(), r.samples.size());
  expect_prefix_bit_equal(stored, r.samples, stored.size());
  const std::vector<Event> events = db.load_events(r.session_id);
  ASSERT_EQ(events.size(), r.events.size());
  // Fluoroscopy on at 0.5 s and off at 3.0 s; contrast from 2.0 to 2.5 s.
  int fluoro_on = 0, contrast = 0;
  for (const Event& e : events) {
    if (e.kind == EventKind::FluoroscopyOn) {
      ++fluoro_on;
      EXPECT_NEAR(e.time, 0.5, 1e-9);
    }
    if (e.kind == EventKind::ContrastStart) {
      ++contrast;
      EXPECT_NEAR(e.time, 2.0, 1e-9);
    }
  }
  EXPECT_EQ(fluoro_on, 1);
  EXPECT_EQ(contrast, 1);
  // The events streamed through the ring are detect_events' of the whole
  // stream, in order, and stored so; the streamed metrics are compute_metrics'.
  expect_events_equal(r.events, detect_events(ref.samples, session_metric_params(sm, 0)));
  expect_events_equal(events, r.events);
  EXPECT_TRUE(metrics_equal(r.metrics, compute_metrics(ref.samples, session_metric_params(sm, 0))));
  const ScoreSummary score = db.load_score(r.session_id);
  EXPECT_TRUE(score.passed);
  EXPECT_DOUBLE_EQ(score.overall, r.score.overall);

  // Replay: every sample bit for bit, the final state, the metrics exactly.
  const ReplayCheck check = replay_recorded(sm, info, stored, db.load_metrics(r.session_id));
  EXPECT_TRUE(check.ok()) << check.mismatch_detail << check.metrics_detail;
  EXPECT_EQ(check.replayed_samples, r.steps);
  EXPECT_EQ(check.first_mismatch, -1);
  EXPECT_TRUE(check.feedback_force_compared);
  EXPECT_TRUE(check.digest_checked);
  EXPECT_TRUE(check.digest_match);
  EXPECT_EQ(check.replayed_digest, r.final_digest);
  EXPECT_TRUE(check.metrics_checked);
  EXPECT_TRUE(check.metrics_match) << check.metrics_detail;
  EXPECT_TRUE(metrics_equal(check.metrics, r.metrics));
}

// Without keep_samples the session holds no copy of the stream; its events,
// metrics and record are the same.
TEST(Session, SessionWithoutKeptSamplesHasTheSameEventsMetricsAndRecord) {
  const ScenarioModel& sm = small_scenario_model();
  const OfflineRun& ref = reference();
  TempDir dir("nokeep");
  SessionDatabase db(dir.file("s.sqlite"));
  ScriptController controller(script());
  SessionConfig cfg;
  cfg.controller = &controller;
  cfg.db = &db;
  cfg.keep_samples = false;
  cfg.batch_samples = 37;
  const SessionResult r = run_session(sm, cfg);
  EXPECT_EQ(r.status, SessionStatus::Complete);
  EXPECT_TRUE(r.samples.empty());
  ASSERT_EQ(r.steps, ref.steps);
  const MetricParams mp = session_metric_params(sm, 0);
  expect_events_equal(r.events, detect_events(ref.samples, mp));
  EXPECT_TRUE(metrics_equal(r.metrics, compute_metrics(ref.samples, mp)));
  const std::vector<Sample> stored = db.load_samples(r.session_id);
  ASSERT_EQ(stored.size(), ref.samples.size());
  expect_prefix_bit_equal(stored, ref.samples, stored.size());
  expect_events_equal(db.load_events(r.session_id), r.events);
}

// The recorder fails mid-session (a file size limit stands in for a full
// disk: SQLite's WAL write fails with EFBIG). The session thread counted every
// sample it popped, but the database holds only the committed batches; the
// report `run` writes (session_report_input) is the stored stream's: its
// samples, detect_events and compute_metrics of them, and a note that says so —
// never the result's events and metrics over steps the record does not hold.
TEST(Session, RecorderFailureReportIsTheStoredStreams) {
  const ScenarioModel& sm = small_scenario_model();
  const OfflineRun& ref = reference();
  TempDir dir("recfail");
  const std::string path = dir.file("s.sqlite");
  SessionDatabase db(path);
  ScriptController controller(script());
  SessionConfig cfg;
  cfg.controller = &controller;
  cfg.db = &db;
  cfg.keep_samples = false;
  cfg.batch_samples = 100;
  std::uintmax_t used = 0;
  for (const char* suffix : {"", "-wal"}) {
    std::error_code ec;
    const auto n = std::filesystem::file_size(path + suffix, ec);
    if (!ec) used = std::max(used, n);
  }
  rlimit old{};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old), 0);
  rlimit lim = old;
  lim.rlim_cur = static_cast<rlim_t>(used + 96 * 1024);  // a few batches, not the 3002 samples
  void (*old_handler)(int) = std::signal(SIGXFSZ, SIG_IGN);
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &lim), 0);
  SessionResult r;
  try {
    r = run_session(sm, cfg);
  } catch (...) {
    setrlimit(RLIMIT_FSIZE, &old);
    std::signal(SIGXFSZ, old_handler);
    throw;
  }
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &old), 0);
  std::signal(SIGXFSZ, old_handler);

  ASSERT_EQ(r.reason, StopReason::RecorderError) << r.message;
  EXPECT_EQ(r.status, SessionStatus::Failed);
  const std::vector<Sample> stored = db.load_samples(r.session_id);
  ASSERT_GT(stored.size(), 0u);
  ASSERT_LT(static_cast<std::int64_t>(stored.size()), r.steps);
  expect_prefix_bit_equal(stored, ref.samples, stored.size());

  const ReportInput report = session_report_input(db, sm, r, 0);
  const MetricParams mp = session_metric_params(sm, 0);
  ASSERT_EQ(report.samples.size(), stored.size());
  expect_prefix_bit_equal(report.samples, stored, stored.size());
  expect_events_equal(report.events, detect_events(stored, mp));
  EXPECT_TRUE(metrics_equal(report.metrics, compute_metrics(stored, mp)));
  EXPECT_NEAR(report.metrics.procedure_time, static_cast<double>(stored.size()) * sm.model->params.dt, 1e-9);
  EXPECT_FALSE(metrics_equal(report.metrics, r.metrics));  // the result covers steps the record lacks
  const Score score = score_session(report.metrics, sm.scenario.rubric);
  EXPECT_EQ(report.score.passed, score.passed);
  EXPECT_TRUE(report.score.overall == score.overall || (std::isnan(score.overall) && std::isnan(report.score.overall)));
  EXPECT_NE(report.note.find("covers the " + std::to_string(stored.size()) + " stored sample(s) of the " +
                             std::to_string(r.steps) + " step(s) run"),
            std::string::npos)
      << report.note;
  EXPECT_EQ(report.session.id, r.session_id);

  // A session that recorded everything reports its own events and metrics,
  // with no note.
  TempDir ok_dir("recok");
  SessionDatabase ok_db(ok_dir.file("s.sqlite"));
  ScriptController c2(script());
  cfg.controller = &c2;
  cfg.db = &ok_db;
  const SessionResult ok = run_session(sm, cfg);
  ASSERT_EQ(ok.status, SessionStatus::Complete);
  const ReportInput ok_report = session_report_input(ok_db, sm, ok, 0);
  ASSERT_EQ(ok_report.samples.size(), ref.samples.size());
  EXPECT_TRUE(metrics_equal(ok_report.metrics, ok.metrics));
  expect_events_equal(ok_report.events, ok.events);
  EXPECT_TRUE(ok_report.note.empty());
}

TEST(Session, ReplayFindsATamperedRecord) {
  const ScenarioModel& sm = small_scenario_model();
  const OfflineRun& ref = reference();
  SessionInfo info;
  info.id = 7;
  info.input_source = "script";
  info.sample_period = sm.model->params.dt;
  info.has_final_digest = true;
  info.final_digest = ref.final_digest;

  Metrics m = compute_metrics(ref.samples, session_metric_params(sm, 0));
  std::vector<std::pair<std::string, double>> stored;
  for (const MetricInfo& mi : metric_catalogue()) stored.emplace_back(mi.name, m.*(mi.member));
  const ReplayCheck clean = replay_recorded(sm, info, ref.samples, stored);
  EXPECT_TRUE(clean.ok());
  EXPECT_TRUE(clean.metrics_checked);

  // An output field changed (tip speed at step 500): that sample differs, the
  // inputs did not change, so the final state still matches.
  std::vector<Sample> out_changed = ref.samples;
  out_changed[500].tip_speed = std::nextafter(out_changed[500].tip_speed, 1.0);
  const ReplayCheck a = replay_recorded(sm, info, out_changed, {});
  EXPECT_FALSE(a.ok());
  EXPECT_EQ(a.first_mismatch, 500);
  EXPECT_EQ(a.mismatched_samples, 1);
  EXPECT_EQ(a.mismatch_detail.rfind("tip_speed:", 0), 0u) << a.mismatch_detail;
  EXPECT_TRUE(a.digest_match);

  // A recorded input changed (1 mm more insertion at step 1234): the replay
  // drives the wire with it, so the input fields agree but the tip that step
  // does not, and the states diverge.
  std::vector<Sample> in_changed = ref.samples;
  in_changed[1234].insertion += 1e-3;
  const ReplayCheck b = replay_recorded(sm, info, in_changed, {});
  EXPECT_FALSE(b.ok());
  EXPECT_EQ(b.first_mismatch, 1234);
  EXPECT_EQ(b.mismatch_detail.rfind("tip_position.", 0), 0u) << b.mismatch_detail;
  EXPECT_FALSE(b.digest_match);

  // A wrong stored digest and a wrong stored metric, each reported.
  SessionInfo bad = info;
  bad.final_digest ^= 1;
  for (auto& [name, value] : stored)
    if (name == "path_length_mm") value = std::nextafter(value, 1.0);
  const ReplayCheck c = replay_recorded(sm, bad, ref.samples, stored);
  EXPECT_FALSE(c.ok());
  EXPECT_EQ(c.first_mismatch, -1);
  EXPECT_TRUE(c.digest_checked);
  EXPECT_FALSE(c.digest_match);
  EXPECT_FALSE(c.metrics_match);
  EXPECT_EQ(c.metrics_detail.rfind("path_length_mm:", 0), 0u) << c.metrics_detail;
}

TEST(Session, ReplayRefusesAChangedScenario) {
  const ScenarioModel& sm = small_scenario_model();
  SessionInfo info;
  info.id = 3;
  info.scenario_id = sm.scenario.id;
  info.scenario_digest = sm.scenario.digest;
  EXPECT_NO_THROW(check_replay_scenario(sm.scenario, info));
  info.scenario_digest ^= 0x10;
  try {
    check_replay_scenario(sm.scenario, info);
    FAIL() << "a changed scenario was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), sm.scenario.path);
    EXPECT_NE(std::string(e.what()).find("changed since it was recorded"), std::string::npos) << e.what();
  }
}

// Stops the session from the haptic thread at a given step, as the SIGINT
// handler would, and counts what it was shown.
class StopAtStep final : public SnapshotPublisher {
 public:
  StopAtStep(std::atomic<int>& flag, std::uint64_t at) : flag_(flag), at_(at) {}
  void publish(const StepView& v) noexcept override {
    if (v.step != published) consecutive = false;
    ++published;
    last_time = v.sample.time;
    last_digest = state_digest(v.state);
    if (v.step == at_) flag_.store(SIGINT);
  }
  std::uint64_t published = 0;
  bool consecutive = true;
  double last_time = 0.0;
  std::uint64_t last_digest = 0;

 private:
  std::atomic<int>& flag_;
  std::uint64_t at_;
};

TEST(Session, InterruptFinishesCleanlyAsIncompleteAndStillReplays) {
  const ScenarioModel& sm = small_scenario_model();
  TempDir dir("interrupt");
  SessionDatabase db(dir.file("s.sqlite"));
  std::atomic<int> stop{0};
  StopAtStep publisher(stop, 700);
  ScriptController controller(script());
  SessionConfig cfg;
  cfg.controller = &controller;
  cfg.db = &db;
  cfg.stop_signal = &stop;
  cfg.publisher = &publisher;
  const SessionResult r = run_session(sm, cfg);
  // The flag is seen before the next step: steps 0…700 ran.
  EXPECT_EQ(r.steps, 701);
  EXPECT_EQ(r.status, SessionStatus::Incomplete);
  EXPECT_EQ(r.reason, StopReason::Interrupted);
  EXPECT_EQ(r.signal, SIGINT);
  EXPECT_EQ(publisher.published, 701u);
  EXPECT_TRUE(publisher.consecutive);
  EXPECT_EQ(publisher.last_time, r.samples.back().time);
  EXPECT_EQ(publisher.last_digest, r.final_digest);
  expect_prefix_bit_equal(r.samples, reference().samples, 701);

  const SessionInfo info = db.session(r.session_id);
  EXPECT_EQ(info.status, SessionStatus::Incomplete);
  EXPECT_EQ(info.samples, 701);
  EXPECT_NE(info.message.find("interrupted (signal 2)"), std::string::npos) << info.message;
  EXPECT_FALSE(info.ended_utc.empty());
  const ReplayCheck check = replay_recorded(sm, info, db.load_samples(r.session_id), db.load_metrics(r.session_id));
  EXPECT_TRUE(check.ok()) << check.mismatch_detail;
  EXPECT_TRUE(check.digest_match);
}

TEST(Session, RealtimeSessionMatchesTheOfflineRun) {
  // 0.3 s on the 1 kHz FixedRateLoop (without SCHED_FIFO: a test must not
  // take a core); overruns skip deadlines, never steps, so the samples are the
  // offline run's whatever the timing.
  const ScenarioModel& sm = small_scenario_model();
  ScriptController controller(script());
  SessionConfig cfg;
  cfg.mode = SessionMode::Realtime;
  cfg.controller = &controller;
  cfg.max_time_s = 0.3;
  cfg.loop.realtime = false;
  const SessionResult r = run_session(sm, cfg);
  EXPECT_EQ(r.status, SessionStatus::Complete);
  EXPECT_EQ(r.reason, StopReason::TimeLimit);
  ASSERT_EQ(r.steps, 300);
  expect_prefix_bit_equal(r.samples, reference().samples, 300);
  EXPECT_EQ(r.final_digest, offline(sm, 0.3).final_digest);
  EXPECT_GE(r.loop.steps, 300u);
  EXPECT_EQ(r.session_id, 0);  // nothing recorded without a database
}

TEST(Session, DeviceSessionRunsThroughForceSafety) {
  // A ScriptedDevice read once per tick gives the pose at step·dt, the same
  // stream as the ScriptController: the physics fields equal the offline run;
  // the recorded feedback is the force after ForceSafety (clamp, slew, ramp-in).
  const ScenarioModel& sm = small_scenario_model();
  TempDir dir("device");
  SessionDatabase db(dir.file("s.sqlite"));
  haptics::ScriptedDevice device(script(), sm.model->params.dt);
  SessionConfig cfg;
  cfg.mode = SessionMode::Realtime;
  cfg.device = &device;
  cfg.db = &db;
  cfg.max_time_s = 0.4;
  cfg.loop.realtime = false;
  cfg.force_limits.max_force_n = 0.5;
  const SessionResult r = run_session(sm, cfg);
  EXPECT_EQ(r.status, SessionStatus::Complete);
  ASSERT_EQ(r.steps, 400);
  const OfflineRun& ref = reference();
  const double step_limit = 100.0 * sm.model->params.dt;  // force_slew_n_per_s · dt
  for (std::size_t i = 0; i < 400; ++i) {
    Sample s = r.samples[i];
    EXPECT_LE(s.feedback_force, 0.5 + 1e-12) << i;
    EXPECT_LE(s.feedback_force, step_limit * static_cast<double>(i + 1) + 1e-12) << i;  // from zero, slew-limited
    s.feedback_force = ref.samples[i].feedback_force;
    ASSERT_TRUE(bit_equal(s, ref.samples[i])) << "sample " << i;
  }
  EXPECT_EQ(r.final_digest, offline(sm, 0.4).final_digest);
  EXPECT_EQ(device.writes(), r.loop.steps + 1);  // every tick, plus the zero force at the end
  EXPECT_EQ(device.last_force().axial_force_n, 0.0);

  const SessionInfo info = db.session(r.session_id);
  EXPECT_EQ(info.input_source, "device");
  const ReplayCheck check = replay_recorded(sm, info, db.load_samples(r.session_id), db.load_metrics(r.session_id));
  EXPECT_FALSE(check.feedback_force_compared);
  EXPECT_TRUE(check.ok()) << check.mismatch_detail << check.metrics_detail;
}

// A ScriptedDevice that logs every force it is told to render (into room
// reserved up front: the haptic thread never allocates).
class ForceLogDevice final : public haptics::Device {
 public:
  ForceLogDevice(haptics::Script script, double dt, std::size_t room) : inner_(std::move(script), dt) {
    forces.reserve(room);
  }
  const haptics::DeviceSpec& spec() const noexcept override { return inner_.spec(); }
  void open() override { inner_.open(); }
  void close() noexcept override { inner_.close(); }
  void calibrate() override { inner_.calibrate(); }
  bool read(haptics::DeviceInput& in) noexcept override { return inner_.read(in); }
  void write(const haptics::DeviceForce& f) noexcept override {
    inner_.write(f);
    if (forces.size() < forces.capacity()) forces.push_back(inner_.last_force().axial_force_n);
    write_count.fetch_add(1, std::memory_order_release);
  }
  void enable_forces(bool on) noexcept override {
    inner_.enable_forces(on);
    forces_enabled = on;
  }
  haptics::DeviceStatus status() const noexcept override { return inner_.status(); }
  std::vector<double> forces;  // axial force of every write, in order
  std::atomic<std::size_t> write_count{0};  // writes so far (readable from another thread)
  bool forces_enabled = false;

 private:
  haptics::ScriptedDevice inner_;
};

// The session thread stalls (on_progress runs on it: the test blocks it there
// once 200 samples are recorded, until the device has taken ring capacity +
// 400 more writes) while a real-time device session runs with a 128-record
// ring: the haptic thread overflows the ring, ends the session and commands
// zero force from then on, while the session thread is still stuck; once it
// goes on, the session ends `failed` with a message naming the overflow,
// everything before it is recorded, and the device is left at zero force with
// forces disabled. Nothing here depends on timing: the stall lasts until the
// writes it waits for have happened.
TEST(Session, StalledRecorderOverflowsTheRingAndFailsTheSessionAtZeroForce) {
  const ScenarioModel& sm = small_scenario_model();
  TempDir dir("overflow");
  SessionDatabase db(dir.file("s.sqlite"));
  ForceLogDevice device(script(), sm.model->params.dt, 100000);
  constexpr std::size_t kRing = 128;
  bool stalled = false, stall_timed_out = false;
  std::size_t writes_at_stall = 0;
  SessionConfig cfg;
  cfg.mode = SessionMode::Realtime;
  cfg.device = &device;
  cfg.db = &db;
  cfg.max_time_s = 20.0;
  cfg.loop.realtime = false;
  cfg.force_limits.max_force_n = 0.5;
  cfg.ring_capacity = kRing;
  cfg.on_progress = [&](const SessionProgress& p) {
    if (stalled || p.samples < 200) return;
    stalled = true;
    // Every sample popped so far was written first: from here at most kRing
    // records fit before the push that overflows.
    writes_at_stall = device.write_count.load(std::memory_order_acquire);
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (device.write_count.load(std::memory_order_acquire) < writes_at_stall + kRing + 400) {
      if (std::chrono::steady_clock::now() > give_up) {
        stall_timed_out = true;  // the loop stopped writing: reported below
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  };
  const SessionResult r = run_session(sm, cfg);
  ASSERT_TRUE(stalled) << "the session never recorded 200 samples";
  EXPECT_FALSE(stall_timed_out) << "the loop did not keep writing while the session thread stalled";

  EXPECT_EQ(r.status, SessionStatus::Failed);
  EXPECT_EQ(r.reason, StopReason::RingOverflow);
  EXPECT_EQ(r.ring_dropped, 1u);
  EXPECT_NE(r.message.find("sample ring overflow (the session thread fell behind): 1 sample(s) dropped after step " +
                           std::to_string(r.steps)),
            std::string::npos)
      << r.message;
  ASSERT_GE(r.steps, 200);
  // It ended at the stall: no more than the ring held after the stall began.
  EXPECT_LE(static_cast<std::size_t>(r.steps), writes_at_stall + kRing + 1);
  // The record holds every step before the overflow, and says why it ends.
  const SessionInfo info = db.session(r.session_id);
  EXPECT_EQ(info.status, SessionStatus::Failed);
  EXPECT_EQ(info.message, r.message);
  EXPECT_FALSE(info.has_final_digest);
  EXPECT_EQ(info.samples, r.steps);
  // The events stored are those of the recorded samples (none of the dropped one).
  const std::vector<Sample> stored = db.load_samples(r.session_id);
  ASSERT_EQ(stored.size(), static_cast<std::size_t>(r.steps));
  expect_events_equal(db.load_events(r.session_id), detect_events(stored, session_metric_params(sm, 0)));
  expect_events_equal(r.events, detect_events(stored, session_metric_params(sm, 0)));
  // Zero force from the overflow on (force safety's slew brings the last
  // command to zero within 5 steps: 0.5 N at 100 N/s), on every tick of the
  // stall, and at the end.
  const std::size_t from = static_cast<std::size_t>(r.steps) + 10;
  ASSERT_GT(device.forces.size(), from + 100) << "the loop did not keep writing while the session thread stalled";
  for (std::size_t i = from; i < device.forces.size(); ++i) ASSERT_EQ(device.forces[i], 0.0) << "write " << i;
  EXPECT_FALSE(device.forces_enabled);
}

TEST(Session, UdpDeviceSessionEndToEnd) {
  // A bridge plays the script over loopback UDP at 1 kHz while a real-time
  // device session runs on a UdpDevice: every recorded input is one the bridge
  // sent, in order; the bridge receives force commands within the limit; the
  // record replays (feedback force excepted: it is a live device's).
  const ScenarioModel& sm = small_scenario_model();
  TempDir dir("udp");
  SessionDatabase db(dir.file("s.sqlite"));
  haptics::UdpDeviceConfig uc;
  uc.port = 0;  // an ephemeral port: the session opens the device, the bridge starts once it knows the port
  haptics::UdpDevice device(haptics::coaxial_device_spec(), uc);
  std::atomic<bool> stop_bridge{false};
  haptics::ScriptBridgeStats bridge_stats;
  std::vector<haptics::DeviceInput> sent;
  std::uint16_t port = 0;
  std::thread bridge;
  auto bridge_main = [&] {
    haptics::ScriptBridge b(script(), 1e-3, "127.0.0.1", port);
    sent.reserve(b.count());
    auto next = std::chrono::steady_clock::now();
    haptics::udp_protocol::Packet force;
    while (!stop_bridge.load() && !b.done()) {
      sent.push_back(b.sample(b.next_sample()));
      b.send_next(static_cast<std::uint64_t>(b.next_sample()) * 1'000'000u);
      b.poll_force(force);
      next += std::chrono::milliseconds(1);
      std::this_thread::sleep_until(next);
    }
    for (int i = 0; i < 20; ++i) {
      b.poll_force(force);
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    bridge_stats = b.stats();
  };
  SessionConfig cfg;
  cfg.on_device_open = [&](haptics::Device& d) {
    port = static_cast<haptics::UdpDevice&>(d).bound_port();
    bridge = std::thread(bridge_main);
  };
  cfg.mode = SessionMode::Realtime;
  cfg.device = &device;
  cfg.db = &db;
  cfg.max_time_s = 0.5;
  cfg.loop.realtime = false;
  cfg.force_limits.max_force_n = 0.5;
  cfg.input_detail = "udp";
  const SessionResult r = run_session(sm, cfg);
  stop_bridge.store(true);
  ASSERT_TRUE(bridge.joinable()) << "on_device_open was not called";
  bridge.join();
  EXPECT_NE(port, 0);
  EXPECT_EQ(r.status, SessionStatus::Complete);
  ASSERT_EQ(r.steps, 500);
  // Each recorded insertion is the held last sample or a newer one the bridge sent.
  std::size_t k = 0;
  for (std::size_t i = 0; i < r.samples.size(); ++i) {
    const double x = r.samples[i].insertion;
    if (x == 0.0 && k == 0) continue;  // before the first packet (and the script's first pose)
    while (k < sent.size() && sent[k].insertion_m != x) ++k;
    ASSERT_LT(k, sent.size()) << "step " << i << ": insertion " << x << " was never sent (or out of order)";
  }
  EXPECT_GT(bridge_stats.forces_received, 0u);
  EXPECT_LE(std::abs(bridge_stats.last_force.force.axial_force_n), 0.5 + 1e-12);
  const SessionInfo info = db.session(r.session_id);
  const ReplayCheck check = replay_recorded(sm, info, db.load_samples(r.session_id), db.load_metrics(r.session_id));
  EXPECT_FALSE(check.feedback_force_compared);
  EXPECT_TRUE(check.ok()) << check.mismatch_detail << check.metrics_detail;
}

TEST(Session, RejectsBadConfigurations) {
  const ScenarioModel& sm = small_scenario_model();
  ScriptController controller(script());
  haptics::ScriptedDevice device(script(), 1e-3);
  SessionConfig none;
  EXPECT_THROW(run_session(sm, none), InputError);
  SessionConfig both;
  both.controller = &controller;
  both.device = &device;
  EXPECT_THROW(run_session(sm, both), InputError);
  SessionConfig fast_device;
  fast_device.device = &device;
  EXPECT_THROW(run_session(sm, fast_device), InputError);
  SessionConfig bad_target;
  bad_target.controller = &controller;
  bad_target.target_index = 5;
  EXPECT_THROW(run_session(sm, bad_target), InputError);
  SessionConfig big_ring;
  big_ring.controller = &controller;
  big_ring.ring_capacity = kSessionRingCapacity + 1;
  EXPECT_THROW(run_session(sm, big_ring), InputError);
  EXPECT_THROW(ScriptController(haptics::parse_script("0 1 2 3", haptics::DeviceKind::Stylus3Dof, "s")), InputError);
}

// Issue 6 acceptance, end to end: a forked child runs a recording session
// (fast, a 60 s script) and is killed with SIGKILL mid-run; the database keeps
// every committed batch, bit-identical to the offline run, with every event of
// those samples (the events stream with the samples: the pedal goes on at 0 s,
// off at 0.2 s, on at 0.3 s, all before the 5th batch), the session is marked
// incomplete on the next open, and what was kept still replays.
TEST(Session, SigkillMidSessionKeepsCommittedBatches) {
  const ScenarioModel& sm = small_scenario_model();
  (void)reference();  // build everything before forking
  TempDir dir("sigkill");
  const std::string path = dir.file("s.sqlite");
  const char* long_script = "0 0 0 1\n0.2 5 0 0\n0.3 7.5 0 1\n2 50 90 1\n60 50 90 0\n";
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(fds[0]);
    try {
      SessionDatabase db(path);
      ScriptController c(haptics::parse_script(long_script, haptics::DeviceKind::Coaxial2Dof, "long"));
      SessionConfig cfg;
      cfg.controller = &c;
      cfg.db = &db;
      cfg.max_time_s = 60.0;
      cfg.on_progress = [fd = fds[1]](const SessionProgress& p) {
        if (write(fd, &p.committed_batches, sizeof p.committed_batches) != sizeof p.committed_batches) _exit(4);
      };
      run_session(sm, cfg);
    } catch (...) {
      _exit(2);
    }
    _exit(3);  // the session ended before it was killed
  }
  close(fds[1]);
  std::int64_t committed = 0;
  while (committed < 5) ASSERT_EQ(read(fds[0], &committed, sizeof committed), static_cast<ssize_t>(sizeof committed));
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "the child ended otherwise: " << status;
  std::int64_t more = 0;
  while (read(fds[0], &more, sizeof more) == static_cast<ssize_t>(sizeof more)) committed = more;
  close(fds[0]);

  SessionDatabase db(path);
  ASSERT_EQ(db.recovered_sessions().size(), 1u);
  const std::int64_t id = db.recovered_sessions()[0];
  const SessionInfo info = db.session(id);
  EXPECT_EQ(info.status, SessionStatus::Incomplete);
  EXPECT_FALSE(info.has_final_digest);
  EXPECT_TRUE(info.ended_utc.empty());
  EXPECT_GE(info.batches, committed);
  const std::vector<Sample> kept = db.load_samples(id);
  ASSERT_EQ(kept.size(), static_cast<std::size_t>(info.batches) * 100u);
  // The same stream the offline run of that script gives.
  ScriptController c(haptics::parse_script(long_script, haptics::DeviceKind::Coaxial2Dof, "long"));
  State st = make_state(*sm.model);
  OfflineOptions o;
  o.max_time_s = static_cast<double>(kept.size()) * sm.model->params.dt;
  o.sample.has_target = true;
  o.sample.target = sm.scenario.targets[0].point;
  const OfflineRun run = run_offline(*sm.model, st, c, o);
  ASSERT_EQ(run.samples.size(), kept.size());
  expect_prefix_bit_equal(kept, run.samples, kept.size());
  const ReplayCheck check = replay_recorded(sm, info, kept, db.load_metrics(id));
  EXPECT_TRUE(check.ok()) << check.mismatch_detail;
  EXPECT_FALSE(check.digest_checked);
  EXPECT_FALSE(check.metrics_checked);

  // The events of the kept samples are all there, exactly detect_events' of
  // the kept stream (none of a sample that was not committed).
  const std::vector<Event> events = db.load_events(id);
  const std::vector<Event> want = detect_events(kept, session_metric_params(sm, 0));
  ASSERT_GE(want.size(), 3u);
  EXPECT_EQ(want[0].kind, EventKind::FluoroscopyOn);
  EXPECT_EQ(want[0].time, 0.0);
  expect_events_equal(events, want);
  bool off_at_02 = false;
  for (const Event& e : events) off_at_02 |= e.kind == EventKind::FluoroscopyOff && std::abs(e.time - 0.2) < 1e-9;
  EXPECT_TRUE(off_at_02) << "the pedal release at 0.2 s (batch 2) was not kept";
  EXPECT_LE(events.back().time, kept.back().time);
}

// Schema version 1 files (before scenario_path, final_digest, …) are migrated
// in place; their sessions read back with no final digest.
TEST(SessionRecorder, MigratesVersion1Databases) {
  TempDir dir("migrate");
  const std::string path = dir.file("v1.sqlite");
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &h), SQLITE_OK);
  const char* v1 = R"sql(
    PRAGMA journal_mode = WAL;
    CREATE TABLE trainees (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE, created_utc TEXT NOT NULL);
    CREATE TABLE sessions (id INTEGER PRIMARY KEY, trainee_id INTEGER REFERENCES trainees(id),
      scenario_id TEXT NOT NULL, scenario_digest TEXT NOT NULL, seed INTEGER NOT NULL, input_source TEXT NOT NULL,
      sample_period_s REAL NOT NULL, started_utc TEXT NOT NULL, ended_utc TEXT,
      status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'incomplete', 'failed')),
      writer_host TEXT NOT NULL, writer_pid INTEGER NOT NULL, writer_start INTEGER NOT NULL);
    INSERT INTO sessions VALUES (1, NULL, 'old', '00000000000000ff', 1, 'script', 0.001, '2026-01-01T00:00:00Z',
      '2026-01-01T00:01:00Z', 'complete', 'h', 1, 1);
    PRAGMA user_version = 1;)sql";
  ASSERT_EQ(sqlite3_exec(h, v1, nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(h);
  sqlite3_close(h);

  SessionDatabase db(path);
  const SessionInfo old = db.session(1);
  EXPECT_EQ(old.scenario_id, "old");
  EXPECT_EQ(old.scenario_digest, 0xffu);
  EXPECT_FALSE(old.has_final_digest);
  EXPECT_EQ(old.scenario_path, "");
  // New sessions use the new columns.
  SessionStart start;
  start.scenario_id = "new";
  start.scenario_path = "scenarios/x.yaml";
  start.input_detail = "port 5000";
  start.target_index = 1;
  std::int64_t id = 0;
  {
    SessionWriter w(db, start);
    id = w.session_id();
    SessionEnd end;
    end.status = SessionStatus::Complete;
    end.has_final_digest = true;
    end.final_digest = 0xfedcba9876543210ull;
    end.message = "done";
    w.finish(end);
  }
  const SessionInfo fresh = db.session(id);
  EXPECT_EQ(fresh.scenario_path, "scenarios/x.yaml");
  EXPECT_EQ(fresh.input_detail, "port 5000");
  EXPECT_EQ(fresh.target_index, 1);
  EXPECT_TRUE(fresh.has_final_digest);
  EXPECT_EQ(fresh.final_digest, 0xfedcba9876543210ull);
  EXPECT_EQ(fresh.message, "done");
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db.handle(), "PRAGMA user_version", -1, &s, nullptr);
  ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(s, 0), kRecorderSchemaVersion);
  sqlite3_finalize(s);
}

}  // namespace
