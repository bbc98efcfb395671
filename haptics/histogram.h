// Fixed-bucket timing histogram for the haptic thread: no allocation, O(1)
// add, percentiles extracted after the run.
//
// Buckets are log-linear (the layout of Gil Tene's HdrHistogram): values below
// 64 ns get one bucket each; above that, every power of two [2^e, 2^(e+1)) is
// split into 32 equal sub-buckets, so a reported percentile is at most 1/32
// (3.1 %) above the true value and never below it (we report the bucket's upper
// edge, capped by the exact maximum). Range: 0 .. 2^41 ns (~36 min); larger
// values land in the last bucket and the exact maximum is still kept.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

namespace endo::haptics {

class TimingHistogram {
 public:
  static constexpr int kLinear = 64;      // exact buckets 0..63 ns
  static constexpr int kSubBits = 5;      // 32 sub-buckets per octave
  static constexpr int kSub = 1 << kSubBits;
  static constexpr int kMaxExponent = 40; // octaves 2^6 .. 2^40
  static constexpr int kBuckets = kLinear + (kMaxExponent - 6 + 1) * kSub;

  // Adds one value in nanoseconds. Negative values (a clock that reports a
  // start before its deadline) are counted in `negative()` and binned as 0.
  void add(std::int64_t value_ns) noexcept {
    if (count_ == 0 || value_ns < min_) min_ = value_ns;
    if (count_ == 0 || value_ns > max_) max_ = value_ns;
    ++count_;
    sum_ += static_cast<double>(value_ns);
    if (value_ns < 0) {
      ++negative_;
      value_ns = 0;
    }
    ++counts_[static_cast<std::size_t>(bucket_of(static_cast<std::uint64_t>(value_ns)))];
  }

  void clear() noexcept { *this = TimingHistogram{}; }

  std::uint64_t count() const noexcept { return count_; }
  std::uint64_t negative() const noexcept { return negative_; }
  std::int64_t max() const noexcept { return max_; }
  std::int64_t min() const noexcept { return min_; }
  double mean() const noexcept { return count_ ? sum_ / static_cast<double>(count_) : 0.0; }

  // The q-quantile (0 < q <= 1) as the upper edge of the bucket holding the
  // ceil(q·n)-th smallest value, capped by the exact maximum. 0 when empty.
  std::int64_t percentile(double q) const noexcept {
    if (count_ == 0) return 0;
    q = std::clamp(q, 0.0, 1.0);
    auto rank = static_cast<std::uint64_t>(std::ceil(q * static_cast<double>(count_)));
    rank = std::clamp<std::uint64_t>(rank, 1, count_);
    std::uint64_t seen = 0;
    for (int i = 0; i < kBuckets; ++i) {
      seen += counts_[static_cast<std::size_t>(i)];
      if (seen >= rank) return std::min<std::int64_t>(static_cast<std::int64_t>(bucket_upper(i)), max_);
    }
    return max_;
  }

  // Bucket layout, public for tests.
  static constexpr int bucket_of(std::uint64_t v) noexcept {
    if (v < static_cast<std::uint64_t>(kLinear)) return static_cast<int>(v);
    int e = 63 - __builtin_clzll(v);  // floor(log2 v) >= 6
    if (e > kMaxExponent) return kBuckets - 1;
    const int sub = static_cast<int>((v >> (e - kSubBits)) & (kSub - 1));
    return kLinear + (e - 6) * kSub + sub;
  }
  static constexpr std::uint64_t bucket_lower(int b) noexcept {
    if (b < kLinear) return static_cast<std::uint64_t>(b);
    const int e = 6 + (b - kLinear) / kSub;
    const int sub = (b - kLinear) % kSub;
    return (static_cast<std::uint64_t>(kSub + sub)) << (e - kSubBits);
  }
  static constexpr std::uint64_t bucket_upper(int b) noexcept {
    if (b < kLinear) return static_cast<std::uint64_t>(b);
    if (b == kBuckets - 1) return std::numeric_limits<std::int64_t>::max();
    const int e = 6 + (b - kLinear) / kSub;
    return bucket_lower(b) + ((std::uint64_t{1} << (e - kSubBits)) - 1);
  }

 private:
  std::array<std::uint64_t, kBuckets> counts_{};
  std::uint64_t count_ = 0;
  std::uint64_t negative_ = 0;
  std::int64_t min_ = 0;
  std::int64_t max_ = 0;
  double sum_ = 0.0;
};

// The percentiles the loop reports.
struct TimingSummary {
  std::uint64_t count = 0;
  std::int64_t p50_ns = 0, p90_ns = 0, p99_ns = 0, p999_ns = 0, max_ns = 0, min_ns = 0;
  double mean_ns = 0.0;
};

inline TimingSummary summarize(const TimingHistogram& h) noexcept {
  TimingSummary s;
  s.count = h.count();
  s.p50_ns = h.percentile(0.50);
  s.p90_ns = h.percentile(0.90);
  s.p99_ns = h.percentile(0.99);
  s.p999_ns = h.percentile(0.999);
  s.max_ns = h.max();
  s.min_ns = h.min();
  s.mean_ns = h.mean();
  return s;
}

}  // namespace endo::haptics
