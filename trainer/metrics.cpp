// Skill metrics over a session's sample stream (see metrics.h).
#include "trainer/metrics.h"

#include <algorithm>
#include <cmath>

namespace endo::trainer {

namespace {

constexpr double kPi = 3.14159265358979323846;

// Time stamps are sums of 1 ms steps, so a run of exactly dwell/step samples
// may add up to a hair less than the dwell: compare with a relative 1e-9.
double dwell_with_tolerance(const MetricParams& p) { return p.perforation_dwell * (1.0 - 1e-9); }

bool in_contact(const Sample& s) { return s.contact_count > 0; }

double distance(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

}  // namespace

const char* event_kind_name(EventKind kind) {
  switch (kind) {
    case EventKind::ContactOnset: return "contact_onset";
    case EventKind::ContactEnd: return "contact_end";
    case EventKind::GradeChange: return "grade_change";
    case EventKind::ForceLimitExceeded: return "force_limit_exceeded";
    case EventKind::SuspectedPerforation: return "suspected_perforation";
    case EventKind::TargetReached: return "target_reached";
    case EventKind::FluoroscopyOn: return "fluoroscopy_on";
    case EventKind::FluoroscopyOff: return "fluoroscopy_off";
    case EventKind::ContrastStart: return "contrast_start";
    case EventKind::ContrastEnd: return "contrast_end";
  }
  return "unknown";
}

void fft_radix2(std::vector<double>& re, std::vector<double>& im) {
  const std::size_t n = re.size();
  // Bit-reversal permutation.
  for (std::size_t i = 1, j = 0; i < n; ++i) {
    std::size_t bit = n >> 1;
    for (; j & bit; bit >>= 1) j ^= bit;
    j ^= bit;
    if (i < j) {
      std::swap(re[i], re[j]);
      std::swap(im[i], im[j]);
    }
  }
  // Butterflies; twiddles w_len^k = exp(−2πi k/len) computed directly per k
  // (cos/sin of the exact angle, no accumulated recurrence error).
  for (std::size_t len = 2; len <= n; len <<= 1) {
    const std::size_t half = len >> 1;
    for (std::size_t k = 0; k < half; ++k) {
      const double angle = -2.0 * kPi * static_cast<double>(k) / static_cast<double>(len);
      const double wr = std::cos(angle), wi = std::sin(angle);
      for (std::size_t i = k; i < n; i += len) {
        const std::size_t j = i + half;
        const double xr = re[j] * wr - im[j] * wi;
        const double xi = re[j] * wi + im[j] * wr;
        re[j] = re[i] - xr;
        im[j] = im[i] - xi;
        re[i] += xr;
        im[i] += xi;
      }
    }
  }
}

double sparc(const std::vector<double>& speed, double sample_rate, double max_cutoff_hz,
             double amplitude_threshold, int pad_level) {
  const std::size_t n = speed.size();
  if (n < 2 || !(sample_rate > 0.0)) return std::numeric_limits<double>::quiet_NaN();
  int log2n = 0;
  while ((std::size_t{1} << log2n) < n) ++log2n;
  const std::size_t nfft = std::size_t{1} << (log2n + pad_level);
  std::vector<double> re(nfft, 0.0), im(nfft, 0.0);
  std::copy(speed.begin(), speed.end(), re.begin());
  fft_radix2(re, im);
  // Only the bins up to the cut-off matter; the maximum of a real signal's
  // magnitude spectrum over all bins equals its maximum over the first half.
  std::vector<double> mag(nfft / 2 + 1);
  double peak = 0.0;
  for (std::size_t k = 0; k < mag.size(); ++k) {
    mag[k] = std::hypot(re[k], im[k]);
    peak = std::max(peak, mag[k]);
  }
  if (!(peak > 0.0)) return std::numeric_limits<double>::quiet_NaN();
  const double df = sample_rate / static_cast<double>(nfft);
  std::size_t last_bin = 0;  // largest k with k·df ≤ cut-off
  while (last_bin + 1 < mag.size() && static_cast<double>(last_bin + 1) * df <= max_cutoff_hz) ++last_bin;
  // Adaptive cut-off (Balasubramanian 2015, eq. 7): first and last bin with
  // normalised magnitude ≥ the threshold.
  std::size_t lo = last_bin + 1, hi = 0;
  for (std::size_t k = 0; k <= last_bin; ++k) {
    if (mag[k] / peak >= amplitude_threshold) {
      lo = std::min(lo, k);
      hi = k;
    }
  }
  if (lo > hi) return std::numeric_limits<double>::quiet_NaN();
  if (lo == hi) return 0.0;
  const double band = static_cast<double>(hi - lo) * df;
  double arc = 0.0;
  for (std::size_t k = lo; k < hi; ++k) {
    const double dw = df / band;
    const double dv = (mag[k + 1] - mag[k]) / peak;
    arc += std::sqrt(dw * dw + dv * dv);
  }
  return -arc;
}

double percentile(std::vector<double> values, double p) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(values.begin(), values.end());
  const double h = (static_cast<double>(values.size()) - 1.0) * std::clamp(p, 0.0, 1.0);
  const std::size_t i = static_cast<std::size_t>(std::floor(h));
  if (i + 1 >= values.size()) return values.back();
  return values[i] + (h - static_cast<double>(i)) * (values[i + 1] - values[i]);
}

MetricsAccumulator::MetricsAccumulator(const MetricParams& p) : params_(p), dwell_(dwell_with_tolerance(p)), block_(1) {
  if (p.sparc_rate > 0.0 && p.sample_period > 0.0)
    block_ = std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(1.0 / (p.sample_period * p.sparc_rate))));
}

