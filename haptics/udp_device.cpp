#include "haptics/udp_device.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "engine/error.h"
#include "haptics/loop.h"

namespace endo::haptics {

namespace {
// Table for the MSB-first (non-reflected) CRC-64, poly 0x42F0E1EBA9EA3693
// (ECMA-182; Williams, "A painless guide to CRC error detection", table method).
struct Crc64Table {
  std::uint64_t v[256];
  constexpr Crc64Table() : v{} {
    constexpr std::uint64_t poly = 0x42F0E1EBA9EA3693ull;
    for (int i = 0; i < 256; ++i) {
      std::uint64_t c = static_cast<std::uint64_t>(i) << 56;
      for (int b = 0; b < 8; ++b) c = (c & (1ull << 63)) ? (c << 1) ^ poly : (c << 1);
      v[i] = c;
    }
  }
};
constexpr Crc64Table kCrcTable{};

void put_u16(std::uint8_t* p, std::uint16_t v) {
  for (int i = 0; i < 2; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_u32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_u64(std::uint8_t* p, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_f64(std::uint8_t* p, double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, 8);
  put_u64(p, bits);
}
std::uint16_t get_u16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
std::uint32_t get_u32(const std::uint8_t* p) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
std::uint64_t get_u64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
double get_f64(const std::uint8_t* p) {
  const std::uint64_t bits = get_u64(p);
  double v;
  std::memcpy(&v, &bits, 8);
  return v;
}

sockaddr_in make_address(const std::string& address, std::uint16_t port, const std::string& who) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  if (inet_pton(AF_INET, address.c_str(), &a.sin_addr) != 1) {
    throw InputError(who, "address '" + address + "'", "a dotted IPv4 address such as 127.0.0.1");
  }
  return a;
}

int open_socket(const sockaddr_in& bind_to, const std::string& who) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) throw InputError(who, std::string("socket(): ") + std::strerror(errno), "a UDP socket");
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&bind_to), sizeof bind_to) != 0) {
    const int err = errno;
    ::close(fd);
    throw InputError(who, std::string("bind(): ") + std::strerror(err), "a free local UDP address and port");
  }
  return fd;
}
}  // namespace

std::uint64_t crc64_ecma182(const std::uint8_t* data, std::size_t size, std::uint64_t crc) noexcept {
  for (std::size_t i = 0; i < size; ++i) crc = kCrcTable.v[((crc >> 56) ^ data[i]) & 0xff] ^ (crc << 8);
  return crc;
}

