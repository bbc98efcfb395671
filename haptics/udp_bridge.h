// A script player on the bridge side of the UDP device protocol
// (docs/udp-device-protocol.md): plays a scripted-device file
// (scripted_device.h format) as InputSample packets, one per period, and
// collects the simulator's ForceCommand packets. The sending logic of the
// endo_udp_bridge program (haptics/examples/udp_script_bridge.cpp), factored
// out so the end-to-end test drives it against a UdpDevice without threads.
//
// Sample n carries the script's pose at t = n·period (the same stream a
// ScriptedDevice with that period reads) and sequence number n (the
// endpoint's counter, from 0); the timestamp is the caller's (the program
// passes its monotonic clock, the test n·period). The script is played once:
// samples 0 … count() − 1, the last at or after the script's final key.
#pragma once

#include <cstdint>
#include <string>

#include "haptics/scripted_device.h"
#include "haptics/udp_device.h"

namespace endo::haptics {

struct ScriptBridgeStats {
  std::uint64_t sent = 0;             // InputSample packets sent
  std::uint64_t send_failures = 0;    // sendto refused (counted, the sample is lost)
  std::uint64_t forces_received = 0;  // valid ForceCommand packets taken (newest per poll)
  udp_protocol::Packet last_force;    // the newest ForceCommand (sequence, force, flags)
};

class ScriptBridge {
 public:
  // Throws InputError for a period that is not positive or an empty script.
  ScriptBridge(Script script, double period_s, const std::string& device_address, std::uint16_t device_port,
               const std::string& bind_address = "127.0.0.1");

  std::uint64_t count() const noexcept { return count_; }      // samples in one play
  bool done() const noexcept { return next_ >= count_; }
  std::uint64_t next_sample() const noexcept { return next_; }
  // The pose sample n carries (SI).
  DeviceInput sample(std::uint64_t n) const noexcept;
  // Sends the next sample; false once the script has been played (nothing sent).
  bool send_next(std::uint64_t timestamp_ns) noexcept;
  // Takes the queued force commands; true when a newer one arrived (in `out`).
  bool poll_force(udp_protocol::Packet& out) noexcept;
  const ScriptBridgeStats& stats() const noexcept { return stats_; }

 private:
  Script script_;
  double period_s_;
  UdpBridgeEndpoint endpoint_;
  std::uint64_t count_ = 0, next_ = 0;
  std::size_t hint_ = 0;
  ScriptBridgeStats stats_;
};

}  // namespace endo::haptics