void MetricsAccumulator::add(const Sample& x) {
  if (have_pending_) process(pending_, x.time - pending_.time);
  else first_time_ = x.time;
  pending_ = x;
  have_pending_ = true;
}

// Sample x (standing for dt), with prev_ the one before it.
void MetricsAccumulator::process(const Sample& x, double dt) {
  const MetricParams& p = params_;
  Metrics& m = m_;
  m.procedure_time += dt;
  if (x.fluoroscopy_on) m.fluoroscopy_time += dt;
  m.contrast_volume += x.contrast_flow * dt;
  if (have_prev_) m.path_length += distance(prev_.tip_position, x.tip_position);
  if (in_contact(x)) {
    if (!have_prev_ || !in_contact(prev_)) m.wall_contact_count += 1.0;
    m.wall_contact_time += dt;
    contact_forces_.push_back(x.contact_force);
  }
  m.max_contact_force = std::max(m.max_contact_force, x.contact_force);
  if (x.grade == anatomy::Grade::Warning) m.warning_time += dt;
  if (x.grade == anatomy::Grade::Dangerous || x.grade == anatomy::Grade::Outside) m.dangerous_time += dt;
  if (x.contact_force > p.max_force) m.over_force_limit_time += dt;
  // Suspected perforation: one count per episode of force above the
  // perforation force that lasts at least the dwell (the sample that
  // completes the dwell is included in it).
  if (x.contact_force > p.perforation_force) {
    perforation_run_ += dt;
    if (!perforation_counted_ && perforation_run_ >= dwell_) {
      m.suspected_perforations += 1.0;
      perforation_counted_ = true;
    }
  } else {
    perforation_run_ = 0.0;
    perforation_counted_ = false;
  }
  if (m.target_reached == 0.0 && x.target_distance <= p.target_radius) {
    m.target_reached = 1.0;
    m.time_to_target = x.time - first_time_;
  }
  if (x.tip_speed < p.idle_speed) m.idle_time += dt;
  if (x.contact_force > p.cathsim_force) ++cathsim_unsafe_;
  // SPARC input: the tip speed block-averaged to sparc_rate (whole blocks only).
  block_sum_ += x.tip_speed;
  if (++block_fill_ == block_) {
    speed_blocks_.push_back(block_sum_ / static_cast<double>(block_));
    block_sum_ = 0.0;
    block_fill_ = 0;
  }
  ++count_;
  prev_ = x;
  have_prev_ = true;
}

Metrics MetricsAccumulator::finish() {
  if (have_pending_) {
    process(pending_, params_.sample_period);
    have_pending_ = false;
  }
  Metrics m = m_;
  if (count_ == 0) {
    m.sparc = std::numeric_limits<double>::quiet_NaN();
    return m;
  }
  if (!contact_forces_.empty()) {
    double sum = 0.0;
    for (double f : contact_forces_) sum += f;
    m.mean_contact_force = sum / static_cast<double>(contact_forces_.size());
    m.p95_contact_force = percentile(std::move(contact_forces_), 0.95);
  }
  // CathSim (Jianu et al. 2024): safety = 1 − (steps with force > 2 N) / steps.
  m.cathsim_safety = 1.0 - static_cast<double>(cathsim_unsafe_) / static_cast<double>(count_);
  // SPARC of the tip speed, block-averaged to sparc_rate.
  m.sparc = sparc(speed_blocks_, 1.0 / (params_.sample_period * static_cast<double>(block_)));
  return m;
}

Metrics compute_metrics(const std::vector<Sample>& s, const MetricParams& p) {
  MetricsAccumulator acc(p);
  for (const Sample& x : s) acc.add(x);
  return acc.finish();
}

EventDetector::EventDetector(const MetricParams& p) noexcept : params_(p), dwell_(dwell_with_tolerance(p)) {}

std::size_t EventDetector::push(const Sample& x, Event* out) noexcept {
  std::size_t n = 0;
  if (have_pending_) n = process(pending_, x.time - pending_.time, out);
  pending_ = x;
  have_pending_ = true;
  return n;
}

std::size_t EventDetector::finish(Event* out) noexcept {
  if (!have_pending_) return 0;
  have_pending_ = false;
  return process(pending_, params_.sample_period, out);
}

