// State exchange: triple buffer, SPSC ring, mailbox (haptics/exchange.h).
#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <cstdint>
#include <thread>

#include "haptics/exchange.h"

namespace eh = endo::haptics;

namespace {

// SplitMix64 (Steele, Lea, Flood 2014): a pattern derived from a sequence number.
std::uint64_t mix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

struct Snapshot {
  std::uint64_t seq = 0;
  std::array<std::uint64_t, 31> words{};  // 256 bytes in all: several cache lines
  void fill(std::uint64_t s) {
    seq = s;
    for (std::size_t i = 0; i < words.size(); ++i) words[i] = mix(s * 64 + i);
  }
  bool consistent() const {
    for (std::size_t i = 0; i < words.size(); ++i) {
      if (words[i] != (seq == 0 ? 0 : mix(seq * 64 + i))) return false;
    }
    return true;
  }
};

}  // namespace

TEST(TripleBuffer, SingleThreadedNewestWins) {
  eh::TripleBuffer<int> tb(0);
  EXPECT_FALSE(tb.update());  // nothing published yet
  EXPECT_EQ(tb.read_buffer(), 0);
  tb.publish(1);
  EXPECT_TRUE(tb.update());
  EXPECT_EQ(tb.read_buffer(), 1);
  EXPECT_FALSE(tb.update());   // no newer one
  EXPECT_EQ(tb.read_buffer(), 1);
  tb.publish(2);
  tb.publish(3);
  tb.publish(4);               // the writer never waits for the reader
  EXPECT_TRUE(tb.update());
  EXPECT_EQ(tb.read_buffer(), 4);
  EXPECT_FALSE(tb.update());
  // Alternating many times cycles through all three slots.
  for (int i = 5; i < 50; ++i) {
    tb.write_buffer() = i;
    tb.publish();
    if (i % 3 == 0) {
      ASSERT_TRUE(tb.update());
      ASSERT_EQ(tb.read_buffer(), i);
    }
  }
  EXPECT_EQ(tb.published(), 4u + 45u);
}

TEST(TripleBuffer, ReaderNeverSeesATornSnapshot) {
  constexpr std::uint64_t kSnapshots = 1'000'000;
  eh::TripleBuffer<Snapshot> tb;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t s = 1; s <= kSnapshots; ++s) {
      tb.write_buffer().fill(s);
      tb.publish();
    }
    done.store(true, std::memory_order_release);
  });
  std::uint64_t last = 0, reads = 0, torn = 0, backwards = 0;
  for (;;) {
    const bool finished = done.load(std::memory_order_acquire);
    while (tb.update()) {
      const Snapshot& s = tb.read_buffer();
      ++reads;
      if (!s.consistent()) ++torn;
      if (s.seq <= last) ++backwards;
      last = s.seq;
    }
    if (finished) break;  // the last publish happened before `done`: the loop above took it
  }
  writer.join();
  EXPECT_EQ(torn, 0u);
  EXPECT_EQ(backwards, 0u);
  EXPECT_EQ(last, kSnapshots);  // the reader ends on the newest snapshot
  EXPECT_GT(reads, 0u);
}

TEST(SpscRing, FullEmptyAndWrapAround) {
  eh::SpscRing<std::uint32_t, 8> r;
  std::uint32_t v = 0;
  EXPECT_TRUE(r.empty());
  EXPECT_FALSE(r.try_pop(v));
  for (std::uint32_t i = 0; i < 8; ++i) EXPECT_TRUE(r.try_push(i));
  EXPECT_EQ(r.size(), 8u);
  EXPECT_FALSE(r.try_push(99));  // full: dropped, not blocking, not overwriting
  EXPECT_FALSE(r.try_push(100));
  EXPECT_EQ(r.dropped(), 2u);
  for (std::uint32_t i = 0; i < 8; ++i) {
    ASSERT_TRUE(r.try_pop(v));
    EXPECT_EQ(v, i);
  }
  EXPECT_FALSE(r.try_pop(v));
  // Wrap the indices around the storage many times with varying fill levels.
  std::uint32_t next_in = 1000, next_out = 1000;
  for (int round = 0; round < 200; ++round) {
    const int n = 1 + round % 4;  // at most 4 left over + 4 pushed = capacity
    for (int i = 0; i < n; ++i) ASSERT_TRUE(r.try_push(next_in++));
    const int m = round % 2 ? n : n - 1;
    for (int i = 0; i < m; ++i) {
      ASSERT_TRUE(r.try_pop(v));
      ASSERT_EQ(v, next_out++);
    }
    ASSERT_EQ(r.size(), next_in - next_out);
    while (r.size() > 4) {
      ASSERT_TRUE(r.try_pop(v));
      ASSERT_EQ(v, next_out++);
    }
  }
  EXPECT_EQ(r.dropped(), 2u);
}

TEST(SpscRing, MillionsOfItemsArriveExactlyOnceInOrder) {
  constexpr std::uint64_t kItems = 3'000'000;
  eh::SpscRing<std::uint64_t, 1024> r;
  std::uint64_t producer_retries = 0;
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kItems; ++i) {
      while (!r.try_push(mix(i))) {
        ++producer_retries;
        std::this_thread::yield();
      }
    }
  });
  std::uint64_t expected = 0, wrong = 0, v = 0;
  while (expected < kItems) {
    if (r.try_pop(v)) {
      if (v != mix(expected)) ++wrong;
      ++expected;
    } else {
      std::this_thread::yield();
    }
  }
  producer.join();
  EXPECT_EQ(wrong, 0u);
  EXPECT_FALSE(r.try_pop(v));  // nothing extra
  EXPECT_EQ(r.dropped(), producer_retries);  // every refused push was counted
}

TEST(SpscRing, DropsAndCountsWhenFullNeverDuplicates) {
  constexpr std::uint64_t kItems = 1'000'000;
  eh::SpscRing<std::uint64_t, 64> r;
  std::atomic<bool> done{false};
  std::uint64_t pushed = 0;
  std::thread producer([&] {
    for (std::uint64_t i = 1; i <= kItems; ++i) pushed += r.try_push(i) ? 1 : 0;
    done.store(true, std::memory_order_release);
  });
  std::uint64_t received = 0, last = 0, out_of_order = 0, v = 0;
  for (;;) {
    const bool finished = done.load(std::memory_order_acquire);
    while (r.try_pop(v)) {
      if (v <= last) ++out_of_order;
      last = v;
      ++received;
    }
    if (finished) break;
    std::this_thread::yield();
  }
  producer.join();
  while (r.try_pop(v)) {
    if (v <= last) ++out_of_order;
    last = v;
    ++received;
  }
  EXPECT_EQ(out_of_order, 0u);  // a strictly increasing subsequence: no duplicate, no reordering
  EXPECT_EQ(received, pushed);
  EXPECT_EQ(received + r.dropped(), kItems);
}

TEST(Mailbox, CommandsArriveInOrder) {
  struct Cmd {
    int kind;
    double value;
  };
  eh::Mailbox<Cmd, 4> box;
  EXPECT_TRUE(box.try_push({1, 0.5}));
  EXPECT_TRUE(box.try_push({2, 1.5}));
  Cmd c{};
  ASSERT_TRUE(box.try_pop(c));
  EXPECT_EQ(c.kind, 1);
  EXPECT_EQ(c.value, 0.5);
  ASSERT_TRUE(box.try_pop(c));
  EXPECT_EQ(c.kind, 2);
  EXPECT_FALSE(box.try_pop(c));
}