namespace udp_protocol {

Bytes encode(const Packet& packet) noexcept {
  Bytes b{};
  std::uint8_t* p = b.data();
  put_u32(p + 0, kMagic);
  put_u16(p + 4, kVersion);
  put_u16(p + 6, static_cast<std::uint16_t>(packet.type));
  put_u64(p + 8, packet.sequence);
  put_u64(p + 16, packet.timestamp_ns);
  if (packet.type == PacketType::InputSample) {
    put_f64(p + 24, packet.input.insertion_m);
    put_f64(p + 32, packet.input.rotation_rad);
    put_f64(p + 40, packet.input.position_m[0]);
    put_f64(p + 48, packet.input.position_m[1]);
    put_f64(p + 56, packet.input.position_m[2]);
    put_u32(p + 64, packet.input.buttons);
    p[68] = static_cast<std::uint8_t>(packet.kind);
  } else {
    put_f64(p + 24, packet.force.axial_force_n);
    put_f64(p + 32, packet.force.torque_nm);
    put_f64(p + 40, packet.force.force_n[0]);
    put_f64(p + 48, packet.force.force_n[1]);
    put_f64(p + 56, packet.force.force_n[2]);
    put_u32(p + 64, packet.flags);
  }
  put_u64(p + kCrcOffset, crc64_ecma182(p, kCrcOffset));
  return b;
}

Decode decode(const std::uint8_t* p, std::size_t size, Packet& out) noexcept {
  if (size != kPacketSize) return Decode::BadSize;
  if (get_u32(p) != kMagic) return Decode::BadMagic;
  if (get_u16(p + 4) != kVersion) return Decode::BadVersion;
  if (get_u64(p + kCrcOffset) != crc64_ecma182(p, kCrcOffset)) return Decode::BadChecksum;
  const std::uint16_t type = get_u16(p + 6);
  Packet pk;
  pk.sequence = get_u64(p + 8);
  pk.timestamp_ns = get_u64(p + 16);
  if (type == static_cast<std::uint16_t>(PacketType::InputSample)) {
    if (p[68] != static_cast<std::uint8_t>(DeviceKind::Coaxial2Dof) &&
        p[68] != static_cast<std::uint8_t>(DeviceKind::Stylus3Dof)) {
      return Decode::BadType;
    }
    pk.type = PacketType::InputSample;
    pk.kind = static_cast<DeviceKind>(p[68]);
    pk.input.insertion_m = get_f64(p + 24);
    pk.input.rotation_rad = get_f64(p + 32);
    pk.input.position_m = {get_f64(p + 40), get_f64(p + 48), get_f64(p + 56)};
    pk.input.buttons = get_u32(p + 64);
    pk.input.sequence = pk.sequence;
  } else if (type == static_cast<std::uint16_t>(PacketType::ForceCommand)) {
    pk.type = PacketType::ForceCommand;
    pk.force.axial_force_n = get_f64(p + 24);
    pk.force.torque_nm = get_f64(p + 32);
    pk.force.force_n = {get_f64(p + 40), get_f64(p + 48), get_f64(p + 56)};
    pk.flags = get_u32(p + 64);
  } else {
    return Decode::BadType;
  }
  out = pk;
  return Decode::Ok;
}

}  // namespace udp_protocol

// ---------------------------------------------------------------------------

UdpDevice::UdpDevice(DeviceSpec spec, UdpDeviceConfig config) : spec_(std::move(spec)), config_(std::move(config)) {
  spec_.native_units = "UDP protocol v1: SI (m, rad, N, N·m), little-endian IEEE-754 binary64";
}

UdpDevice::~UdpDevice() { close(); }

void UdpDevice::open() {
  if (fd_ >= 0) return;
  const std::string who = "UDP device " + config_.bind_address + ":" + std::to_string(config_.port);
  fd_ = open_socket(make_address(config_.bind_address, config_.port, who), who);
  sockaddr_in bound{};
  socklen_t len = sizeof bound;
  ::getsockname(fd_, reinterpret_cast<sockaddr*>(&bound), &len);
  bound_port_ = ntohs(bound.sin_port);
  have_sample_ = have_peer_ = timed_out_ = false;
  reads_without_sample_ = 0;
}

void UdpDevice::close() noexcept {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool UdpDevice::read(DeviceInput& input) noexcept {
  if (fd_ < 0) return false;
  bool fresh = false;
  udp_protocol::Packet newest;
  sockaddr_in newest_from{};
  // Bounded drain: a flood cannot hold the haptic step (the rest waits for the next step).
  for (std::size_t k = 0; k < kMaxPacketsPerRead; ++k) {
    std::uint8_t buf[256];
    sockaddr_in from{};
    socklen_t from_len = sizeof from;
    const ssize_t n = ::recvfrom(fd_, buf, sizeof buf, MSG_DONTWAIT, reinterpret_cast<sockaddr*>(&from), &from_len);
    if (n < 0) {
      if (errno == EINTR) continue;
      break;  // EAGAIN: queue drained (or a transient error: try next step)
    }
    udp_protocol::Packet pk;
    if (udp_protocol::decode(buf, static_cast<std::size_t>(n), pk) != udp_protocol::Decode::Ok ||
        pk.type != udp_protocol::PacketType::InputSample || pk.kind != spec_.kind) {
      ++corrupt_;
      continue;
    }
    const bool resync = !have_sample_ || timed_out_;
    if (fresh) {
      if (pk.sequence > newest.sequence) {
        ++superseded_;
        newest = pk;
        newest_from = from;
      } else if (resync) {
        ++superseded_;
      } else {
        ++stale_;
      }
      continue;
    }
    if (!resync && pk.sequence <= last_sequence_) {
      ++stale_;
      continue;
    }
    fresh = true;
    newest = pk;
    newest_from = from;
  }
  if (fresh) {
    have_sample_ = true;
    timed_out_ = false;
    reads_without_sample_ = 0;
    last_sequence_ = newest.sequence;
    last_timestamp_ns_ = newest.timestamp_ns;
    last_input_ = newest.input;
    peer_ = newest_from;
    have_peer_ = true;
    ++samples_;
  } else if (++reads_without_sample_ > config_.timeout_reads) {
    timed_out_ = true;
  }
  input = last_input_;
  return fresh;
}

void UdpDevice::write(const DeviceForce& force) noexcept {
  if (fd_ < 0 || !have_peer_) return;
  udp_protocol::Packet pk;
  pk.type = udp_protocol::PacketType::ForceCommand;
  pk.sequence = force_sequence_++;
  pk.timestamp_ns = static_cast<std::uint64_t>(MonotonicClock::now_ns());
  pk.force = forces_enabled_ ? force : DeviceForce{};
  pk.flags = forces_enabled_ ? udp_protocol::kForcesEnabled : 0u;
  const auto bytes = udp_protocol::encode(pk);
  if (::sendto(fd_, bytes.data(), bytes.size(), MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&peer_), sizeof peer_) !=
      static_cast<ssize_t>(bytes.size())) {
    ++send_failures_;
  }
}