// The events of sample x (standing for dt), with prev_ the one before it.
std::size_t EventDetector::process(const Sample& x, double dt, Event* ev) noexcept {
  const MetricParams& p = params_;
  const Sample* prev = have_prev_ ? &prev_ : nullptr;
  std::size_t n = 0;
  const bool was_contact = prev && in_contact(*prev);
  if (in_contact(x) && !was_contact) ev[n++] = {x.time, EventKind::ContactOnset, x.contact_count, x.contact_force};
  if (!in_contact(x) && was_contact) ev[n++] = {x.time, EventKind::ContactEnd, 0, 0.0};
  if (prev && x.grade != prev->grade) ev[n++] = {x.time, EventKind::GradeChange, static_cast<std::int32_t>(x.grade), 0.0};
  if (x.contact_force > p.max_force && !(prev && prev->contact_force > p.max_force))
    ev[n++] = {x.time, EventKind::ForceLimitExceeded, 0, x.contact_force};
  if (x.contact_force > p.perforation_force) {
    perforation_run_ += dt;
    if (!perforation_reported_ && perforation_run_ >= dwell_) {
      ev[n++] = {x.time, EventKind::SuspectedPerforation, 0, x.contact_force};
      perforation_reported_ = true;
    }
  } else {
    perforation_run_ = 0.0;
    perforation_reported_ = false;
  }
  if (!target_reported_ && x.target_distance <= p.target_radius) {
    ev[n++] = {x.time, EventKind::TargetReached, 0, x.target_distance};
    target_reported_ = true;
  }
  const bool was_fluoro = prev && prev->fluoroscopy_on;
  if (x.fluoroscopy_on != was_fluoro && (prev || x.fluoroscopy_on))
    ev[n++] = {x.time, x.fluoroscopy_on ? EventKind::FluoroscopyOn : EventKind::FluoroscopyOff, 0, 0.0};
  const bool flow = x.contrast_flow > 0.0, was_flow = prev && prev->contrast_flow > 0.0;
  if (flow != was_flow && (prev || flow))
    ev[n++] = {x.time, flow ? EventKind::ContrastStart : EventKind::ContrastEnd, 0, x.contrast_flow};
  prev_ = x;
  have_prev_ = true;
  return n;
}

std::vector<Event> detect_events(const std::vector<Sample>& s, const MetricParams& p) {
  std::vector<Event> ev;
  EventDetector detector(p);
  Event buf[kMaxEventsPerSample];
  for (const Sample& x : s) {
    const std::size_t n = detector.push(x, buf);
    ev.insert(ev.end(), buf, buf + n);
  }
  const std::size_t n = detector.finish(buf);
  ev.insert(ev.end(), buf, buf + n);
  return ev;
}

const std::vector<MetricInfo>& metric_catalogue() {
  static const std::vector<MetricInfo> catalogue = {
      {"procedure_time_s", 1.0, &Metrics::procedure_time, "duration of the session"},
      {"fluoroscopy_time_s", 1.0, &Metrics::fluoroscopy_time, "time with fluoroscopy on"},
      {"contrast_ml", 1e-6, &Metrics::contrast_volume, "contrast volume injected"},
      {"path_length_mm", 1e-3, &Metrics::path_length, "tip path length"},
      {"wall_contact_count", 1.0, &Metrics::wall_contact_count, "onsets of wall contact"},
      {"wall_contact_time_s", 1.0, &Metrics::wall_contact_time, "time in wall contact"},
      {"mean_contact_force_n", 1.0, &Metrics::mean_contact_force, "mean contact force while in contact"},
      {"p95_contact_force_n", 1.0, &Metrics::p95_contact_force, "95th percentile of the contact force while in contact"},
      {"max_contact_force_n", 1.0, &Metrics::max_contact_force, "largest contact force"},
      {"warning_time_s", 1.0, &Metrics::warning_time, "tip time in the warning grade"},
      {"dangerous_time_s", 1.0, &Metrics::dangerous_time, "tip time in the dangerous grade (or outside r_p)"},
      {"over_force_limit_time_s", 1.0, &Metrics::over_force_limit_time, "time with contact force above limits.max_force_n"},
      {"suspected_perforations", 1.0, &Metrics::suspected_perforations, "episodes above limits.perforation_force_n for limits.perforation_dwell_s"},
      {"target_reached", 1.0, &Metrics::target_reached, "1 when the tip came within the target's success radius"},
      {"time_to_target_s", 1.0, &Metrics::time_to_target, "time until the target was reached"},
      {"idle_time_s", 1.0, &Metrics::idle_time, "time with the tip slower than the idle speed"},
      {"sparc", 1.0, &Metrics::sparc, "spectral arc length of the tip speed (≤ 0; closer to 0 is smoother)"},
      {"cathsim_safety", 1.0, &Metrics::cathsim_safety, "1 − fraction of steps with contact force > 2 N (CathSim)"},
  };
  return catalogue;
}

const MetricInfo* find_metric(const std::string& name) {
  for (const MetricInfo& m : metric_catalogue())
    if (name == m.name) return &m;
  return nullptr;
}

}  // namespace endo::trainer
