#include "trainer/skill_runs.h"

#include <algorithm>
#include <cmath>

#include "engine/error.h"

namespace endo::trainer {

namespace {

constexpr double kHandSpeed = 0.05;                 // m/s
constexpr double kHandRotation = std::numbers::pi;  // rad/s

// splitmix64 (Steele, Lea & Flood 2014, "Fast splittable pseudorandom number generators").
struct SplitMix64 {
  std::uint64_t state;
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }  // [0, 1)
};

// The autopilot's profile as a function of (fractional) step index.
struct Base {
  std::vector<double> ins, rot;
  std::vector<unsigned char> fluoro;
  double at(const std::vector<double>& v, double k) const {
    if (k <= 0.0) return v.front();
    const double last = static_cast<double>(v.size() - 1);
    if (k >= last) return v.back();
    const auto i = static_cast<std::size_t>(k);
    const double t = k - static_cast<double>(i);
    return v[i] + t * (v[i + 1] - v[i]);
  }
  double size() const { return static_cast<double>(ins.size()); }
};

// Centred moving average over 2h + 1 samples (prefix sums; ends use the shorter window).
std::vector<double> moving_average(const std::vector<double>& v, std::size_t h) {
  std::vector<double> prefix(v.size() + 1, 0.0);
  for (std::size_t i = 0; i < v.size(); ++i) prefix[i + 1] = prefix[i] + v[i];
  std::vector<double> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) {
    const std::size_t a = i >= h ? i - h : 0, b = std::min(v.size() - 1, i + h);
    out[i] = (prefix[b + 1] - prefix[a]) / static_cast<double>(b + 1 - a);
  }
  return out;
}

void running_max(std::vector<double>& v) {
  for (std::size_t i = 1; i < v.size(); ++i) v[i] = std::max(v[i], v[i - 1]);
}

// A hand's limits: each step moves at most kHandSpeed·dt and kHandRotation·dt
// towards the wanted value (the insertion never below 0).
InputProfile rate_limited(const std::vector<double>& ins, const std::vector<double>& rot,
                          const std::vector<unsigned char>& fluoro, double dt, double end_hold) {
  InputProfile out;
  const std::size_t hold = static_cast<std::size_t>(std::llround(end_hold / dt));
  out.inputs.reserve(ins.size() + hold);
  out.fluoroscopy.reserve(ins.size() + hold);
  Input cur{std::max(0.0, ins.front()), rot.front()};
  for (std::size_t i = 0; i < ins.size(); ++i) {
    cur.insertion_m = std::clamp(std::max(0.0, ins[i]), cur.insertion_m - kHandSpeed * dt, cur.insertion_m + kHandSpeed * dt);
    cur.rotation_rad = std::clamp(rot[i], cur.rotation_rad - kHandRotation * dt, cur.rotation_rad + kHandRotation * dt);
    out.inputs.push_back(cur);
    out.fluoroscopy.push_back(fluoro[i]);
  }
  for (std::size_t i = 0; i < hold; ++i) {
    out.inputs.push_back(cur);
    out.fluoroscopy.push_back(0);
  }
  return out;
}

std::vector<unsigned char> moving_flags(const std::vector<double>& ins, const std::vector<double>& rot, double dt,
                                        double tail) {
  std::vector<unsigned char> f(ins.size(), 0);
  double last_motion = -1e9;
  for (std::size_t i = 0; i < ins.size(); ++i) {
    const bool moving = i > 0 && (std::abs(ins[i] - ins[i - 1]) > 1e-9 || std::abs(rot[i] - rot[i - 1]) > 1e-9);
    if (moving) last_motion = static_cast<double>(i) * dt;
    f[i] = static_cast<double>(i) * dt - last_motion <= tail ? 1 : 0;
  }
  return f;
}

// Plays `base` at `speed` (× real time) as a constant time stretch.
void stretched(const Base& b, double speed, std::vector<double>& ins, std::vector<double>& rot) {
  const auto n = static_cast<std::size_t>(std::ceil((b.size() - 1.0) / speed)) + 1;
  ins.resize(n);
  rot.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double k = static_cast<double>(i) * speed;
    ins[i] = b.at(b.ins, k);
    rot[i] = b.at(b.rot, k);
  }
}

}  // namespace

const char* skill_profile_name(SkillProfile profile) {
  switch (profile) {
    case SkillProfile::Careful: return "careful";
    case SkillProfile::Jerky: return "novice_jerky";
    case SkillProfile::WallHugging: return "novice_wall_hugging";
    case SkillProfile::Pushing: return "novice_pushing";
  }
  return "?";
}