bool UdpDevice::wait_readable(int timeout_ms) const noexcept {
  if (fd_ < 0) return false;
  pollfd p{fd_, POLLIN, 0};
  return ::poll(&p, 1, timeout_ms) == 1 && (p.revents & POLLIN);
}

DeviceStatus UdpDevice::status() const noexcept {
  DeviceStatus s;
  if (fd_ < 0) s.faults |= kDeviceNotOpen;
  if (timed_out_ || (!have_sample_ && reads_without_sample_ > config_.timeout_reads)) s.faults |= kDeviceTimeout;
  s.samples = samples_;
  s.dropped = corrupt_ + stale_ + superseded_;
  return s;
}

// ---------------------------------------------------------------------------

UdpBridgeEndpoint::UdpBridgeEndpoint(const std::string& device_address, std::uint16_t device_port,
                                     const std::string& bind_address) {
  const std::string who = "UDP bridge -> " + device_address + ":" + std::to_string(device_port);
  device_ = make_address(device_address, device_port, who);
  fd_ = open_socket(make_address(bind_address, 0, who), who);
}

UdpBridgeEndpoint::~UdpBridgeEndpoint() {
  if (fd_ >= 0) ::close(fd_);
}

bool UdpBridgeEndpoint::send_raw(const std::uint8_t* data, std::size_t size) noexcept {
  return ::sendto(fd_, data, size, MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&device_), sizeof device_) ==
         static_cast<ssize_t>(size);
}

bool UdpBridgeEndpoint::send_input(const DeviceInput& input, DeviceKind kind, std::uint64_t timestamp_ns) noexcept {
  udp_protocol::Packet pk;
  pk.type = udp_protocol::PacketType::InputSample;
  pk.sequence = sequence_++;
  pk.timestamp_ns = timestamp_ns;
  pk.kind = kind;
  pk.input = input;
  const auto bytes = udp_protocol::encode(pk);
  return send_raw(bytes.data(), bytes.size());
}

bool UdpBridgeEndpoint::receive_force(udp_protocol::Packet& out) noexcept {
  bool got = false;
  for (;;) {
    std::uint8_t buf[256];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EINTR) continue;
      break;
    }
    udp_protocol::Packet pk;
    if (udp_protocol::decode(buf, static_cast<std::size_t>(n), pk) != udp_protocol::Decode::Ok ||
        pk.type != udp_protocol::PacketType::ForceCommand) {
      continue;
    }
    if (have_force_ && pk.sequence <= last_force_sequence_) continue;
    have_force_ = true;
    last_force_sequence_ = pk.sequence;
    out = pk;
    got = true;
  }
  return got;
}

}  // namespace endo::haptics
