// The script bridge (haptics/udp_bridge.h, the sending logic of
// endo_udp_bridge) end to end over 127.0.0.1: the bytes on the wire follow
// docs/udp-device-protocol.md (layout, sequence numbers, CRC-64/ECMA-182),
// every sample reaches a UdpDevice bit for bit, and the device's force
// commands come back. Single-threaded, lock-step (each datagram is waited
// for), so nothing depends on timing.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <thread>

#include "engine/error.h"
#include "haptics/udp_bridge.h"
#include "haptics/udp_device.h"

namespace eh = endo::haptics;
namespace up = endo::haptics::udp_protocol;

namespace {

constexpr double kT = 1e-3;
const char* kScript = "0 0 0\n0.2 20 90\n0.3 25 -45\n";

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

std::uint64_t le64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
double le_f64(const std::uint8_t* p) {
  const std::uint64_t u = le64(p);
  double d;
  std::memcpy(&d, &u, sizeof d);
  return d;
}

// A plain UDP socket on 127.0.0.1:ephemeral that captures raw datagrams.
class Capture {
 public:
  Capture() {
    fd_ = ::socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    ok_ = fd_ >= 0 && ::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    socklen_t len = sizeof a;
    ok_ = ok_ && ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len) == 0;
    port_ = ntohs(a.sin_port);
  }
  ~Capture() {
    if (fd_ >= 0) ::close(fd_);
  }
  bool ok() const { return ok_; }
  std::uint16_t port() const { return port_; }
  // Next datagram (waits up to 2 s); its size, or −1.
  long next(std::uint8_t* buf, std::size_t cap) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, 2000) != 1) return -1;
    return static_cast<long>(::recv(fd_, buf, cap, 0));
  }

 private:
  int fd_ = -1;
  bool ok_ = false;
  std::uint16_t port_ = 0;
};

TEST(ScriptBridge, BytesOnTheWireFollowTheProtocol) {
  Capture cap;
  ASSERT_TRUE(cap.ok());
  const eh::Script script = eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "bridge.script");
  eh::ScriptBridge bridge(script, kT, "127.0.0.1", cap.port());
  ASSERT_EQ(bridge.count(), 301u);  // t = 0, 1 ms, …, 0.3 s
  std::uint64_t n = 0;
  while (bridge.send_next(1000 + 7 * n)) {
    std::uint8_t buf[256];
    ASSERT_EQ(cap.next(buf, sizeof buf), 80) << n;
    // Header: magic "ENDH", version 1, type 1 (InputSample), sequence n, timestamp.
    ASSERT_EQ(std::memcmp(buf, "ENDH", 4), 0);
    ASSERT_EQ(buf[4] | (buf[5] << 8), 1);
    ASSERT_EQ(buf[6] | (buf[7] << 8), 1);
    ASSERT_EQ(le64(buf + 8), n);
    ASSERT_EQ(le64(buf + 16), 1000 + 7 * n);
    // Payload: the script's pose at n·T, SI; stylus fields zero; kind 1; reserved 0.
    const eh::DeviceInput want = eh::sample_script(script, static_cast<double>(n) * kT);
    ASSERT_TRUE(same_bits(le_f64(buf + 24), want.insertion_m)) << n;
    ASSERT_TRUE(same_bits(le_f64(buf + 32), want.rotation_rad)) << n;
    for (int off = 40; off < 68; ++off) ASSERT_EQ(buf[off], 0) << off;
    ASSERT_EQ(buf[68], 1);
    ASSERT_EQ(buf[69] | buf[70] | buf[71], 0);
    // CRC-64/ECMA-182 of bytes 0–71, little-endian at 72.
    ASSERT_EQ(le64(buf + 72), eh::crc64_ecma182(buf, 72)) << n;
    up::Packet pk;
    ASSERT_EQ(up::decode(buf, 80, pk), up::Decode::Ok);
    buf[30] ^= 0x10;  // one flipped bit in the payload
    ASSERT_EQ(up::decode(buf, 80, pk), up::Decode::BadChecksum);
    ++n;
  }
  EXPECT_EQ(n, 301u);
  EXPECT_TRUE(bridge.done());
  EXPECT_FALSE(bridge.send_next(0));  // played once
  EXPECT_EQ(bridge.stats().sent, 301u);
  EXPECT_EQ(bridge.stats().send_failures, 0u);
  // The last sample is the final key: 25 mm, −45°.
  EXPECT_DOUBLE_EQ(bridge.sample(300).insertion_m, 0.025);
  EXPECT_NEAR(bridge.sample(300).rotation_rad, -0.25 * 3.14159265358979323846, 1e-15);
}