InputProfile make_skill_profile(const std::vector<Sample>& samples, SkillProfile profile, std::uint64_t seed,
                                double dt, const SkillRunParams& p) {
  if (samples.empty()) throw InputError("skill run", "an empty autopilot profile", "at least one sample");
  if (!(dt > 0.0)) throw InputError("skill run: dt", std::to_string(dt), "a step > 0 s");
  for (auto [field, v] : {std::pair{"careful_slowdown", p.careful_slowdown}, std::pair{"jerky_speedup", p.jerky_speedup},
                          std::pair{"wall_speedup", p.wall_speedup}, std::pair{"push_speedup", p.push_speedup},
                          std::pair{"jerky_segment", p.jerky_segment}, std::pair{"push_speed", p.push_speed}})
    if (!(v > 0.0) || !std::isfinite(v)) throw InputError(std::string("SkillRunParams.") + field, std::to_string(v), "a finite value > 0");
  if (!(p.jerky_min_factor > 0.0 && p.jerky_max_factor >= p.jerky_min_factor))
    throw InputError("SkillRunParams.jerky_min_factor", std::to_string(p.jerky_min_factor), "0 < min ≤ max factor");
  if (p.push_speed > kHandSpeed) throw InputError("SkillRunParams.push_speed", std::to_string(p.push_speed), "≤ 0.05 m/s");

  Base b;
  for (const Sample& s : samples) {
    b.ins.push_back(s.insertion);
    b.rot.push_back(s.rotation);
    b.fluoro.push_back(s.fluoroscopy_on ? 1 : 0);
  }
  std::vector<double> ins, rot;
  std::vector<unsigned char> fluoro;
  SplitMix64 rng{seed ^ (0x5EEDull * (static_cast<std::uint64_t>(profile) + 1))};

  switch (profile) {
    case SkillProfile::Careful: {
      stretched(b, 1.0 / p.careful_slowdown, ins, rot);
      const auto h = static_cast<std::size_t>(std::llround(0.5 * p.smoothing_window / dt));
      ins = moving_average(ins, h);
      rot = moving_average(rot, h);
      fluoro = moving_flags(ins, rot, dt, 0.3);
      break;
    }
    case SkillProfile::Jerky: {
      double k = 0.0, factor = 1.0, next_change = 0.0;
      for (std::size_t i = 0; k < b.size() - 1.0; ++i) {
        const double t = static_cast<double>(i) * dt;
        if (t >= next_change) {
          factor = p.jerky_speedup * (p.jerky_min_factor + (p.jerky_max_factor - p.jerky_min_factor) * rng.uniform());
          next_change += p.jerky_segment;
        }
        ins.push_back(b.at(b.ins, k) + p.jerky_amplitude * std::sin(2.0 * std::numbers::pi * p.jerky_frequency * t));
        rot.push_back(b.at(b.rot, k));
        k += factor;
      }
      fluoro.assign(ins.size(), 1);  // a novice keeps the pedal down
      break;
    }
    case SkillProfile::WallHugging: {
      Base m = b;
      running_max(m.ins);
      stretched(m, p.wall_speedup, ins, rot);
      for (double& r : rot) r += p.wall_rotation_offset;
      fluoro.assign(ins.size(), 1);
      break;
    }
    case SkillProfile::Pushing: {
      Base m = b;
      running_max(m.ins);
      stretched(m, p.push_speedup, ins, rot);
      const double deepest = ins.back();
      const auto extra = static_cast<std::size_t>(std::ceil(p.push_extra / (p.push_speed * dt)));
      for (std::size_t i = 1; i <= extra; ++i) {
        ins.push_back(std::min(deepest + p.push_extra, deepest + static_cast<double>(i) * p.push_speed * dt));
        rot.push_back(rot.back());
      }
      fluoro.assign(ins.size(), 1);
      break;
    }
  }
  return rate_limited(ins, rot, fluoro, dt, p.end_hold);
}

Input ScriptedRun::next(const ControlContext& context, Aux& aux) noexcept {
  (void)context;
  if (profile_.inputs.empty()) return Input{};
  const std::size_t i = std::min(played_, profile_.inputs.size() - 1);
  if (played_ < profile_.inputs.size()) ++played_;
  aux.fluoroscopy_on = profile_.fluoroscopy[i] != 0;
  aux.contrast_flow = 0.0;
  return profile_.inputs[i];
}

}  // namespace endo::trainer
