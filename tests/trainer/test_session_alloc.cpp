// The haptic thread of a running session allocates nothing (DESIGN.md
// "Threads and what they share": nothing the haptic thread touches
// allocates). The publisher hook reads the haptic thread's own operator new
// count at two steps; between them it stepped, detected the events, pushed
// into the ring and published, while the session thread drained the ring,
// committed batches to SQLite and grew the stream's storage (samples,
// events, the metrics' contact forces: the session thread may allocate; its
// memory grows with the session, not with its time limit). Both counts must
// be equal: no operator new in the haptic thread while the session runs.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "../allocation_counter.h"
#include "test_session_model.h"
#include "haptics/scripted_device.h"
#include "trainer/session.h"

namespace {

using namespace endo;
using namespace endo::trainer;
using endo::test_support::heap_allocations_this_thread;

class CountAt final : public SnapshotPublisher {
 public:
  CountAt(std::uint64_t first, std::uint64_t last) : first_(first), last_(last) {}
  void publish(const StepView& v) noexcept override {
    if (v.step == first_) at_first = heap_allocations_this_thread();
    if (v.step == last_) at_last = heap_allocations_this_thread();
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
    EXPECT_EQ(counter.at_last - counter.at_first, 0) << "operator new calls in the haptic thread while the session ran";
    EXPECT_GE(db.session(r.session_id).batches, static_cast<std::int64_t>((last - first) / 100));
  }
  for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(path + s);
}

TEST(SessionAlloc, FastSessionAllocatesNothingWhileRunning) { check(SessionMode::Fast, 2.5, 100, 2400, "fast"); }

TEST(SessionAlloc, RealtimeSessionAllocatesNothingWhileRunning) {
  check(SessionMode::Realtime, 0.4, 50, 350, "realtime");
}

// The memory a session takes grows with what it records, not with its time
// limit: the same 3 s script under a 6 s and a 600 s limit asks operator new
// for the same bytes (a reserve for the limit would be 600 000 samples,
// 57.6 MB), and well under the 3 s stream's own size many times over.
long long session_bytes(double max_time_s, bool keep_samples) {
  const ScenarioModel sm = small();
  ScriptController c(haptics::parse_script("0 0 0 1\n1 25 90 3\n3 50 0 0\n", haptics::DeviceKind::Coaxial2Dof, "s"));
  SessionConfig cfg;
  cfg.controller = &c;
  cfg.max_time_s = max_time_s;
  cfg.keep_samples = keep_samples;
  const long long before = endo::test_support::heap_allocated_bytes();
  const SessionResult r = run_session(sm, cfg);
  const long long bytes = endo::test_support::heap_allocated_bytes() - before;
  EXPECT_EQ(r.reason, StopReason::ControllerFinished);
  EXPECT_EQ(r.steps, 3002);
  return bytes;
}

TEST(SessionAlloc, MemoryDoesNotGrowWithTheTimeLimit) {
  const long long kept6 = session_bytes(6.0, true), kept600 = session_bytes(600.0, true);
  const long long bare6 = session_bytes(6.0, false), bare600 = session_bytes(600.0, false);
  EXPECT_EQ(kept600, kept6);
  EXPECT_EQ(bare600, bare6);
  const long long stream = 3002LL * static_cast<long long>(sizeof(Sample));
  std::printf("operator new bytes of a 3 s session: %lld (samples kept), %lld (not kept); the stream %lld\n", kept600,
              bare600, stream);
  // The ring (its records), and 1 MB for the state, the events and the metrics.
  const long long ring = static_cast<long long>(kSessionRingCapacity * sizeof(StepRecord));
  EXPECT_GT(bare600, ring);
  EXPECT_LT(bare600, ring + (1LL << 20)) << "the ring, state, events and metrics only";
  EXPECT_LT(kept600 - bare600, 3 * stream) << "the kept samples: a growing vector";
  EXPECT_GT(kept600 - bare600, stream);
}

// The per-thread count sees this thread's operator new and not another's.
TEST(SessionAlloc, TheHapticCountIsPerThread) {
  long other_own = -1, other_before = 0;
  std::thread t([&] {
    other_before = heap_allocations_this_thread();
    volatile std::size_t n = 8;
    std::vector<int> v(n, 1);
    other_own = heap_allocations_this_thread() - other_before + (v[n - 1] - 1);
  });
  const long mine = heap_allocations_this_thread();
  t.join();
  EXPECT_EQ(other_own, 1);
  EXPECT_EQ(heap_allocations_this_thread(), mine);  // the other thread's allocation is not ours
}

}  // namespace
