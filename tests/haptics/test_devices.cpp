// Device drivers: scripted (parser, interpolation), replay (exact round trip),
// the UDP protocol's packet codec and its CRC-64/ECMA-182.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <numbers>
#include <random>
#include <string>

#include "engine/error.h"
#include "engine/file_util.h"
#include "haptics/replay_device.h"
#include "haptics/scripted_device.h"
#include "haptics/udp_device.h"

namespace eh = endo::haptics;

namespace {

std::string temp_dir() {
  const auto d = std::filesystem::temp_directory_path() / ("endo_haptics_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  return d.string();
}

void expect_input_error(const std::string& text, eh::DeviceKind kind, const std::string& where_part) {
  try {
    eh::parse_script(text, kind, "push.script");
    ADD_FAILURE() << "no error for: " << text;
  } catch (const endo::InputError& e) {
    EXPECT_NE(std::string(e.what()).find(where_part), std::string::npos) << e.what();
  }
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// Removes this process's temporary directory after all tests.
class TempDirCleanup final : public ::testing::Environment {
 public:
  void TearDown() override { std::filesystem::remove_all(temp_dir()); }
};
[[maybe_unused]] ::testing::Environment* const g_cleanup = ::testing::AddGlobalTestEnvironment(new TempDirCleanup);

}  // namespace

TEST(Script, LinearInterpolationInSIUnits) {
  const std::string text =
      "# coaxial push then rotate\n"
      "0    0   0\n"
      "1.0  10  90   # 10 mm, 90 deg\n"
      "\n"
      "2.0  10  90  3\n";
  const eh::Script s = eh::parse_script(text, eh::DeviceKind::Coaxial2Dof, "push.script");
  ASSERT_EQ(s.keys.size(), 3u);
  EXPECT_DOUBLE_EQ(s.duration_s(), 2.0);
  const auto mid = eh::sample_script(s, 0.5);
  EXPECT_DOUBLE_EQ(mid.insertion_m, 0.005);
  EXPECT_DOUBLE_EQ(mid.rotation_rad, std::numbers::pi / 4);
  const auto q = eh::sample_script(s, 0.25);
  EXPECT_DOUBLE_EQ(q.insertion_m, 0.0025);
  EXPECT_EQ(eh::sample_script(s, 1.5).buttons, 0u);  // buttons step, not interpolated
  EXPECT_EQ(eh::sample_script(s, 2.0).buttons, 3u);
  EXPECT_DOUBLE_EQ(eh::sample_script(s, -1.0).insertion_m, 0.0);  // held before the first key
  EXPECT_DOUBLE_EQ(eh::sample_script(s, 9.0).insertion_m, 0.010);  // held after the last

  const eh::Script st = eh::parse_script("0 1 2 3\n1 3, 2, 1\n", eh::DeviceKind::Stylus3Dof, "s");
  const auto p = eh::sample_script(st, 0.5);
  EXPECT_DOUBLE_EQ(p.position_m[0], 0.002);
  EXPECT_DOUBLE_EQ(p.position_m[1], 0.002);
  EXPECT_DOUBLE_EQ(p.position_m[2], 0.002);
}

TEST(Script, SequentialHintMatchesBinarySearch) {
  std::string text;
  for (int i = 0; i < 50; ++i) text += std::to_string(i * 0.037) + " " + std::to_string((i * 7) % 13) + " " + std::to_string(i) + "\n";
  const eh::Script s = eh::parse_script(text, eh::DeviceKind::Coaxial2Dof, "many");
  std::size_t hint = 0;
  for (int k = 0; k < 2000; ++k) {
    const double t = k * 1e-3;
    const auto a = eh::sample_script(s, t, &hint);
    const auto b = eh::sample_script(s, t);
    ASSERT_TRUE(same_bits(a.insertion_m, b.insertion_m) && same_bits(a.rotation_rad, b.rotation_rad)) << k;
  }
}

TEST(Script, ErrorsNameFileLineAndField) {
  expect_input_error("0 0 0\n1 2\n", eh::DeviceKind::Coaxial2Dof, "push.script:2");
  expect_input_error("0 0 0\n0 2 3\n", eh::DeviceKind::Coaxial2Dof, "push.script:2: t_s");  // not increasing
  expect_input_error("-1 0 0\n", eh::DeviceKind::Coaxial2Dof, "push.script:1: t_s");
  expect_input_error("0 0 zero\n", eh::DeviceKind::Coaxial2Dof, "push.script:1: rotation_deg");
  expect_input_error("0 0 nan\n", eh::DeviceKind::Coaxial2Dof, "push.script:1: rotation_deg");
  expect_input_error("0 0 0 -1\n", eh::DeviceKind::Coaxial2Dof, "push.script:1: buttons");
  expect_input_error("0 1 2 3 4\n", eh::DeviceKind::Coaxial2Dof, "push.script:1");  // 5 fields
  expect_input_error("# nothing\n", eh::DeviceKind::Coaxial2Dof, "push.script");
  expect_input_error("0 1 2\n", eh::DeviceKind::Stylus3Dof, "push.script:1");
  EXPECT_THROW(eh::load_script("/nonexistent/x.script", eh::DeviceKind::Coaxial2Dof), endo::InputError);
}

TEST(ScriptedDevice, OneSamplePerReadAtNTimesPeriod) {
  const std::string path = temp_dir() + "/ramp.script";
  endo::write_file_atomic(path, "0 0 0\n0.1 20 -180\n");
  eh::ScriptedDevice dev(eh::load_script(path, eh::DeviceKind::Coaxial2Dof), 1e-3);
  EXPECT_EQ(dev.spec().kind, eh::DeviceKind::Coaxial2Dof);
  eh::DeviceInput in;
  EXPECT_FALSE(dev.read(in));  // not open
  dev.open();
  for (int n = 0; n <= 150; ++n) {
    ASSERT_TRUE(dev.read(in));
    ASSERT_EQ(in.sequence, static_cast<std::uint64_t>(n));
    const double t = std::min(n * 1e-3, 0.1);
    ASSERT_NEAR(in.insertion_m, 0.020 * t / 0.1, 1e-15) << n;
    ASSERT_NEAR(in.rotation_rad, -std::numbers::pi * t / 0.1, 1e-14) << n;
    ASSERT_EQ((dev.status().faults & eh::kDeviceEnded) != 0, n * 1e-3 > 0.1 + 1e-12) << n;
  }
  eh::DeviceForce f;
  f.axial_force_n = 1.5;
  dev.write(f);
  EXPECT_EQ(dev.last_force().axial_force_n, 0.0);  // forces disabled
  dev.enable_forces(true);
  dev.write(f);
  EXPECT_EQ(dev.last_force().axial_force_n, 1.5);
  dev.calibrate();  // restarts at t = 0
  ASSERT_TRUE(dev.read(in));
  EXPECT_EQ(in.sequence, 0u);
  EXPECT_EQ(in.insertion_m, 0.0);
  EXPECT_THROW(eh::ScriptedDevice(eh::parse_script("0 0 0", eh::DeviceKind::Coaxial2Dof, "x"), 1e-3,
                                  eh::novint_falcon_spec()),
               endo::InputError);  // kind mismatch
}

TEST(Recording, RoundTripIsBitExact) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  eh::Recording rec;
  rec.kind = eh::DeviceKind::Stylus3Dof;
  for (int i = 0; i < 3000; ++i) {
    eh::DeviceInput s;
    s.insertion_m = u(rng) * 0.2;
    s.rotation_rad = u(rng) * 1e-300;  // tiny, and subnormal below
    s.position_m = {u(rng), std::ldexp(u(rng), -1070), -0.0};
    s.buttons = static_cast<std::uint32_t>(rng());
    s.sequence = static_cast<std::uint64_t>(i);
    rec.samples.push_back(s);
  }
  const std::string path = temp_dir() + "/rec.txt";
  eh::write_recording(path, rec);
  const eh::Recording back = eh::read_recording(path);
  ASSERT_EQ(back.kind, rec.kind);
  ASSERT_EQ(back.samples.size(), rec.samples.size());
  for (std::size_t i = 0; i < rec.samples.size(); ++i) {
    const auto &a = rec.samples[i], &b = back.samples[i];
    ASSERT_TRUE(same_bits(a.insertion_m, b.insertion_m) && same_bits(a.rotation_rad, b.rotation_rad)) << i;
    for (int j = 0; j < 3; ++j) ASSERT_TRUE(same_bits(a.position_m[j], b.position_m[j])) << i;
    ASSERT_EQ(a.buttons, b.buttons);
    ASSERT_EQ(b.sequence, i);
  }
}

TEST(Recording, ErrorsNameTheLine) {
  const std::string head = "endotrainer-device-recording 1 coaxial\n";
  auto err = [](const std::string& text) -> std::string {
    try {
      eh::parse_recording(text, "r.rec");
    } catch (const endo::InputError& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_NE(err(head + "0 0 0 0 0 0 0\n2 0 0 0 0 0 0\n").find("r.rec:3: step"), std::string::npos);  // gap
  EXPECT_NE(err(head + "0 0 0 0 0 0\n").find("r.rec:2"), std::string::npos);                       // 6 fields
  EXPECT_NE(err("endotrainer-device-recording 2 coaxial\n0 0 0 0 0 0 0\n").find("r.rec:1"), std::string::npos);
  EXPECT_NE(err(head).find("no samples"), std::string::npos);
  EXPECT_NE(err(head + "0 0 inf 0 0 0 0\n").find("rotation_rad"), std::string::npos);
}

TEST(ReplayDevice, ReplaysAScriptedStreamSampleExact) {
  eh::ScriptedDevice src(eh::parse_script("0 0 0\n0.3 12.5 33\n0.5 4 -10\n", eh::DeviceKind::Coaxial2Dof, "s"), 1e-3);
  src.open();
  eh::Recording rec;
  rec.kind = eh::DeviceKind::Coaxial2Dof;
  eh::DeviceInput in;
  for (int n = 0; n < 700; ++n) {
    src.read(in);
    rec.samples.push_back(in);
  }
  const std::string path = temp_dir() + "/scripted.rec";
  eh::write_recording(path, rec);
  eh::ReplayDevice rep(eh::read_recording(path));
  rep.open();
  for (int n = 0; n < 700; ++n) {
    ASSERT_TRUE(rep.read(in));
    ASSERT_TRUE(same_bits(in.insertion_m, rec.samples[n].insertion_m)) << n;
    ASSERT_TRUE(same_bits(in.rotation_rad, rec.samples[n].rotation_rad)) << n;
    ASSERT_EQ(in.sequence, static_cast<std::uint64_t>(n));
  }
  EXPECT_EQ(rep.status().faults & eh::kDeviceEnded, eh::kDeviceEnded);
  EXPECT_FALSE(rep.read(in));  // past the end: not fresh, last sample held
  EXPECT_TRUE(same_bits(in.insertion_m, rec.samples.back().insertion_m));
  rep.calibrate();
  ASSERT_TRUE(rep.read(in));
  EXPECT_EQ(in.sequence, 0u);
}

TEST(Crc64Ecma182, CheckValue) {
  const char* s = "123456789";
  EXPECT_EQ(eh::crc64_ecma182(reinterpret_cast<const std::uint8_t*>(s), 9), 0x6C40DF5F0B497347ull);  // REFERENCES.md
  EXPECT_EQ(eh::crc64_ecma182(nullptr, 0), 0ull);
  // Incremental = one-shot.
  const auto a = eh::crc64_ecma182(reinterpret_cast<const std::uint8_t*>(s), 4);
  EXPECT_EQ(eh::crc64_ecma182(reinterpret_cast<const std::uint8_t*>(s) + 4, 5, a), 0x6C40DF5F0B497347ull);
}

TEST(UdpProtocol, EncodeDecodeAndLayout) {
  namespace p = eh::udp_protocol;
  p::Packet in;
  in.type = p::PacketType::InputSample;
  in.sequence = 0x0102030405060708ull;
  in.timestamp_ns = 123456789;
  in.kind = eh::DeviceKind::Coaxial2Dof;
  in.input.insertion_m = 0.0125;
  in.input.rotation_rad = -1.5;
  in.input.buttons = 5;
  const p::Bytes b = p::encode(in);
  // Little-endian layout of docs/udp-device-protocol.md.
  EXPECT_EQ(std::memcmp(b.data(), "ENDH", 4), 0);
  EXPECT_EQ(b[4], 1);
  EXPECT_EQ(b[5], 0);
  EXPECT_EQ(b[6], 1);
  EXPECT_EQ(b[8], 0x08);
  EXPECT_EQ(b[15], 0x01);
  double ins;
  std::memcpy(&ins, b.data() + 24, 8);  // host is little-endian x86_64
  EXPECT_EQ(ins, 0.0125);
  EXPECT_EQ(b[64], 5);
  EXPECT_EQ(b[68], 1);
  p::Packet out;
  ASSERT_EQ(p::decode(b.data(), b.size(), out), p::Decode::Ok);
  EXPECT_EQ(out.sequence, in.sequence);
  EXPECT_EQ(out.timestamp_ns, in.timestamp_ns);
  EXPECT_EQ(out.input.insertion_m, 0.0125);
  EXPECT_EQ(out.input.rotation_rad, -1.5);
  EXPECT_EQ(out.input.buttons, 5u);
  EXPECT_EQ(out.input.sequence, in.sequence);

  p::Packet f;
  f.type = p::PacketType::ForceCommand;
  f.force.axial_force_n = 2.5;
  f.force.force_n = {1, 2, 3};
  f.flags = p::kForcesEnabled;
  const p::Bytes fb = p::encode(f);
  ASSERT_EQ(p::decode(fb.data(), fb.size(), out), p::Decode::Ok);
  EXPECT_EQ(out.type, p::PacketType::ForceCommand);
  EXPECT_EQ(out.force.axial_force_n, 2.5);
  EXPECT_EQ(out.force.force_n[2], 3.0);
  EXPECT_EQ(out.flags, p::kForcesEnabled);

  EXPECT_EQ(p::decode(b.data(), 79, out), p::Decode::BadSize);
  // Every single-bit error anywhere in the packet is rejected.
  for (std::size_t i = 0; i < b.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      p::Bytes c = b;
      c[i] ^= static_cast<std::uint8_t>(1u << bit);
      ASSERT_NE(p::decode(c.data(), c.size(), out), p::Decode::Ok) << i << ":" << bit;
    }
  }
  p::Bytes v = b;
  v[4] = 2;
  EXPECT_EQ(p::decode(v.data(), v.size(), out), p::Decode::BadVersion);
}
