// Skill metrics: analytic cases for each metric, SPARC's known answer
// (VERIFICATION.md I), the FFT against a direct DFT.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "trainer/metrics.h"

namespace endo::trainer {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDt = 1e-3;

std::vector<Sample> idle_stream(int n) {
  std::vector<Sample> s(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) s[static_cast<std::size_t>(i)].time = i * kDt;
  return s;
}

TEST(Sparc, GaussianBumpKnownAnswer) {
  // VERIFICATION.md I: speed exp(−5t²) on t ∈ [−1, 1) at 100 Hz → −1.41403.
  std::vector<double> v;
  for (int i = 0; i < 200; ++i) {
    const double t = -1.0 + i / 100.0;
    v.push_back(std::exp(-5.0 * t * t));
  }
  const double s = sparc(v, 100.0);
  EXPECT_NEAR(s, -1.41403, 1e-5);
  // Normalised spectrum: the amplitude of the profile does not matter.
  std::vector<double> scaled = v;
  for (double& x : scaled) x *= 0.037;
  EXPECT_NEAR(sparc(scaled, 100.0), s, 1e-12);
}

TEST(Sparc, TwoBumpsAreLessSmoothThanOne) {
  std::vector<double> one, two;
  for (int i = 0; i < 200; ++i) {
    const double t = -1.0 + i / 100.0;
    one.push_back(std::exp(-5.0 * t * t));
    two.push_back(std::exp(-40.0 * (t + 0.4) * (t + 0.4)) + std::exp(-40.0 * (t - 0.4) * (t - 0.4)));
  }
  const double s1 = sparc(one, 100.0), s2 = sparc(two, 100.0);
  EXPECT_LT(s2, s1 - 0.5) << "one bump " << s1 << ", two bumps " << s2;
  // A jerky profile (the bump with 8 Hz tremor) is less smooth still than the bump.
  std::vector<double> jerky = one;
  for (int i = 0; i < 200; ++i) jerky[static_cast<std::size_t>(i)] *= 1.0 + 0.3 * std::sin(2.0 * kPi * 8.0 * i / 100.0);
  EXPECT_LT(sparc(jerky, 100.0), s1 - 0.5);
}

TEST(Sparc, DegenerateInputsAreNaN) {
  EXPECT_TRUE(std::isnan(sparc({}, 100.0)));
  EXPECT_TRUE(std::isnan(sparc({1.0}, 100.0)));
  EXPECT_TRUE(std::isnan(sparc(std::vector<double>(50, 0.0), 100.0)));
}

TEST(Fft, MatchesDirectDft) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::size_t n = 64;
  std::vector<double> re(n), im(n);
  for (std::size_t i = 0; i < n; ++i) re[i] = u(rng), im[i] = u(rng);
  std::vector<double> fr = re, fi = im;
  fft_radix2(fr, fi);
  for (std::size_t k = 0; k < n; ++k) {
    double sr = 0.0, si = 0.0;
    for (std::size_t j = 0; j < n; ++j) {
      const double a = -2.0 * kPi * static_cast<double>(j * k) / static_cast<double>(n);
      sr += re[j] * std::cos(a) - im[j] * std::sin(a);
      si += re[j] * std::sin(a) + im[j] * std::cos(a);
    }
    EXPECT_NEAR(fr[k], sr, 1e-12);
    EXPECT_NEAR(fi[k], si, 1e-12);
  }
}

