// endo_udp_bridge: plays a scripted-device file to a simulator's UdpDevice at
// 1 kHz over the UDP device protocol (docs/udp-device-protocol.md) and prints
// the force commands it receives back.
//
//   endo_udp_bridge SCRIPT PORT [--host ADDR] [--stylus] [--rate HZ] [--every N]
//
// SCRIPT is in the scripted-device format (haptics/scripted_device.h:
// "t_s insertion_mm rotation_deg [buttons]" per line, or "t_s x_mm y_mm z_mm"
// with --stylus). One line is printed every N samples (default 100):
//   t_s  seq  insertion_m  rotation_rad  force_seq  axial_force_N  torque_Nm  flags
// and a summary at the end. Exit status 0, or 2 for bad arguments / input.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "haptics/loop.h"
#include "haptics/udp_bridge.h"

namespace {

int usage(const char* why) {
  std::fprintf(stderr, "endo_udp_bridge: %s\n", why);
  std::fprintf(stderr, "usage: endo_udp_bridge SCRIPT PORT [--host ADDR] [--stylus] [--rate HZ] [--every N]\n");
  return 2;
}

bool parse_number(const char* s, double& out) {
  char* end = nullptr;
  out = std::strtod(s, &end);
  return end != s && *end == '\0';
}

}  // namespace

int main(int argc, char** argv) {
  using namespace endo::haptics;
  if (argc < 3) return usage("SCRIPT and PORT are required");
  const std::string script_path = argv[1];
  double port = 0.0, rate = 1000.0, every = 100.0;
  if (!parse_number(argv[2], port) || port < 1 || port > 65535 || port != static_cast<int>(port)) {
    return usage("PORT must be an integer in 1..65535");
  }
  std::string host = "127.0.0.1";
  DeviceKind kind = DeviceKind::Coaxial2Dof;
  for (int i = 3; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--stylus") {
      kind = DeviceKind::Stylus3Dof;
    } else if (a == "--host" && i + 1 < argc) {
      host = argv[++i];
    } else if (a == "--rate" && i + 1 < argc) {
      if (!parse_number(argv[++i], rate) || !(rate > 0.0)) return usage("--rate must be a number > 0");
    } else if (a == "--every" && i + 1 < argc) {
      if (!parse_number(argv[++i], every) || every < 1) return usage("--every must be an integer >= 1");
    } else {
      return usage(("unknown argument " + a).c_str());
    }
  }
  try {
    ScriptBridge bridge(load_script(script_path, kind), 1.0 / rate, host, static_cast<std::uint16_t>(port));
    std::printf("# endo_udp_bridge: %s -> %s:%d, %llu samples at %g Hz\n", script_path.c_str(), host.c_str(),
                static_cast<int>(port), static_cast<unsigned long long>(bridge.count()), rate);
    std::printf("# t_s seq insertion_m rotation_rad force_seq axial_force_N torque_Nm flags\n");
    const MonotonicClock clock;
    const auto period_ns = static_cast<std::int64_t>(1e9 / rate);
    std::int64_t deadline = clock.now_ns();
    const auto print_every = static_cast<std::uint64_t>(every);
    udp_protocol::Packet force;
    while (!bridge.done()) {
      const std::uint64_t n = bridge.next_sample();
      bridge.send_next(static_cast<std::uint64_t>(clock.now_ns()));
      bridge.poll_force(force);
      if (n % print_every == 0) {
        const DeviceInput in = bridge.sample(n);
        const ScriptBridgeStats& st = bridge.stats();
        std::printf("%.3f %llu %.6f %.6f %llu %.6f %.6f %u\n", static_cast<double>(n) / rate,
                    static_cast<unsigned long long>(n), kind == DeviceKind::Coaxial2Dof ? in.insertion_m : in.position_m[0],
                    kind == DeviceKind::Coaxial2Dof ? in.rotation_rad : in.position_m[1],
                    static_cast<unsigned long long>(st.forces_received ? st.last_force.sequence : 0),
                    kind == DeviceKind::Coaxial2Dof ? st.last_force.force.axial_force_n : st.last_force.force.force_n[0],
                    st.last_force.force.torque_nm, st.last_force.flags);
      }
      deadline += period_ns;
      clock.sleep_until(deadline);
    }
    const ScriptBridgeStats& st = bridge.stats();
    std::printf("# sent %llu, send failures %llu, force commands received %llu\n",
                static_cast<unsigned long long>(st.sent), static_cast<unsigned long long>(st.send_failures),
                static_cast<unsigned long long>(st.forces_received));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "endo_udp_bridge: %s\n", e.what());
    return 2;
  }
  return 0;
}
