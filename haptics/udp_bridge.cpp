#include "haptics/udp_bridge.h"

#include <cmath>
#include <string>
#include <utility>

#include "engine/error.h"

namespace endo::haptics {

ScriptBridge::ScriptBridge(Script script, double period_s, const std::string& device_address,
                           std::uint16_t device_port, const std::string& bind_address)
    : script_(std::move(script)), period_s_(period_s), endpoint_(device_address, device_port, bind_address) {
  if (!(period_s_ > 0.0) || !std::isfinite(period_s_)) {
    throw InputError("ScriptBridge: period_s", std::to_string(period_s_), "a finite value > 0");
  }
  if (script_.keys.empty()) throw InputError("ScriptBridge: script", "no key poses", "at least one key pose");
  // Samples at n·T for n = 0 … ceil(duration/T): the last reaches the final key.
  count_ = static_cast<std::uint64_t>(std::ceil(script_.duration_s() / period_s_ - 1e-9)) + 1;
}

DeviceInput ScriptBridge::sample(std::uint64_t n) const noexcept {
  return sample_script(script_, static_cast<double>(n) * period_s_);
}

bool ScriptBridge::send_next(std::uint64_t timestamp_ns) noexcept {
  if (done()) return false;
  const DeviceInput in = sample_script(script_, static_cast<double>(next_) * period_s_, &hint_);
  if (endpoint_.send_input(in, script_.kind, timestamp_ns)) {
    ++stats_.sent;
  } else {
    ++stats_.send_failures;
  }
  ++next_;
  return true;
}

bool ScriptBridge::poll_force(udp_protocol::Packet& out) noexcept {
  if (!endpoint_.receive_force(out)) return false;
  ++stats_.forces_received;
  stats_.last_force = out;
  return true;
}

}  // namespace endo::haptics
