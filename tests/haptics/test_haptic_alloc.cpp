// No allocation in the haptic thread after start-up (DESIGN.md "Threads and
// what they share"): a counting global operator new/delete (this file only)
// counts allocations made by the loop thread while it steps a trivial stepper
// through force safety, the triple buffer, the SPSC ring, the command mailbox
// and a scripted device — including an overrun, a NaN fault and a reset.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <limits>
#include <new>
#include <thread>

#include "haptics/loop.h"
#include "haptics/pipeline.h"
#include "haptics/scripted_device.h"

namespace {
std::atomic<std::uint64_t> g_loop_thread_allocations{0};
thread_local bool t_counting = false;
}  // namespace

void* operator new(std::size_t n) {
  if (t_counting) g_loop_thread_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  if (t_counting) g_loop_thread_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  if (t_counting) g_loop_thread_allocations.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  if (t_counting) g_loop_thread_allocations.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(n ? n : 1);
}
// The replacements pair malloc with free; GCC's -Wmismatched-new-delete sees
// free() inlined against operator new's result and does not know that.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace eh = endo::haptics;

namespace {

// A spring towards 5 mm insertion; on one step a NaN, on another a 5 ms stall.
class TrivialStepper final : public eh::Stepper {
 public:
  explicit TrivialStepper(eh::ManualClock& clock) : clock_(clock) {}
  std::atomic<bool> waiting{false};  // step 1000 has reached the gate (its mailbox drain is done)
  std::atomic<bool> gate{false};     // opened once the test thread has posted a command
  eh::HapticOutput step(const eh::HapticInput& in) noexcept override {
    eh::HapticOutput out;
    out.force.axial_force_n = -500.0 * (in.device.insertion_m - 0.005);
    out.force.torque_nm = -0.001 * in.device.rotation_rad;
    if (in.step == 300) out.force.axial_force_n = std::numeric_limits<double>::quiet_NaN();
    if (in.step == 700) clock_.advance(5'000'000);
    if (in.step == 1000) {
      waiting.store(true, std::memory_order_release);
      while (!gate.load(std::memory_order_acquire)) std::this_thread::yield();
    }
    clock_.advance(50'000);
    return out;
  }

 private:
  eh::ManualClock& clock_;
};

// Turns counting on in the loop thread once start-up is over (first tick).
class CountingTick final : public eh::Tickable {
 public:
  explicit CountingTick(eh::Tickable& inner) : inner_(inner) {}
  void tick(const eh::TickInfo& info) noexcept override {
    t_counting = true;
    inner_.tick(info);
    ++ticks;
  }
  std::atomic<std::uint64_t> ticks{0};

 private:
  eh::Tickable& inner_;
};

class AllocatingTick final : public eh::Tickable {
 public:
  void tick(const eh::TickInfo&) noexcept override {
    t_counting = true;
    void* volatile p = ::operator new(sizeof(int));
    ::operator delete(p);
  }
};

}  // namespace

TEST(HapticAllocation, CounterSeesAllocationsInTheLoopThread) {
  // Negative control: a tick that allocates is counted, so the zero below means something.
  const std::uint64_t before = g_loop_thread_allocations.load();
  eh::ManualClock clock;
  AllocatingTick t;
  eh::LoopConfig c;
  c.realtime = false;
  c.max_steps = 100;
  eh::FixedRateLoop<eh::ManualClock> loop(t, clock, c);
  loop.start();
  while (loop.running()) std::this_thread::yield();
  loop.stop();
  EXPECT_EQ(g_loop_thread_allocations.load() - before, 100u);
}

TEST(HapticAllocation, NoAllocationDuringTwoThousandSteps) {
  eh::ManualClock clock;
  eh::ScriptedDevice device(
      eh::parse_script("0 0 0\n0.5 10 45\n1.0 2 -30\n2.5 12 0\n", eh::DeviceKind::Coaxial2Dof, "alloc.script"), 1e-3);
  device.open();
  TrivialStepper stepper(clock);
  eh::ForceLimits lim;
  lim.max_force_n = 2.0;
  lim.ramp_in_s = 0.1;
  lim.max_period_error_s = 0.004;  // the 5 ms stall trips the watchdog too
  eh::ForceSafety safety(device.spec(), lim, 1e-3);
  eh::TripleBuffer<eh::HapticSample> snapshots;
  auto ring = std::make_unique<eh::SampleRing>();
  eh::CommandMailbox commands;
  commands.try_push({eh::CommandKind::EngageForces});
  eh::HapticPipeline pipeline(device, stepper, safety, snapshots, *ring, commands);
  CountingTick counting(pipeline);
  eh::LoopConfig c;
  c.realtime = false;
  c.max_steps = 2000;
  eh::FixedRateLoop<eh::ManualClock> loop(counting, clock, c);

  const std::uint64_t before = g_loop_thread_allocations.load();
  loop.start();
  // Meanwhile this thread consumes samples and snapshots and posts commands.
  std::uint64_t samples = 0, nan_faults = 0, overruns = 0, latched_after_reset = 0;
  bool reset_sent = false;
  eh::HapticSample s;
  while (loop.running() || !ring->empty()) {
    while (ring->try_pop(s)) {
      ++samples;
      if (s.safety_faults & eh::kFaultNonFinite) {
        ++nan_faults;
        if (s.step > 1000) ++latched_after_reset;
      }
      if (s.overrun) ++overruns;
    }
    if (!reset_sent && stepper.waiting.load(std::memory_order_acquire)) {
      reset_sent = commands.try_push({eh::CommandKind::ResetFaults});  // drained at the start of step 1001
      stepper.gate.store(true, std::memory_order_release);
    }
    snapshots.update();
    std::this_thread::yield();
  }
  loop.stop();
  while (ring->try_pop(s)) ++samples;

  EXPECT_EQ(counting.ticks.load(), 2000u);
  EXPECT_EQ(g_loop_thread_allocations.load() - before, 0u);
  // The run went through the paths it claims to cover.
  EXPECT_EQ(loop.report().overruns, 1u);
  EXPECT_EQ(ring->dropped(), 0u);
  EXPECT_EQ(overruns, 1u);
  EXPECT_EQ(nan_faults, 701u);            // latched from step 300 through step 1000
  EXPECT_EQ(latched_after_reset, 0u);     // the reset arrived through the mailbox at step 1001
  EXPECT_EQ(samples + ring->dropped(), 2000u);
  EXPECT_EQ(snapshots.published(), 2000u);
}
