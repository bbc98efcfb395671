// UDP network device: the simulator side of a small binary protocol that lets
// a bridge process (a vendor SDK's servo loop, a robot controller, a script
// player) drive the simulator and receive its force commands. Protocol:
// docs/udp-device-protocol.md (80-byte packets, little-endian, magic,
// version, type, sequence number, timestamp, payload, CRC-64/ECMA-182).
//
// UdpDevice (simulator side) binds a non-blocking socket and, on every
// read(), drains what is queued (at most kMaxPacketsPerRead datagrams) and
// keeps only the newest valid input sample by sequence number; stale, out-of-order, malformed and corrupt
// packets are dropped and counted. When no fresh sample arrives for
// `timeout_reads` consecutive reads it reports kDeviceTimeout (force safety
// then zeroes the force); after a timeout it re-synchronises on the next valid
// packet whatever its sequence (a restarted bridge). write() sends a force
// command to the address the newest input came from.
//
// UdpBridgeEndpoint is the other side: sends input samples, receives force
// commands (used by the end-to-end test and by any bridge).
#pragma once

#include <netinet/in.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>

#include "haptics/device.h"

namespace endo::haptics {

// CRC-64/ECMA-182: poly 0x42F0E1EBA9EA3693, init 0, no reflection, no final
// xor (the OpenIGTLink header CRC; REFERENCES.md). "123456789" ->
// 0x6C40DF5F0B497347.
std::uint64_t crc64_ecma182(const std::uint8_t* data, std::size_t size, std::uint64_t crc = 0) noexcept;

namespace udp_protocol {
inline constexpr std::uint32_t kMagic = 0x48444E45u;  // bytes "ENDH"
inline constexpr std::uint16_t kVersion = 1;
inline constexpr std::size_t kPacketSize = 80;
inline constexpr std::size_t kCrcOffset = 72;
enum class PacketType : std::uint16_t { InputSample = 1, ForceCommand = 2 };
inline constexpr std::uint32_t kForcesEnabled = 1u;  // ForceCommand flags bit 0

struct Packet {
  PacketType type = PacketType::InputSample;
  std::uint64_t sequence = 0;
  std::uint64_t timestamp_ns = 0;
  DeviceKind kind = DeviceKind::Coaxial2Dof;  // InputSample
  DeviceInput input;                          // InputSample (input.sequence = sequence)
  DeviceForce force;                          // ForceCommand
  std::uint32_t flags = 0;                    // ForceCommand
};

enum class Decode { Ok, BadSize, BadMagic, BadVersion, BadType, BadChecksum };
using Bytes = std::array<std::uint8_t, kPacketSize>;

Bytes encode(const Packet& packet) noexcept;
Decode decode(const std::uint8_t* data, std::size_t size, Packet& out) noexcept;
}  // namespace udp_protocol

// At most this many datagrams are taken from the socket per read().
inline constexpr std::size_t kMaxPacketsPerRead = 256;

struct UdpDeviceConfig {
  std::string bind_address = "127.0.0.1";
  std::uint16_t port = 0;               // 0: an ephemeral port (see bound_port())
  std::uint64_t timeout_reads = 50;     // reads without a fresh sample -> kDeviceTimeout (50 ms at 1 kHz)
};

class UdpDevice final : public Device {
 public:
  UdpDevice(DeviceSpec spec, UdpDeviceConfig config);
  ~UdpDevice() override;
  UdpDevice(const UdpDevice&) = delete;
  UdpDevice& operator=(const UdpDevice&) = delete;

  const DeviceSpec& spec() const noexcept override { return spec_; }
  void open() override;  // InputError when the address cannot be bound
  void close() noexcept override;
  void calibrate() override {}
  bool read(DeviceInput& input) noexcept override;
  void write(const DeviceForce& force) noexcept override;
  void enable_forces(bool enabled) noexcept override { forces_enabled_ = enabled; }
  DeviceStatus status() const noexcept override;

  std::uint16_t bound_port() const noexcept { return bound_port_; }
  // Blocks up to timeout_ms until a packet is queued (poll); for bridges and
  // tests, never called from the haptic step.
  bool wait_readable(int timeout_ms) const noexcept;
  std::uint64_t last_sequence() const noexcept { return last_sequence_; }
  std::uint64_t last_timestamp_ns() const noexcept { return last_timestamp_ns_; }
  std::uint64_t corrupt() const noexcept { return corrupt_; }      // bad size/magic/version/type/CRC
  std::uint64_t stale() const noexcept { return stale_; }          // sequence not newer than the last
  std::uint64_t superseded() const noexcept { return superseded_; }  // valid but a newer one came in the same read
  std::uint64_t send_failures() const noexcept { return send_failures_; }

 private:
  DeviceSpec spec_;
  UdpDeviceConfig config_;
  int fd_ = -1;
  std::uint16_t bound_port_ = 0;
  bool forces_enabled_ = false;
  bool have_sample_ = false;
  bool have_peer_ = false;
  sockaddr_in peer_{};
  std::uint64_t last_sequence_ = 0;
  std::uint64_t last_timestamp_ns_ = 0;
  std::uint64_t reads_without_sample_ = 0;
  bool timed_out_ = false;
  std::uint64_t samples_ = 0, corrupt_ = 0, stale_ = 0, superseded_ = 0, send_failures_ = 0;
  std::uint64_t force_sequence_ = 0;
  DeviceInput last_input_;
};

// The bridge's side: sends input samples to the simulator's UdpDevice and
// receives its force commands. Non-blocking; binds bind_address:0.
class UdpBridgeEndpoint {
 public:
  UdpBridgeEndpoint(const std::string& device_address, std::uint16_t device_port,
                    const std::string& bind_address = "127.0.0.1");
  ~UdpBridgeEndpoint();
  UdpBridgeEndpoint(const UdpBridgeEndpoint&) = delete;
  UdpBridgeEndpoint& operator=(const UdpBridgeEndpoint&) = delete;

  // Sends one input sample with the next sequence number (or an explicit one).
  bool send_input(const DeviceInput& input, DeviceKind kind, std::uint64_t timestamp_ns) noexcept;
  bool send_raw(const std::uint8_t* data, std::size_t size) noexcept;
  std::uint64_t next_sequence() const noexcept { return sequence_; }
  void set_next_sequence(std::uint64_t s) noexcept { sequence_ = s; }
  // Newest valid force command queued since the last call; false when none.
  bool receive_force(udp_protocol::Packet& out) noexcept;

 private:
  int fd_ = -1;
  sockaddr_in device_{};
  std::uint64_t sequence_ = 0;
  std::uint64_t last_force_sequence_ = 0;
  bool have_force_ = false;
};

}  // namespace endo::haptics