TEST(Percentile, KnownSequences) {
  std::vector<double> v;
  for (int i = 100; i >= 1; --i) v.push_back(i);  // unsorted input
  EXPECT_DOUBLE_EQ(percentile(v, 0.95), 95.05);   // 1 + 0.95·99
  EXPECT_DOUBLE_EQ(percentile(v, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(percentile(v, 1.0), 100.0);
  EXPECT_DOUBLE_EQ(percentile({1.0, 2.0, 3.0, 4.0}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(percentile({7.0}, 0.95), 7.0);
  EXPECT_TRUE(std::isnan(percentile({}, 0.5)));
}

TEST(Metrics, ConstantSpeedStraightPath) {
  // v = 12 mm/s along (1, 2, 2)/3 for 1000 samples: path length v·(N − 1)·dt,
  // procedure time N·dt, no idle time.
  const double v = 0.012;
  const int n = 1000;
  std::vector<Sample> s = idle_stream(n);
  for (int i = 0; i < n; ++i) {
    Sample& x = s[static_cast<std::size_t>(i)];
    const double d = v * x.time;
    x.tip_position = {0.01 + d / 3.0, -0.02 + 2.0 * d / 3.0, 0.03 + 2.0 * d / 3.0};
    x.tip_speed = v;
  }
  MetricParams p;
  const Metrics m = compute_metrics(s, p);
  EXPECT_NEAR(m.path_length, v * (n - 1) * kDt, 1e-14);
  EXPECT_NEAR(m.procedure_time, n * kDt, 1e-12);
  EXPECT_EQ(m.idle_time, 0.0);
  EXPECT_EQ(m.wall_contact_count, 0.0);
  EXPECT_EQ(m.cathsim_safety, 1.0);
  EXPECT_EQ(m.target_reached, 0.0);
  EXPECT_TRUE(std::isnan(m.time_to_target));
}

TEST(Metrics, SquareWaveContacts) {
  // 10 periods of 100 samples: in contact for the first 30 of each, with
  // forces cycling 0.5, 1.0, 1.5 N (10 × 10 samples each); 0 N otherwise.
  const int n = 1000;
  std::vector<Sample> s = idle_stream(n);
  for (int i = 0; i < n; ++i) {
    Sample& x = s[static_cast<std::size_t>(i)];
    const int phase = i % 100;
    if (phase < 30) {
      x.contact_count = 3;
      x.contact_force = 0.5 * (1 + phase / 10);
    }
  }
  MetricParams p;
  p.max_force = 1.2;
  p.perforation_force = 1.4;
  p.perforation_dwell = 0.011;  // each 1.5 N run lasts 10 ms: never a perforation
  Metrics m = compute_metrics(s, p);
  EXPECT_EQ(m.wall_contact_count, 10.0);
  EXPECT_NEAR(m.wall_contact_time, 0.3, 1e-12);
  EXPECT_NEAR(m.mean_contact_force, 1.0, 1e-12);
  // 300 contact forces: 100 each of 0.5, 1.0, 1.5; type-7 p95 at h = 284.05 → 1.5.
  EXPECT_DOUBLE_EQ(m.p95_contact_force, 1.5);
  EXPECT_DOUBLE_EQ(m.max_contact_force, 1.5);
  EXPECT_NEAR(m.over_force_limit_time, 0.1, 1e-12);  // the 1.5 N samples
  EXPECT_EQ(m.suspected_perforations, 0.0);
  EXPECT_EQ(m.cathsim_safety, 1.0);                  // nothing above 2 N
  const std::vector<Event> ev = detect_events(s, p);
  int onsets = 0, ends = 0, limits = 0;
  for (const Event& e : ev) {
    onsets += e.kind == EventKind::ContactOnset;
    ends += e.kind == EventKind::ContactEnd;
    limits += e.kind == EventKind::ForceLimitExceeded;
  }
  EXPECT_EQ(onsets, 10);
  EXPECT_EQ(ends, 10);
  EXPECT_EQ(limits, 10);
  EXPECT_NEAR(ev.front().time, 0.0, 1e-15);
  EXPECT_EQ(ev.front().kind, EventKind::ContactOnset);
  // A dwell the 1.5 N runs reach: one suspected perforation per period.
  p.perforation_dwell = 0.010;
  EXPECT_EQ(compute_metrics(s, p).suspected_perforations, 10.0);
}

TEST(Metrics, PerforationEpisodesNeedTheDwell) {
  // Runs of 2.5 N for 50, 150, 99 and 100 samples, separated by 0 N; dwell 0.1 s.
  std::vector<Sample> s = idle_stream(800);
  auto run = [&](int from, int len) {
    for (int i = from; i < from + len; ++i) {
      s[static_cast<std::size_t>(i)].contact_force = 2.5;
      s[static_cast<std::size_t>(i)].contact_count = 1;
    }
  };
  run(10, 50);
  run(100, 150);
  run(300, 99);
  run(500, 100);
  MetricParams p;
  p.max_force = 1.0;
  p.perforation_force = 2.0;
  p.perforation_dwell = 0.1;
  const Metrics m = compute_metrics(s, p);
  EXPECT_EQ(m.suspected_perforations, 2.0);
  EXPECT_NEAR(m.over_force_limit_time, 0.399, 1e-12);
  // CathSim: 399 of 800 steps above 2 N.
  EXPECT_NEAR(m.cathsim_safety, 1.0 - 399.0 / 800.0, 1e-15);
  int perforations = 0;
  for (const Event& e : detect_events(s, p)) perforations += e.kind == EventKind::SuspectedPerforation;
  EXPECT_EQ(perforations, 2);
}

TEST(Metrics, IdleTimeOfAPiecewiseProfile) {
  // 0–0.2 s at rest, 0.2–0.5 s at 5 mm/s, 0.5–0.6 s at 0.5 mm/s (below the
  // 1 mm/s idle speed), 0.6–1.0 s at 10 mm/s → idle 0.3 s.
  std::vector<Sample> s = idle_stream(1000);
  for (int i = 0; i < 1000; ++i) {
    double v = 0.0;
    if (i >= 200 && i < 500) v = 5e-3;
    else if (i >= 500 && i < 600) v = 0.5e-3;
    else if (i >= 600) v = 10e-3;
    s[static_cast<std::size_t>(i)].tip_speed = v;
  }
  MetricParams p;
  p.idle_speed = 1e-3;
  EXPECT_NEAR(compute_metrics(s, p).idle_time, 0.3, 1e-12);
}

TEST(Metrics, GradesFluoroscopyContrastAndTarget) {
  std::vector<Sample> s = idle_stream(1000);
  for (int i = 0; i < 1000; ++i) {
    Sample& x = s[static_cast<std::size_t>(i)];
    if (i >= 100 && i < 200) x.grade = anatomy::Grade::Warning;
    if (i >= 300 && i < 350) x.grade = anatomy::Grade::Dangerous;
    if (i >= 350 && i < 370) x.grade = anatomy::Grade::Outside;
    x.fluoroscopy_on = i >= 400 && i < 650;          // 0.25 s
    x.contrast_flow = i >= 500 && i < 1000 ? 2e-6 : 0.0;  // 2 mL/s for 0.5 s = 1 mL
    x.target_distance = (1000 - i) * 1e-5;            // 10 mm → 0.01 mm
  }
  MetricParams p;
  p.target_radius = 4.0005e-3;  // first reached at i = 600 (4.00 mm)
  const Metrics m = compute_metrics(s, p);
  EXPECT_NEAR(m.warning_time, 0.1, 1e-12);
  EXPECT_NEAR(m.dangerous_time, 0.07, 1e-12);
  EXPECT_NEAR(m.fluoroscopy_time, 0.25, 1e-12);
  EXPECT_NEAR(m.contrast_volume, 1e-6, 1e-18);
  EXPECT_EQ(m.target_reached, 1.0);
  EXPECT_NEAR(m.time_to_target, 0.6, 1e-12);
  const std::vector<Event> ev = detect_events(s, p);
  int grade_changes = 0, targets = 0, fluoro = 0, contrast = 0;
  for (const Event& e : ev) {
    grade_changes += e.kind == EventKind::GradeChange;
    targets += e.kind == EventKind::TargetReached;
    fluoro += e.kind == EventKind::FluoroscopyOn || e.kind == EventKind::FluoroscopyOff;
    contrast += e.kind == EventKind::ContrastStart || e.kind == EventKind::ContrastEnd;
  }
  EXPECT_EQ(grade_changes, 5);  // S→W, W→S, S→D, D→O, O→S
  EXPECT_EQ(targets, 1);
  EXPECT_EQ(fluoro, 2);
  EXPECT_EQ(contrast, 1);       // starts at 0.5 s, still flowing at the end
  for (std::size_t i = 1; i < ev.size(); ++i) EXPECT_LE(ev[i - 1].time, ev[i].time);
}

TEST(Metrics, SessionSparcUsesTheDecimatedSpeed) {
  // The VERIFICATION I bump recorded at 1 kHz (2000 samples): block-averaged to
  // 100 Hz, each 10-sample block's mean of exp(−5t²) differs from the
  // centre value by O(h²); SPARC stays within 1e-2 of −1.41403.
  std::vector<Sample> s = idle_stream(2000);
  for (int i = 0; i < 2000; ++i) {
    const double t = -1.0 + i * kDt;
    s[static_cast<std::size_t>(i)].tip_speed = 0.02 * std::exp(-5.0 * t * t);
  }
  const Metrics m = compute_metrics(s, MetricParams{});
  EXPECT_NEAR(m.sparc, -1.41403, 1e-2);
  EXPECT_TRUE(std::isnan(compute_metrics(idle_stream(500), MetricParams{}).sparc));
}

TEST(Metrics, CatalogueNamesResolve) {
  for (const MetricInfo& info : metric_catalogue()) {
    ASSERT_EQ(find_metric(info.name), &info);
    EXPECT_GT(info.to_si, 0.0);
  }
  EXPECT_EQ(find_metric("path_length_m"), nullptr);
  Metrics m;
  m.path_length = 0.25;
  EXPECT_EQ(m.*(find_metric("path_length_mm")->member), 0.25);
}

}  // namespace
}  // namespace endo::trainer
