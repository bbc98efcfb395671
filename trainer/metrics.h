// Skill metrics over a recorded session (issue 6 item 5): pure functions of the
// session's sample stream, one Sample per 1 ms step.
//
// The metrics are the ones the literature and the commercial simulators report
// (REFERENCES.md "Skill metrics"): procedure time, fluoroscopy time, contrast
// volume, tip path length, wall contacts (count of onsets, total duration),
// contact force (mean, 95th percentile, max), time in the warning and dangerous
// grades of seed 0 eq. 4, time with force above the scenario's limit,
// suspected perforations, target reached and time to reach it, idle time, SPARC
// smoothness of the tip speed (Balasubramanian et al. 2012, 2015) and CathSim's
// "safety" (1 − fraction of steps with force > 2 N).
//
// Time bookkeeping: sample i stands for the interval [t_i, t_{i+1}); the last
// sample stands for one sample_period. A duration "while X" is the sum of the
// intervals of the samples where X holds. Units: SI (s, m, m/s, N, m³, m³/s).
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "engine/anatomy/grading.h"

namespace endo::trainer {

// One step's record: the device input and what the step produced.
struct Sample {
  double time = 0.0;                         // s, simulated time of the step; the sample covers [time, next time)
  double insertion = 0.0;                    // m, device input: insertion depth of the wire
  double rotation = 0.0;                     // rad, device input: axial rotation of the wire
  std::array<double, 3> tip_position{};      // m, LPS
  double tip_speed = 0.0;                    // m/s, |d tip / dt|
  double feedback_force = 0.0;               // N, magnitude of the force sent to the device
  double contact_force = 0.0;                // N, sum of the wall contact force magnitudes on the wire
  std::int32_t contact_count = 0;            // nodes in contact with the wall
  anatomy::Grade grade = anatomy::Grade::Safe;  // of the tip (seed 0 eq. 4)
  bool fluoroscopy_on = false;
  double contrast_flow = 0.0;                // m³/s, contrast injection rate
  double target_distance = std::numeric_limits<double>::infinity();  // m, tip to the active target point
};

enum class EventKind : std::uint8_t {
  ContactOnset,          // contact_count goes from 0 to > 0 (value: contact_count)
  ContactEnd,            // contact_count goes back to 0
  GradeChange,           // value: the new grade (anatomy::Grade as int)
  ForceLimitExceeded,    // contact_force rises above the scenario's limit (magnitude: force)
  SuspectedPerforation,  // contact_force above the perforation force for the dwell (magnitude: peak)
  TargetReached,         // first time target_distance ≤ success radius (magnitude: distance)
  FluoroscopyOn,
  FluoroscopyOff,
  ContrastStart,
  ContrastEnd,
};
const char* event_kind_name(EventKind kind);

struct Event {
  double time = 0.0;     // s
  EventKind kind = EventKind::ContactOnset;
  std::int32_t value = 0;
  double magnitude = 0.0;
};

// What the metrics need from the scenario (SI).
struct MetricParams {
  double sample_period = 1e-3;        // s, the step (duration of the last sample)
  double max_force = 1.0;             // N, scenario limit (limits.max_force_n)
  double perforation_force = 2.0;     // N (limits.perforation_force_n)
  double perforation_dwell = 0.1;     // s (limits.perforation_dwell_s)
  double target_radius = 0.0;         // m, success radius of the active target
  double idle_speed = 1e-3;           // m/s, tip slower than this counts as idle
  double cathsim_force = 2.0;         // N, CathSim's safety threshold
  // SPARC: the tip speed is block-averaged to this rate before the spectrum
  // (the cut-off 10 Hz is far below its Nyquist frequency; keeps the FFT of a
  // long session small). 0 keeps the stream's own rate.
  double sparc_rate = 100.0;          // Hz
};

// Every metric in SI. NaN = not defined (e.g. time_to_target when never reached,
// SPARC of a motionless session).
struct Metrics {
  double procedure_time = 0.0;        // s
  double fluoroscopy_time = 0.0;      // s
  double contrast_volume = 0.0;       // m³
  double path_length = 0.0;           // m, Σ |tip_{i+1} − tip_i|
  double wall_contact_count = 0.0;    // onsets of contact
  double wall_contact_time = 0.0;     // s
  double mean_contact_force = 0.0;    // N, over the samples in contact (0 if none)
  double p95_contact_force = 0.0;     // N, over the samples in contact
  double max_contact_force = 0.0;     // N
  double warning_time = 0.0;          // s, tip in the Warning grade
  double dangerous_time = 0.0;        // s, tip in the Dangerous grade or outside r_p
  double over_force_limit_time = 0.0; // s, contact_force > max_force
  double suspected_perforations = 0.0;  // episodes: contact_force > perforation_force for ≥ dwell
  double target_reached = 0.0;        // 1 or 0
  double time_to_target = std::numeric_limits<double>::quiet_NaN();  // s from the first sample
  double idle_time = 0.0;             // s, tip_speed < idle_speed
  double sparc = std::numeric_limits<double>::quiet_NaN();           // dimensionless, ≤ 0
  double cathsim_safety = 1.0;        // 1 − fraction of samples with contact_force > cathsim_force
};

Metrics compute_metrics(const std::vector<Sample>& samples, const MetricParams& params);

// Events derived from the stream, in time order (the same rules as the metrics).
std::vector<Event> detect_events(const std::vector<Sample>& samples, const MetricParams& params);

// The most events one sample can produce (contact onset or end, grade change,
// force limit, suspected perforation, target reached, fluoroscopy, contrast).
inline constexpr std::size_t kMaxEventsPerSample = 7;

// detect_events as a stream, for the haptic thread (trivially copyable, no
// allocation, noexcept). A sample's interval is [t_i, t_{i+1}), so its events
// are known once the next sample arrives: push(s_{i+1}) writes the events of
// s_i, finish() those of the last sample (interval sample_period). Pushing a
// stream and finishing gives detect_events' list exactly, in the same order.
class EventDetector {
 public:
  explicit EventDetector(const MetricParams& params) noexcept;
  // Returns the number of events written to out[0..kMaxEventsPerSample).
  std::size_t push(const Sample& sample, Event* out) noexcept;
  std::size_t finish(Event* out) noexcept;  // once, after the last push