TEST(ScriptBridge, PlaysToAUdpDeviceAndReceivesItsForces) {
  const eh::Script script = eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "bridge.script");
  eh::UdpDevice dev(eh::coaxial_device_spec(), eh::UdpDeviceConfig{});
  dev.open();
  eh::ScriptBridge bridge(script, kT, "127.0.0.1", dev.bound_port());
  std::uint64_t last_force_seq = 0;
  for (std::uint64_t n = 0; n < bridge.count(); ++n) {
    // Forces are off for the first 10 samples: the commands say so and carry zero.
    dev.enable_forces(n >= 10);
    ASSERT_TRUE(bridge.send_next(n * 1'000'000));
    ASSERT_TRUE(dev.wait_readable(2000)) << n;
    eh::DeviceInput in;
    ASSERT_TRUE(dev.read(in)) << n;
    ASSERT_EQ(in.sequence, n);
    const eh::DeviceInput want = bridge.sample(n);
    ASSERT_TRUE(same_bits(in.insertion_m, want.insertion_m)) << n;
    ASSERT_TRUE(same_bits(in.rotation_rad, want.rotation_rad)) << n;
    EXPECT_EQ(dev.last_timestamp_ns(), n * 1'000'000);
    // The simulator answers with a force derived from the sample.
    eh::DeviceForce f;
    f.axial_force_n = -100.0 * in.insertion_m;
    f.torque_nm = -1e-3 * in.rotation_rad;
    dev.write(f);
    up::Packet got;
    bool have = false;
    for (int tries = 0; tries < 2000 && !have; ++tries) {
      have = bridge.poll_force(got);
      if (!have) std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    ASSERT_TRUE(have) << "no force command for sample " << n;
    ASSERT_EQ(got.type, up::PacketType::ForceCommand);
    if (n > 0) {
      ASSERT_EQ(got.sequence, last_force_seq + 1) << n;  // one command per write, none lost
    }
    last_force_seq = got.sequence;
    if (n < 10) {
      ASSERT_EQ(got.flags & up::kForcesEnabled, 0u);
      ASSERT_EQ(got.force.axial_force_n, 0.0);
      ASSERT_EQ(got.force.torque_nm, 0.0);
    } else {
      ASSERT_EQ(got.flags & up::kForcesEnabled, up::kForcesEnabled);
      ASSERT_TRUE(same_bits(got.force.axial_force_n, f.axial_force_n)) << n;
      ASSERT_TRUE(same_bits(got.force.torque_nm, f.torque_nm)) << n;
    }
  }
  EXPECT_EQ(bridge.stats().sent, 301u);
  EXPECT_EQ(bridge.stats().forces_received, 301u);
  EXPECT_EQ(dev.status().samples, 301u);
  EXPECT_EQ(dev.corrupt() + dev.stale(), 0u);
  EXPECT_NEAR(bridge.stats().last_force.force.axial_force_n, -2.5, 1e-12);  // −100 N/m × 25 mm
}

TEST(ScriptBridge, BadPeriodOrEmptyScriptIsAnInputError) {
  const eh::Script script = eh::parse_script(kScript, eh::DeviceKind::Coaxial2Dof, "bridge.script");
  EXPECT_THROW(eh::ScriptBridge(script, 0.0, "127.0.0.1", 9), endo::InputError);
  EXPECT_THROW(eh::ScriptBridge(eh::Script{}, kT, "127.0.0.1", 9), endo::InputError);
  EXPECT_THROW(eh::ScriptBridge(script, kT, "not-an-address", 9), endo::InputError);
}

}  // namespace
