// State exchange between the haptic thread and the others (DESIGN.md,
// "Threads and what they share"). Lock-free, allocation-free after
// construction, no blocking on either side:
//
//   TripleBuffer<T>   latest snapshot, haptic thread -> visual thread. The
//                     writer never waits; the reader gets the newest complete
//                     snapshot (never a torn one), possibly skipping some.
//   SpscRing<T, N>    samples and events, haptic thread -> session thread.
//                     Fixed capacity N (a power of two); a push into a full
//                     ring fails and is counted, it never blocks or overwrites.
//   Mailbox<T, N>     commands, UI thread -> haptic thread: the same SPSC ring
//                     seen from the other direction (the haptic thread drains
//                     it once per step).
//
// Memory ordering follows the classic single-producer/single-consumer
// (Lamport 1983) queue with acquire/release indices, and the triple buffer
// with a single atomic "middle" index carrying a fresh bit.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <new>
#include <type_traits>

namespace endo::haptics {

inline constexpr std::size_t kCacheLine = 64;

// ---------------------------------------------------------------------------
// Triple buffer. Three preallocated slots: the writer owns one ("back"), the
// reader owns one ("front"), the third ("middle") is exchanged atomically.
// T needs only to be default-constructible and copy-assignable; the snapshot
// is filled in place through write_buffer(), so a preallocated T with vectors
// of fixed size works without allocation as long as the writer keeps sizes.
template <class T>
class TripleBuffer {
 public:
  TripleBuffer() = default;
  explicit TripleBuffer(const T& prototype) : slots_{prototype, prototype, prototype} {}

  // Writer side (one thread).
  T& write_buffer() noexcept { return slots_[back_].value; }
  void publish() noexcept {
    const std::uint8_t old = middle_.exchange(static_cast<std::uint8_t>(back_ | kFresh), std::memory_order_acq_rel);
    back_ = static_cast<std::uint8_t>(old & kIndex);
    ++published_;
  }
  void publish(const T& value) noexcept {
    write_buffer() = value;
    publish();
  }
  std::uint64_t published() const noexcept { return published_; }

  // Reader side (one thread). Returns true when a newer snapshot than the
  // previous read was taken; read_buffer() is then the newest complete one.
  bool update() noexcept {
    if ((middle_.load(std::memory_order_relaxed) & kFresh) == 0) return false;
    const std::uint8_t old = middle_.exchange(front_, std::memory_order_acq_rel);
    front_ = static_cast<std::uint8_t>(old & kIndex);
    return true;
  }
  const T& read_buffer() const noexcept { return slots_[front_].value; }

 private:
  static constexpr std::uint8_t kFresh = 0x4;
  static constexpr std::uint8_t kIndex = 0x3;
  struct alignas(kCacheLine) Slot {
    T value{};
  };
  std::array<Slot, 3> slots_{};
  alignas(kCacheLine) std::atomic<std::uint8_t> middle_{1};
  alignas(kCacheLine) std::uint8_t back_ = 0;  // writer only
  std::uint64_t published_ = 0;                // writer only
  alignas(kCacheLine) std::uint8_t front_ = 2; // reader only
};

// ---------------------------------------------------------------------------
// Single-producer single-consumer ring of trivially copyable items.
template <class T, std::size_t N>
class SpscRing {
  static_assert(N >= 2 && (N & (N - 1)) == 0, "SpscRing capacity must be a power of two");
  static_assert(std::is_trivially_copyable_v<T>, "SpscRing items must be trivially copyable");

 public:
  static constexpr std::size_t capacity() noexcept { return N; }

  // Producer: false (and the item counted as dropped) when the ring is full.
  bool try_push(const T& item) noexcept {
    const std::uint64_t head = head_.load(std::memory_order_relaxed);
    if (head - tail_cache_ >= N) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head - tail_cache_ >= N) {
        dropped_.store(dropped_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
        return false;
      }
    }
    items_[head & (N - 1)] = item;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }
  // Items the producer could not push because the ring was full.
  std::uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_relaxed); }

  // Consumer: false when empty.
  bool try_pop(T& out) noexcept {
    const std::uint64_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_cache_) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail == head_cache_) return false;
    }
    out = items_[tail & (N - 1)];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  // Approximate from either side, exact when the other side is idle.
  std::size_t size() const noexcept {
    return static_cast<std::size_t>(head_.load(std::memory_order_acquire) - tail_.load(std::memory_order_acquire));
  }
  bool empty() const noexcept { return size() == 0; }

 private:
  std::array<T, N> items_{};
  alignas(kCacheLine) std::atomic<std::uint64_t> head_{0};  // next slot to write
  std::uint64_t tail_cache_ = 0;                            // producer's view of tail
  std::atomic<std::uint64_t> dropped_{0};
  alignas(kCacheLine) std::atomic<std::uint64_t> tail_{0};  // next slot to read
  std::uint64_t head_cache_ = 0;                            // consumer's view of head
};

// Commands into the haptic thread: same SPSC discipline (one UI/session
// producer, the haptic thread the consumer, drained once per step).
template <class T, std::size_t N = 64>
using Mailbox = SpscRing<T, N>;

}  // namespace endo::haptics