 private:
  std::size_t process(const Sample& x, double dt, Event* out) noexcept;
  MetricParams params_;
  double dwell_;
  Sample pending_, prev_;
  bool have_pending_ = false, have_prev_ = false;
  double perforation_run_ = 0.0;
  bool perforation_reported_ = false;
  bool target_reported_ = false;
};

// compute_metrics as a stream (the session thread): add() the samples in
// order, then finish(). The result is compute_metrics' bit for bit (the same
// sums in the same order). Memory: 8 bytes per sample in contact (the p95
// needs them all) and 8 per SPARC block (sparc_rate), not the samples.
class MetricsAccumulator {
 public:
  explicit MetricsAccumulator(const MetricParams& params);
  void add(const Sample& sample);
  Metrics finish();  // once
  std::size_t count() const noexcept { return count_; }

 private:
  void process(const Sample& x, double dt);
  MetricParams params_;
  double dwell_;
  std::size_t block_;
  Metrics m_;
  Sample pending_, prev_;
  bool have_pending_ = false, have_prev_ = false;
  double first_time_ = 0.0;
  std::size_t count_ = 0;
  std::vector<double> contact_forces_;
  std::size_t cathsim_unsafe_ = 0;
  double perforation_run_ = 0.0;
  bool perforation_counted_ = false;
  std::vector<double> speed_blocks_;
  double block_sum_ = 0.0;
  std::size_t block_fill_ = 0;
};

// Metric names as used in scenario rubrics, with the file unit in the name
// (e.g. "path_length_mm"), the factor file unit → SI, and the getter.
struct MetricInfo {
  const char* name;
  double to_si;              // multiply a file-unit value by this to get SI
  double Metrics::*member;
  const char* description;
};
const std::vector<MetricInfo>& metric_catalogue();
const MetricInfo* find_metric(const std::string& name);

// SPARC, the spectral arc length (Balasubramanian, Melendez-Calderon & Burdet
// 2012, "A robust and sensitive metric for quantifying movement smoothness",
// IEEE TBME 59(8); Balasubramanian et al. 2015, "On the analysis of movement
// smoothness", J NeuroEng Rehabil 12:112, eq. 6–7):
//   V̂(ω) = |FFT(v, N_pad)| / max|FFT|,  N_pad = 2^(⌈log₂N⌉ + pad_level)
//   ω_c  = the band from the first to the last bin with V̂ ≥ amplitude_threshold
//          among the bins with ω ≤ max_cutoff
//   SPARC = −Σ sqrt( (Δω/(ω_c,hi − ω_c,lo))² + (ΔV̂)² ) over that band.
// speed: samples at sample_rate (Hz). Returns NaN for fewer than 2 samples or a
// zero profile.
double sparc(const std::vector<double>& speed, double sample_rate, double max_cutoff_hz = 10.0,
             double amplitude_threshold = 0.05, int pad_level = 4);

// In-place iterative radix-2 FFT (Cooley & Tukey 1965), forward, no scaling;
// re/im have a power-of-two length.
void fft_radix2(std::vector<double>& re, std::vector<double>& im);

// Percentile by linear interpolation between order statistics (Hyndman & Fan
// 1996, definition 7: h = (n − 1) p), p in [0, 1]; NaN for an empty input.
double percentile(std::vector<double> values, double p);

}  // namespace endo::trainer
