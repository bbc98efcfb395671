// UDP network device over 127.0.0.1: newest-sample selection, stale /
// out-of-order / corrupt packets dropped and counted, timeout -> fault and
// re-synchronisation; and the bridge end to end: a sender thread plays a
// script over UDP to a UdpDevice driven by the real haptic loop and pipeline,
// receiving force commands back.
//
// Assertions are on content and ordering, never on timing: waits are bounded
// polls (seconds), so a loaded machine makes the test slower, not flaky.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <memory>
#include <cmath>
#include <cstring>
#include <thread>
#include <vector>

#include "engine/error.h"
#include "haptics/loop.h"
#include "haptics/pipeline.h"
#include "haptics/scripted_device.h"
#include "haptics/udp_device.h"

namespace eh = endo::haptics;

namespace {

// Reads until the device's newest sequence is `seq` (bounded wait).
bool read_until_sequence(eh::UdpDevice& dev, std::uint64_t seq, eh::DeviceInput& in) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (std::chrono::steady_clock::now() < end) {
    if (dev.read(in) && dev.last_sequence() == seq) return true;
    dev.wait_readable(100);
  }
  return false;
}

eh::DeviceInput pose(double insertion, double rotation) {
  eh::DeviceInput p;
  p.insertion_m = insertion;
  p.rotation_rad = rotation;
  return p;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace

TEST(UdpDevice, NewestWinsStaleAndCorruptAreDropped) {
  eh::UdpDeviceConfig cfg;
  cfg.timeout_reads = 1'000'000;
  eh::UdpDevice dev(eh::coaxial_device_spec(), cfg);
  dev.open();
  ASSERT_NE(dev.bound_port(), 0);
  eh::UdpBridgeEndpoint bridge("127.0.0.1", dev.bound_port());
  eh::DeviceInput in;
  EXPECT_FALSE(dev.read(in));  // nothing sent yet

  for (int s = 0; s < 3; ++s) ASSERT_TRUE(bridge.send_input(pose(0.001 * s, 0.1 * s), eh::DeviceKind::Coaxial2Dof, 100 + s));
  ASSERT_TRUE(read_until_sequence(dev, 2, in));
  EXPECT_EQ(in.insertion_m, 0.002);
  EXPECT_EQ(in.rotation_rad, 0.2);
  EXPECT_EQ(in.sequence, 2u);
  EXPECT_EQ(dev.last_timestamp_ns(), 102u);
  EXPECT_EQ(dev.status().samples + dev.superseded(), 3u);  // each packet became the sample or was superseded
  EXPECT_EQ(dev.stale(), 0u);

  // Out of order: an old sequence number after a newer one is dropped.
  bridge.set_next_sequence(1);
  ASSERT_TRUE(bridge.send_input(pose(9.0, 9.0), eh::DeviceKind::Coaxial2Dof, 0));
  bridge.set_next_sequence(3);
  ASSERT_TRUE(bridge.send_input(pose(0.003, 0.3), eh::DeviceKind::Coaxial2Dof, 103));
  ASSERT_TRUE(read_until_sequence(dev, 3, in));
  EXPECT_EQ(dev.stale(), 1u);
  EXPECT_EQ(in.insertion_m, 0.003);

  // Corrupt (one flipped bit), truncated, and wrong-kind packets.
  eh::udp_protocol::Packet pk;
  pk.sequence = 10;
  pk.input = pose(5.0, 5.0);
  auto bytes = eh::udp_protocol::encode(pk);
  bytes[30] ^= 0x10;
  ASSERT_TRUE(bridge.send_raw(bytes.data(), bytes.size()));
  ASSERT_TRUE(bridge.send_raw(bytes.data(), 40));
  pk.kind = eh::DeviceKind::Stylus3Dof;
  const auto stylus = eh::udp_protocol::encode(pk);
  ASSERT_TRUE(bridge.send_raw(stylus.data(), stylus.size()));
  bridge.set_next_sequence(4);
  ASSERT_TRUE(bridge.send_input(pose(0.004, 0.4), eh::DeviceKind::Coaxial2Dof, 104));
  ASSERT_TRUE(read_until_sequence(dev, 4, in));
  EXPECT_EQ(dev.corrupt(), 3u);
  EXPECT_EQ(in.insertion_m, 0.004);
  EXPECT_EQ(dev.status().faults, 0u);
}

TEST(UdpDevice, SilenceTimesOutAndARestartedSenderResynchronises) {
  eh::UdpDeviceConfig cfg;
  cfg.timeout_reads = 20;
  eh::UdpDevice dev(eh::coaxial_device_spec(), cfg);
  dev.open();
  eh::UdpBridgeEndpoint bridge("127.0.0.1", dev.bound_port());
  bridge.set_next_sequence(500);
  ASSERT_TRUE(bridge.send_input(pose(0.01, 0.0), eh::DeviceKind::Coaxial2Dof, 1));
  eh::DeviceInput in;
  ASSERT_TRUE(read_until_sequence(dev, 500, in));
  // Nothing more is sent: exactly `timeout_reads` empty reads are tolerated.
  for (int k = 1; k <= 20; ++k) {
    ASSERT_FALSE(dev.read(in));
    ASSERT_EQ(dev.status().faults & eh::kDeviceTimeout, 0u) << k;
    ASSERT_EQ(in.insertion_m, 0.01);  // last sample held
  }
  EXPECT_FALSE(dev.read(in));
  EXPECT_EQ(dev.status().faults & eh::kDeviceTimeout, eh::kDeviceTimeout);
  // The bridge restarts with sequence 0: accepted after the timeout.
  bridge.set_next_sequence(0);
  ASSERT_TRUE(bridge.send_input(pose(0.02, 0.0), eh::DeviceKind::Coaxial2Dof, 2));
  ASSERT_TRUE(read_until_sequence(dev, 0, in));
  EXPECT_EQ(in.insertion_m, 0.02);
  EXPECT_EQ(dev.status().faults, 0u);
  // A device nobody ever talked to also times out.
  eh::UdpDevice mute(eh::coaxial_device_spec(), cfg);
  mute.open();
  for (int k = 0; k <= 20; ++k) mute.read(in);
  EXPECT_EQ(mute.status().faults & eh::kDeviceTimeout, eh::kDeviceTimeout);
}

TEST(UdpDevice, BindFailureIsAnInputError) {
  eh::UdpDeviceConfig cfg;
  cfg.bind_address = "not-an-address";
  eh::UdpDevice dev(eh::coaxial_device_spec(), cfg);
  EXPECT_THROW(dev.open(), endo::InputError);
  eh::UdpDevice a(eh::coaxial_device_spec(), {});
  a.open();
  eh::UdpDeviceConfig same;
  same.port = a.bound_port();
  eh::UdpDevice b(eh::coaxial_device_spec(), same);
  EXPECT_THROW(b.open(), endo::InputError);  // port in use
}

namespace {

// A virtual wall at 10 mm insertion, 2000 N/m (below the 1 kHz bound of
// VERIFICATION.md G): the stepper's force pushes back along the insertion axis.
class WallStepper final : public eh::Stepper {
 public:
  eh::HapticOutput step(const eh::HapticInput& in) noexcept override {
    eh::HapticOutput out;
    const double pen = in.device.insertion_m - 0.010;
    out.force.axial_force_n = pen > 0 ? -2000.0 * pen : 0.0;
    return out;
  }
};

}  // namespace

TEST(UdpBridge, ScriptPlayedOverUdpDrivesTheLoopEndToEnd) {
  constexpr int kSamples = 600;  // 0.6 s at 1 kHz
  const eh::Script script =
      eh::parse_script("0 0 0\n0.3 30 90\n0.6 30 90\n", eh::DeviceKind::Coaxial2Dof, "bridge.script");

  eh::UdpDeviceConfig cfg;
  cfg.timeout_reads = 100;
  eh::UdpDevice dev(eh::coaxial_device_spec(), cfg);
  dev.open();
  WallStepper stepper;
  eh::ForceLimits lim;
  lim.max_force_n = 3.0;
  lim.ramp_in_s = 0.05;
  lim.stale_input_s = 0.05;
  lim.max_period_error_s = 0.05;
  eh::ForceSafety safety(dev.spec(), lim, 1e-3);
  eh::TripleBuffer<eh::HapticSample> snapshots;
  auto ring = std::make_unique<eh::SampleRing>();
  eh::CommandMailbox commands;
  ASSERT_TRUE(commands.try_push({eh::CommandKind::EngageForces}));
  eh::HapticPipeline pipeline(dev, stepper, safety, snapshots, *ring, commands);
  eh::MonotonicClock clock;
  eh::LoopConfig lc;
  lc.realtime = false;  // a unit test: no SCHED_FIFO
  eh::FixedRateLoop<eh::MonotonicClock> loop(pipeline, clock, lc);

  // The bridge: plays the script at 1 kHz, collects force commands.
  std::atomic<bool> sender_done{false};
  std::uint64_t forces_received = 0;
  double max_force = 0.0, max_abs_force = 0.0;
  std::thread sender([&] {
    eh::UdpBridgeEndpoint bridge("127.0.0.1", dev.bound_port());
    eh::ScriptedDevice player(script, 1e-3);
    player.open();
    eh::MonotonicClock pace(0);
    std::int64_t next = pace.now_ns();
    eh::DeviceInput in;
    for (int n = 0; n < kSamples; ++n) {
      player.read(in);
      bridge.send_input(in, eh::DeviceKind::Coaxial2Dof, static_cast<std::uint64_t>(pace.now_ns()));
      eh::udp_protocol::Packet f;
      if (bridge.receive_force(f)) {
        ++forces_received;
        max_force = std::max(max_force, std::abs(f.force.axial_force_n));
        max_abs_force = std::max({max_abs_force, std::abs(f.force.torque_nm), std::abs(f.force.force_n[0])});
      }
      next += 1'000'000;
      pace.sleep_until(next);
    }
    sender_done.store(true);
  });

  loop.start();
  std::vector<eh::HapticSample> got;
  got.reserve(40000);
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(15);
  eh::HapticSample s;
  bool timed_out = false;
  while (std::chrono::steady_clock::now() < give_up) {
    while (ring->try_pop(s)) got.push_back(s);
    if (sender_done.load() && !got.empty() && (got.back().device_faults & eh::kDeviceTimeout)) {
      timed_out = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  loop.stop();
  sender.join();
  while (ring->try_pop(s)) got.push_back(s);

  ASSERT_TRUE(timed_out) << "the device never reported the sender's silence";
  // Every sample that arrived is the script's sample for its sequence number,
  // bit for bit, in strictly increasing sequence order; the last one arrived.
  std::uint64_t fresh = 0, last_seq = 0;
  bool any = false;
  for (const auto& x : got) {
    ASSERT_LE(std::abs(x.rendered.axial_force_n), 3.0 * (1 + 1e-12));
    ASSERT_EQ(x.rendered.torque_nm, 0.0);
    if (!x.fresh) continue;
    const eh::DeviceInput want = eh::sample_script(script, static_cast<double>(x.input.sequence) * 1e-3);
    ASSERT_TRUE(same_bits(x.input.insertion_m, want.insertion_m)) << x.input.sequence;
    ASSERT_TRUE(same_bits(x.input.rotation_rad, want.rotation_rad)) << x.input.sequence;
    if (any) {
      ASSERT_GT(x.input.sequence, last_seq);
    }
    last_seq = x.input.sequence;
    any = true;
    ++fresh;
  }
  EXPECT_EQ(last_seq, static_cast<std::uint64_t>(kSamples - 1));
  EXPECT_GT(fresh, 0u);
  EXPECT_EQ(ring->dropped(), 0u);
  // The silence: zero force and the faults reported.
  const auto& end = got.back();
  EXPECT_TRUE(end.safety_faults & eh::kFaultDevice);
  EXPECT_EQ(end.rendered.axial_force_n, 0.0);
  // Force commands came back over UDP, within the clamp; the wall was felt.
  EXPECT_GT(forces_received, 0u);
  EXPECT_LE(max_force, 3.0 * (1 + 1e-12));
  EXPECT_GT(max_force, 0.0);
  EXPECT_EQ(max_abs_force, 0.0);  // no torque, no stylus components on a coaxial device
  EXPECT_EQ(loop.report().steps, got.size());
}
