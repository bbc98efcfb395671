// A running session allocates nothing (DESIGN.md "Threads and what they
// share": nothing the haptic thread touches allocates). The publisher hook
// reads the process-wide operator new count from inside the haptic thread at
// two steps; between them the haptic thread stepped, pushed into the ring and
// published, and the session thread drained the ring and committed batches
// to SQLite (which allocates through malloc, not operator new). Both counts
// must be equal: no operator new in either thread while the session runs.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "../allocation_counter.h"
#include "test_session_model.h"
#include "haptics/scripted_device.h"
#include "trainer/session.h"

namespace {

using namespace endo;
using namespace endo::trainer;
using endo::test_support::heap_allocations;

class CountAt final : public SnapshotPublisher {
 public:
  CountAt(std::uint64_t first, std::uint64_t last) : first_(first), last_(last) {}
  void publish(const StepView& v) noexcept override {
    if (v.step == first_) at_first = heap_allocations();
    if (v.step == last_) at_last = heap_allocations();
  }
  long at_first = -1, at_last = -1;

 private:
  std::uint64_t first_, last_;
};

ScenarioModel small() {
  ScenarioModel m;
  m.model = std::shared_ptr<const Model>(&session_testing::renal_model(), [](const Model*) {});
  m.scenario.id = "alloc";
  m.scenario.limits.time = 20.0;
  return m;
}

std::string db_path(const char* tag) {
  const auto p = std::filesystem::temp_directory_path() / (std::string("endo_session_alloc_") + tag + "_" + std::to_string(getpid()) + ".sqlite");
  for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(p.string() + s);
  return p.string();
}

void check(SessionMode mode, double seconds, std::uint64_t first, std::uint64_t last, const char* tag) {
  const ScenarioModel sm = small();
  const std::string path = db_path(tag);
  {
    SessionDatabase db(path);
    ScriptController c(haptics::parse_script("0 0 0 1\n1 25 90 3\n3 50 0 0\n", haptics::DeviceKind::Coaxial2Dof, "s"));
    CountAt counter(first, last);
    SessionConfig cfg;
    cfg.mode = mode;
    cfg.controller = &c;
    cfg.db = &db;
    cfg.max_time_s = seconds;
    cfg.loop.realtime = false;
    cfg.publisher = &counter;
    const SessionResult r = run_session(sm, cfg);
    ASSERT_EQ(r.status, SessionStatus::Complete);
    ASSERT_GT(r.steps, static_cast<std::int64_t>(last));
    ASSERT_GE(counter.at_first, 0);
    EXPECT_EQ(counter.at_last - counter.at_first, 0) << "operator new calls while the session ran";
    EXPECT_GE(db.session(r.session_id).batches, static_cast<std::int64_t>((last - first) / 100));
  }
  for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(path + s);
}

TEST(SessionAlloc, FastSessionAllocatesNothingWhileRunning) { check(SessionMode::Fast, 2.5, 100, 2400, "fast"); }

TEST(SessionAlloc, RealtimeSessionAllocatesNothingWhileRunning) {
  check(SessionMode::Realtime, 0.4, 50, 350, "realtime");
}

}  // namespace
