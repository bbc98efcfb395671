#include "trainer/report.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cinttypes>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <optional>
#include <string_view>
#include <system_error>
#include <tuple>
#include <unordered_map>
#include <unordered_set>

#include "engine/error.h"
#include "engine/file_util.h"

namespace endo::trainer {

// ---------------------------------------------------------------------------
// Text helpers

namespace {

// Length of the valid UTF-8 sequence starting at s[i] (RFC 3629: no overlong
// forms, no surrogates, ≤ U+10FFFF), 0 when it is not valid.
std::size_t utf8_sequence_length(std::string_view s, std::size_t i) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = b(i);
  if (c < 0x80) return 1;
  std::size_t n = 0;
  unsigned char lo = 0x80, hi = 0xBF;  // allowed range of the second byte
  if (c >= 0xC2 && c <= 0xDF) {
    n = 2;
  } else if (c >= 0xE0 && c <= 0xEF) {
    n = 3;
    if (c == 0xE0) lo = 0xA0;
    if (c == 0xED) hi = 0x9F;
  } else if (c >= 0xF0 && c <= 0xF4) {
    n = 4;
    if (c == 0xF0) lo = 0x90;
    if (c == 0xF4) hi = 0x8F;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  if (b(i + 1) < lo || b(i + 1) > hi) return 0;
  for (std::size_t k = 2; k < n; ++k)
    if (b(i + k) < 0x80 || b(i + k) > 0xBF) return 0;
  return n;
}

// Valid UTF-8 of `text`: each byte of an invalid sequence becomes U+FFFD.
std::string valid_utf8(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size();) {
    const std::size_t n = utf8_sequence_length(text, i);
    if (n == 0) {
      out += "\xEF\xBF\xBD";
      ++i;
    } else {
      out.append(text.substr(i, n));
      i += n;
    }
  }
  return out;
}

std::string format(const char* fmt, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

std::string px(double v) { return format("%.1f", v); }    // SVG coordinates
std::string px3(double v) { return format("%.3f", v); }   // SVG coordinates that tests read back

// A number for people: 4 significant digits, "—" when not defined.
std::string human(double v) {
  if (!std::isfinite(v)) return std::isnan(v) ? "\xE2\x80\x94" : (v > 0 ? "\xE2\x88\x9E" : "\xE2\x88\x92\xE2\x88\x9E");
  if (v == 0.0) return "0";
  return format("%.4g", v);
}

std::string score_text(double v) { return std::isfinite(v) ? format("%.1f", v) : "\xE2\x80\x94"; }

std::string hex64(std::uint64_t v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, v);
  return buf;
}

// Units of a catalogue metric from its name's suffix: {file unit, SI unit}.
struct MetricUnits {
  const char* file;
  const char* si;
};
MetricUnits metric_units(std::string_view name) {
  const auto ends = [&](std::string_view suffix) {
    return name.size() >= suffix.size() && name.substr(name.size() - suffix.size()) == suffix;
  };
  if (ends("_mm")) return {"mm", "m"};
  if (ends("_ml")) return {"ml", "m^3"};
  if (ends("_n")) return {"N", "N"};
  if (ends("_s")) return {"s", "s"};
  return {"", "1"};
}

double metric_to_si(const std::string& name) {
  const MetricInfo* info = find_metric(name);
  return info != nullptr ? info->to_si : 1.0;
}

const char* grade_css(anatomy::Grade g) {
  switch (g) {
    case anatomy::Grade::Safe: return "#2e9e4f";
    case anatomy::Grade::Warning: return "#e3a008";
    case anatomy::Grade::Dangerous: return "#d62828";
    case anatomy::Grade::Outside: return "#6a1b9a";
  }
  return "#000000";
}

constexpr std::array<anatomy::Grade, 4> kGrades = {anatomy::Grade::Safe, anatomy::Grade::Warning,
                                                   anatomy::Grade::Dangerous, anatomy::Grade::Outside};

}  // namespace

std::string json_number(double value) {
  if (!std::isfinite(value)) return "null";
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, value);
  return std::string(buf, r.ptr);
}

std::string json_quote(const std::string& raw) {
  const std::string text = valid_utf8(raw);
  std::string out;
  out.reserve(text.size() + 2);
  out += '"';
  for (std::size_t i = 0; i < text.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      case '/':
        out += (i > 0 && text[i - 1] == '<') ? "\\/" : "/";
        break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(c));
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  out += '"';
  return out;
}

std::string html_escape(const std::string& raw) {
  const std::string text = valid_utf8(raw);
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string base64_encode(const unsigned char* data, std::size_t size) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((size + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 3 <= size; i += 3) {
    const std::uint32_t v = (std::uint32_t{data[i]} << 16) | (std::uint32_t{data[i + 1]} << 8) | data[i + 2];
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += kAlphabet[v & 63];
  }
  if (i < size) {
    std::uint32_t v = std::uint32_t{data[i]} << 16;
    if (i + 1 < size) v |= std::uint32_t{data[i + 1]} << 8;
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += (i + 1 < size) ? kAlphabet[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

// ---------------------------------------------------------------------------
// Shared derived data

namespace {

double sample_period_of(const ReportInput& in) {
  return in.session.sample_period > 0.0 ? in.session.sample_period : 1e-3;
}

// [first sample time, last sample time + one period]; {0, 0} without samples.
std::pair<double, double> time_span(const ReportInput& in) {
  if (in.samples.empty()) return {0.0, 0.0};
  return {in.samples.front().time, in.samples.back().time + sample_period_of(in)};
}

struct SeriesRow {
  double time = 0, insertion = 0, rotation = 0;
  std::array<double, 3> tip{};
  double feedback_force = 0, contact_force = 0;
  anatomy::Grade grade = anatomy::Grade::Safe;
  double target_distance = 0;
};

// The JSON time series (report.h: first sample per bin, peak forces, worst grade).
std::vector<SeriesRow> downsample(const std::vector<Sample>& samples, double rate) {
  std::vector<SeriesRow> rows;
  if (samples.empty()) return rows;
  const double t0 = samples.front().time;
  std::int64_t bin = std::numeric_limits<std::int64_t>::min();
  for (const Sample& s : samples) {
    const auto b = static_cast<std::int64_t>(std::floor((s.time - t0) * rate + 1e-9));
    if (b != bin) {
      bin = b;
      SeriesRow r;
      r.time = s.time;
      r.insertion = s.insertion;
      r.rotation = s.rotation;
      r.tip = s.tip_position;
      r.feedback_force = s.feedback_force;
      r.contact_force = s.contact_force;
      r.grade = s.grade;
      r.target_distance = s.target_distance;
      rows.push_back(r);
    } else {
      SeriesRow& r = rows.back();
      r.feedback_force = std::max(r.feedback_force, s.feedback_force);
      r.contact_force = std::max(r.contact_force, s.contact_force);
      r.grade = std::max(r.grade, s.grade);
    }
  }
  return rows;
}

struct GradeRun {
  double t0 = 0, t1 = 0;
  anatomy::Grade grade = anatomy::Grade::Safe;
};

// Runs of equal grade over the full stream; each run covers its samples' intervals.
std::vector<GradeRun> grade_runs(const ReportInput& in) {
  std::vector<GradeRun> runs;
  for (const Sample& s : in.samples) {
    if (runs.empty() || runs.back().grade != s.grade) {
      if (!runs.empty()) runs.back().t1 = s.time;
      runs.push_back({s.time, s.time, s.grade});
    }
  }
  if (!runs.empty()) runs.back().t1 = time_span(in).second;
  return runs;
}

// ---------------------------------------------------------------------------
// JSON

class JsonWriter {
 public:
  explicit JsonWriter(std::string& out) : out_(out) {}

  void begin_object(bool multiline = true) { open('{', multiline); }
  void end_object() { close('}'); }
  void begin_array(bool multiline = false) { open('[', multiline); }
  void end_array() { close(']'); }
  void key(std::string_view k) {
    separate();
    out_ += json_quote(std::string(k));
    out_ += ':';
    after_key_ = true;
  }
  void number(double v) { raw(json_number(v)); }
  void integer(std::int64_t v) { raw(std::to_string(v)); }
  void boolean(bool v) { raw(v ? "true" : "false"); }
  void string(const std::string& v) { raw(json_quote(v)); }
  void null() { raw("null"); }

  template <class T>
  void field(std::string_view k, const T& v) {
    key(k);
    put(v);
  }

 private:
  struct Level {
    bool multiline;
    bool empty = true;
  };
  void put(double v) { number(v); }
  void put(std::int64_t v) { integer(v); }
  void put(int v) { integer(v); }
  void put(bool v) { boolean(v); }
  void put(const std::string& v) { string(v); }
  void put(const char* v) { string(v); }

  void newline() {
    out_ += '\n';
    out_.append(levels_.size(), ' ');
  }
  // Before a key or a value that is not after a key: comma and layout.
  void separate() {
    if (levels_.empty()) return;
    Level& l = levels_.back();
    if (!l.empty) out_ += ',';
    if (l.multiline) newline();
    l.empty = false;
  }
  void raw(std::string_view text) {
    if (after_key_) {
      after_key_ = false;
    } else {
      separate();
    }
    out_ += text;
  }
  void open(char c, bool multiline) {
    raw(std::string_view(&c, 1));
    levels_.push_back({multiline});
  }
  void close(char c) {
    const Level l = levels_.back();
    levels_.pop_back();
    if (l.multiline && !l.empty) newline();
    out_ += c;
  }

  std::string& out_;
  std::vector<Level> levels_;
  bool after_key_ = false;
};

void json_scenario(JsonWriter& w, const Scenario* sc) {
  w.key("scenario");
  if (sc == nullptr) {
    w.null();
    return;
  }
  w.begin_object();
  w.field("id", sc->id);
  w.field("title", sc->title);
  w.field("path", sc->path);
  w.field("digest", hex64(sc->digest));
  w.key("limits");
  w.begin_object();
  w.field("time_s", sc->limits.time);
  w.field("fluoroscopy_time_s", sc->limits.fluoroscopy_time);
  w.field("contrast_m3", sc->limits.contrast);
  w.field("max_force_n", sc->limits.max_force);
  w.field("perforation_force_n", sc->limits.perforation_force);
  w.field("perforation_dwell_s", sc->limits.perforation_dwell);
  w.end_object();
  w.key("targets");
  w.begin_array(true);
  for (const ScenarioTarget& t : sc->targets) {
    w.begin_object(false);
    w.field("name", t.name);
    w.field("branch", t.branch);
    w.key("point_m");
    w.begin_array();
    for (int k = 0; k < 3; ++k) w.number(t.point[k]);
    w.end_array();
    w.field("success_radius_m", t.success_radius);
    w.end_object();
  }
  w.end_array();
  w.end_object();
}

void json_session(JsonWriter& w, const ReportInput& in) {
  const SessionInfo& s = in.session;
  const auto [t0, t1] = time_span(in);
  w.key("session");
  w.begin_object();
  w.field("id", s.id);
  w.field("trainee_id", s.trainee_id);
  w.field("scenario_id", s.scenario_id);
  w.field("scenario_digest", hex64(s.scenario_digest));
  w.field("status", session_status_name(s.status));
  w.field("started_utc", s.started_utc);
  w.field("ended_utc", s.ended_utc);
  w.field("input_source", s.input_source);
  w.field("seed", std::to_string(s.seed));
  w.field("sample_period_s", s.sample_period);
  w.field("sample_count", static_cast<std::int64_t>(in.samples.size()));
  w.field("recorded_samples", s.samples);
  w.field("first_sample_time_s", in.samples.empty() ? std::numeric_limits<double>::quiet_NaN() : t0);
  w.field("duration_s", t1 - t0);
  w.field("note", in.note);
  w.end_object();
}

void json_metrics(JsonWriter& w, const Metrics& m) {
  w.key("metrics");
  w.begin_object();
  for (const MetricInfo& info : metric_catalogue()) {
    w.key(info.name);
    w.begin_object(false);
    w.field("unit", metric_units(info.name).si);
    w.field("value", m.*info.member);
    w.field("description", info.description);
    w.end_object();
  }
  w.end_object();
}

void json_score(JsonWriter& w, const Score& s) {
  w.key("score");
  w.begin_object();
  w.field("overall", s.overall);
  w.field("efficiency", s.efficiency);
  w.field("safety", s.safety);
  w.field("passed", s.passed);
  w.key("items");
  w.begin_array(true);
  for (const ItemScore& i : s.items) {
    w.begin_object(false);
    w.field("metric", i.metric);
    w.field("unit", metric_units(i.metric).si);
    w.field("group", metric_group_name(i.group));
    w.field("value", i.value);
    w.field("threshold", i.threshold);
    w.field("direction", direction_name(i.direction));
    w.field("weight", i.weight);
    w.field("required", i.required);
    w.field("passed", i.passed);
    w.field("score", i.score);
    w.end_object();
  }
  w.end_array();
  w.end_object();
}

void json_events(JsonWriter& w, const std::vector<Event>& events) {
  w.key("events");
  w.begin_array(true);
  for (const Event& e : events) {
    w.begin_object(false);
    w.field("time_s", e.time);
    w.field("kind", event_kind_name(e.kind));
    w.field("value", e.value);
    w.field("magnitude", e.magnitude);
    w.end_object();
  }
  w.end_array();
}

void json_series(JsonWriter& w, const ReportInput& in) {
  const std::vector<SeriesRow> rows = downsample(in.samples, kReportSeriesRate);
  w.key("time_series");
  w.begin_object();
  w.field("rate_hz", kReportSeriesRate);
  w.field("aggregation",
          "per bin of 1/rate_hz from the first sample: the first sample's time, insertion, rotation, tip "
          "and target distance; the largest feedback and contact force; the worst grade");
  w.key("grade_names");
  w.begin_array();
  for (anatomy::Grade g : kGrades) w.string(anatomy::grade_name(g));
  w.end_array();
  const auto column = [&](std::string_view name, auto get) {
    w.key(name);
    w.begin_array();
    for (const SeriesRow& r : rows) get(r);
    w.end_array();
  };
  column("time_s", [&](const SeriesRow& r) { w.number(r.time); });
  column("insertion_m", [&](const SeriesRow& r) { w.number(r.insertion); });
  column("rotation_rad", [&](const SeriesRow& r) { w.number(r.rotation); });
  column("tip_position_m", [&](const SeriesRow& r) {
    w.begin_array();
    for (double x : r.tip) w.number(x);
    w.end_array();
  });
  column("feedback_force_n", [&](const SeriesRow& r) { w.number(r.feedback_force); });
  column("contact_force_n", [&](const SeriesRow& r) { w.number(r.contact_force); });
  column("grade", [&](const SeriesRow& r) { w.integer(static_cast<int>(r.grade)); });
  column("target_distance_m", [&](const SeriesRow& r) { w.number(r.target_distance); });
  w.end_object();
}

}  // namespace

std::string report_json(const ReportInput& in) {
  std::string out;
  JsonWriter w(out);
  w.begin_object();
  w.field("endotrainer_report", kReportFormatVersion);
  json_scenario(w, in.scenario);
  json_session(w, in);
  json_metrics(w, in.metrics);
  json_score(w, in.score);
  json_events(w, in.events);
  json_series(w, in);
  w.key("key_frames");
  w.begin_array(true);
  for (const KeyFrame& k : in.key_frames) {
    w.begin_object(false);
    w.field("time_s", k.time_s);
    w.field("caption", k.caption);
    w.field("png_bytes", static_cast<std::int64_t>(k.png.size()));
    w.end_object();
  }
  w.end_array();
  w.end_object();
  out += '\n';
  return out;
}

// ---------------------------------------------------------------------------
// SVG plots

namespace {

// "Nice" tick step (1, 2 or 5 × 10^k) for about `count` ticks over `range`.
double nice_step(double range, int count) {
  if (!(range > 0.0) || !std::isfinite(range)) return 1.0;
  const double raw = range / count;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  const double f = raw / p;
  return (f < 1.5 ? 1.0 : f < 3.5 ? 2.0 : f < 7.5 ? 5.0 : 10.0) * p;
}

// A time plot's frame: time on x, a value on y.
struct TimeFrame {
  double t0 = 0, t1 = 1;     // s
  double v0 = 0, v1 = 1;     // value range
  double left = 64, top = 12, width = 820, height = 150;
  double x(double t) const { return left + (t - t0) / (t1 - t0) * width; }
  double y(double v) const { return top + (v1 - v) / (v1 - v0) * height; }
  double svg_width() const { return left + width + 16; }
  double svg_height() const { return top + height + 36; }
};

void svg_open(std::string& out, double w, double h, const std::string& label, const std::string& id) {
  out += "<svg xmlns=\"http://www.w3.org/2000/svg\" id=\"" + id + "\" width=\"" + px(w) + "\" height=\"" + px(h) +
         "\" viewBox=\"0 0 " + px(w) + " " + px(h) + "\" role=\"img\" aria-label=\"" + html_escape(label) + "\">\n";
}

void time_axes(std::string& out, const TimeFrame& f, const std::string& y_label, bool y_ticks = true) {
  out += "<rect x=\"" + px(f.left) + "\" y=\"" + px(f.top) + "\" width=\"" + px(f.width) + "\" height=\"" +
         px(f.height) + "\" fill=\"none\" stroke=\"#999\"/>\n";
  const double ts = nice_step(f.t1 - f.t0, 10);
  for (double t = std::ceil(f.t0 / ts) * ts; t <= f.t1 + 1e-9 * ts; t += ts) {
    const double x = f.x(t);
    out += "<line x1=\"" + px(x) + "\" y1=\"" + px(f.top) + "\" x2=\"" + px(x) + "\" y2=\"" +
           px(f.top + f.height + 4) + "\" stroke=\"#e4e4e4\"/>";
    out += "<text x=\"" + px(x) + "\" y=\"" + px(f.top + f.height + 16) + "\" text-anchor=\"middle\">" +
           format("%g", std::abs(t) < 1e-9 * ts ? 0.0 : t) + "</text>\n";
  }
  out += "<text x=\"" + px(f.left + f.width) + "\" y=\"" + px(f.top + f.height + 32) +
         "\" text-anchor=\"end\">time (s)</text>\n";
  if (y_ticks) {
    const double vs = nice_step(f.v1 - f.v0, 5);
    for (double v = std::ceil(f.v0 / vs) * vs; v <= f.v1 + 1e-9 * vs; v += vs) {
      const double y = f.y(v);
      out += "<line x1=\"" + px(f.left - 4) + "\" y1=\"" + px(y) + "\" x2=\"" + px(f.left + f.width) + "\" y2=\"" +
             px(y) + "\" stroke=\"#e4e4e4\"/>";
      out += "<text x=\"" + px(f.left - 6) + "\" y=\"" + px(y + 4) + "\" text-anchor=\"end\">" +
             format("%g", std::abs(v) < 1e-9 * vs ? 0.0 : v) + "</text>\n";
    }
  }
  out += "<text x=\"12\" y=\"" + px(f.top + f.height / 2) + "\" text-anchor=\"middle\" transform=\"rotate(-90 12 " +
         px(f.top + f.height / 2) + ")\">" + html_escape(y_label) + "</text>\n";
}

// M4 decimation (report.h) of get(sample) over the frame's pixel columns, as
// an SVG points list.
template <class Get>
std::string m4_points(const std::vector<Sample>& samples, const TimeFrame& f, Get get) {
  std::string pts;
  const int columns = std::max(1, static_cast<int>(f.width));
  std::vector<std::size_t> keep;
  std::size_t i = 0;
  while (i < samples.size()) {
    const auto column_of = [&](std::size_t k) {
      return std::clamp(static_cast<int>(std::floor(f.x(samples[k].time) - f.left)), 0, columns - 1);
    };
    const int c = column_of(i);
    std::size_t first = i, lo = i, hi = i, last = i;
    for (; i < samples.size() && column_of(i) == c; ++i) {
      last = i;
      if (get(samples[i]) < get(samples[lo])) lo = i;
      if (get(samples[i]) > get(samples[hi])) hi = i;
    }
    std::array<std::size_t, 4> idx = {first, lo, hi, last};
    std::sort(idx.begin(), idx.end());
    for (std::size_t k : idx)
      if (keep.empty() || keep.back() != k) keep.push_back(k);
  }
  // The last sample holds until the end of its interval.
  for (std::size_t k : keep) {
    const double v = get(samples[k]);
    if (!std::isfinite(v)) continue;
    pts += px(f.x(samples[k].time)) + "," + px(f.y(std::clamp(v, f.v0, f.v1))) + " ";
  }
  if (!samples.empty() && std::isfinite(get(samples.back())))
    pts += px(f.x(f.t1)) + "," + px(f.y(std::clamp(get(samples.back()), f.v0, f.v1)));
  return pts;
}

void hline(std::string& out, const TimeFrame& f, double v, const char* color, const std::string& label,
           const std::string& cls) {
  if (!std::isfinite(v) || v < f.v0 || v > f.v1) return;
  const double y = f.y(v);
  out += "<line class=\"" + cls + "\" data-value=\"" + json_number(v) + "\" x1=\"" + px(f.left) + "\" y1=\"" +
         px3(y) + "\" x2=\"" + px(f.left + f.width) + "\" y2=\"" + px3(y) + "\" stroke=\"" + color +
         "\" stroke-dasharray=\"6 4\"/>";
  out += "<text x=\"" + px(f.left + 6) + "\" y=\"" + px(y - 3) + "\" fill=\"" + color +
         "\">" + html_escape(label) + "</text>\n";
}

std::string no_samples_svg(const std::string& id, const std::string& label) {
  std::string out;
  svg_open(out, 400, 40, label, id);
  out += "<text x=\"8\" y=\"24\">No samples recorded.</text></svg>\n";
  return out;
}

std::string force_svg(const ReportInput& in) {
  if (in.samples.empty()) return no_samples_svg("force-plot", "force over time");
  TimeFrame f;
  std::tie(f.t0, f.t1) = time_span(in);
  f.top = 26;
  double vmax = 0.0;
  for (const Sample& s : in.samples) {
    if (std::isfinite(s.contact_force)) vmax = std::max(vmax, s.contact_force);
    if (std::isfinite(s.feedback_force)) vmax = std::max(vmax, s.feedback_force);
  }
  const double max_force = in.scenario != nullptr ? in.scenario->limits.max_force : 0.0;
  const double perforation = in.scenario != nullptr ? in.scenario->limits.perforation_force : 0.0;
  vmax = std::max({vmax, max_force, perforation});
  f.v0 = 0.0;
  f.v1 = vmax > 0.0 ? vmax * 1.08 : 1.0;
  std::string out;
  svg_open(out, f.svg_width(), f.svg_height(), "contact and feedback force over time", "force-plot");
  time_axes(out, f, "force (N)");
  if (in.scenario != nullptr) {
    hline(out, f, max_force, "#e07000", "force limit " + human(max_force) + " N", "limit-max-force");
    hline(out, f, perforation, "#b00020", "perforation " + human(perforation) + " N", "limit-perforation");
  }
  out += "<polyline class=\"feedback-force\" fill=\"none\" stroke=\"#7a7a7a\" stroke-width=\"1\" points=\"" +
         m4_points(in.samples, f, [](const Sample& s) { return s.feedback_force; }) + "\"/>\n";
  out += "<polyline class=\"contact-force\" fill=\"none\" stroke=\"#1f5fbf\" stroke-width=\"1.2\" points=\"" +
         m4_points(in.samples, f, [](const Sample& s) { return s.contact_force; }) + "\"/>\n";
  // Event marks along the top: suspected perforations (red) and target reached (green).
  for (const Event& e : in.events) {
    if (e.kind != EventKind::SuspectedPerforation && e.kind != EventKind::TargetReached) continue;
    if (e.time < f.t0 || e.time > f.t1) continue;
    const double x = f.x(e.time);
    const char* color = e.kind == EventKind::TargetReached ? "#2e9e4f" : "#b00020";
    out += "<path d=\"M" + px(x - 5) + " " + px(f.top) + "L" + px(x + 5) + " " + px(f.top) + "L" + px(x) + " " +
           px(f.top + 8) + "Z\" fill=\"" + color + "\"><title>" + event_kind_name(e.kind) + " at " + human(e.time) +
           " s</title></path>\n";
  }
  const double ly = f.top - 10;  // legend above the frame
  out += "<g font-size=\"11\"><line x1=\"" + px(f.left + 8) + "\" y1=\"" + px(ly) + "\" x2=\"" + px(f.left + 28) +
         "\" y2=\"" + px(ly) + "\" stroke=\"#1f5fbf\" stroke-width=\"2\"/><text x=\"" + px(f.left + 32) + "\" y=\"" +
         px(ly + 4) + "\">contact force</text><line x1=\"" + px(f.left + 128) + "\" y1=\"" + px(ly) + "\" x2=\"" +
         px(f.left + 148) + "\" y2=\"" + px(ly) + "\" stroke=\"#7a7a7a\" stroke-width=\"2\"/><text x=\"" +
         px(f.left + 152) + "\" y=\"" + px(ly + 4) + "\">feedback force</text></g>\n";
  out += "</svg>\n";
  return out;
}

std::string insertion_svg(const ReportInput& in) {
  if (in.samples.empty()) return no_samples_svg("insertion-plot", "insertion depth over time");
  TimeFrame f;
  std::tie(f.t0, f.t1) = time_span(in);
  f.height = 110;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const Sample& s : in.samples) {
    if (!std::isfinite(s.insertion)) continue;
    lo = std::min(lo, s.insertion * 1e3);
    hi = std::max(hi, s.insertion * 1e3);
  }
  if (!(hi >= lo)) lo = 0, hi = 1;
  lo = std::min(lo, 0.0);
  f.v0 = lo;
  f.v1 = hi > lo ? hi + 0.05 * (hi - lo) : lo + 1.0;
  std::string out;
  svg_open(out, f.svg_width(), f.svg_height(), "insertion depth over time", "insertion-plot");
  time_axes(out, f, "insertion (mm)");
  out += "<polyline class=\"insertion\" fill=\"none\" stroke=\"#333\" stroke-width=\"1.2\" points=\"" +
         m4_points(in.samples, f, [](const Sample& s) { return s.insertion * 1e3; }) + "\"/>\n</svg>\n";
  return out;
}

std::string grade_svg(const ReportInput& in) {
  if (in.samples.empty()) return no_samples_svg("grade-timeline", "grade timeline");
  TimeFrame f;
  std::tie(f.t0, f.t1) = time_span(in);
  f.height = 28;
  std::string out;
  svg_open(out, f.svg_width(), f.svg_height() + 18, "grade of the tip over time", "grade-timeline");
  std::vector<GradeRun> runs = grade_runs(in);
  const bool binned = runs.size() > kMaxGradeRuns;
  if (binned) {
    // Worst grade per pixel column, neighbouring equal columns merged.
    const int columns = std::max(1, static_cast<int>(f.width));
    std::vector<int> worst(static_cast<std::size_t>(columns), -1);
    for (const GradeRun& r : runs) {
      const double dt = (f.t1 - f.t0) / columns;
      const int c0 = std::clamp(static_cast<int>(std::floor((r.t0 - f.t0) / dt)), 0, columns - 1);
      const int c1 = std::clamp(static_cast<int>(std::ceil((r.t1 - f.t0) / dt)) - 1, c0, columns - 1);
      for (int c = c0; c <= c1; ++c)
        worst[static_cast<std::size_t>(c)] = std::max(worst[static_cast<std::size_t>(c)], static_cast<int>(r.grade));
    }
    runs.clear();
    const double dt = (f.t1 - f.t0) / columns;
    for (int c = 0; c < columns; ++c) {
      const int g = std::max(worst[static_cast<std::size_t>(c)], 0);
      const double a = f.t0 + c * dt, b = (c + 1 == columns) ? f.t1 : f.t0 + (c + 1) * dt;
      if (!runs.empty() && static_cast<int>(runs.back().grade) == g) {
        runs.back().t1 = b;
      } else {
        runs.push_back({a, b, static_cast<anatomy::Grade>(g)});
      }
    }
  }
  out += "<g class=\"grade-band\" data-binned=\"" + std::string(binned ? "1" : "0") + "\">\n";
  for (const GradeRun& r : runs) {
    const double x0 = f.x(r.t0), x1 = f.x(r.t1);
    out += "<rect data-grade=\"" + std::string(anatomy::grade_name(r.grade)) + "\" data-t0=\"" + json_number(r.t0) +
           "\" data-t1=\"" + json_number(r.t1) + "\" x=\"" + px3(x0) + "\" y=\"" + px(f.top) + "\" width=\"" +
           px3(x1 - x0) + "\" height=\"" + px(f.height) + "\" fill=\"" + grade_css(r.grade) + "\"/>\n";
  }
  out += "</g>\n";
  time_axes(out, f, "", false);
  // Legend.
  double x = f.left;
  const double y = f.svg_height() + 8;
  for (anatomy::Grade g : kGrades) {
    out += "<rect x=\"" + px(x) + "\" y=\"" + px(y - 9) + "\" width=\"12\" height=\"10\" fill=\"" + grade_css(g) +
           "\"/><text x=\"" + px(x + 16) + "\" y=\"" + px(y) + "\">" + anatomy::grade_name(g) + "</text>";
    x += 110;
  }
  out += "\n</svg>\n";
  return out;
}

// A projection of LPS space to the page: screen right = +axis u (times sign),
// screen up = +z.
struct View {
  const char* id;
  const char* title;
  int u_axis;              // 0 = x (patient left), 1 = y (posterior)
  const char* left_label;  // orientation letters at the left/right edges
  const char* right_label;
};

struct ViewFrame {
  double u0 = 0, z1 = 0;     // m: the page's left edge and top edge
  double scale = 1;          // px per m
  double left = 10, top = 24;
  double width = 0, height = 0;
  double x(double u) const { return left + (u - u0) * scale; }
  double y(double z) const { return top + (z1 - z) * scale; }
};

std::string view_svg(const ReportInput& in, const View& view, const ViewFrame& f,
                     const std::optional<Eigen::Vector3d>& entry) {
  std::string out;
  const double svg_w = f.left * 2 + f.width, svg_h = f.top + f.height + 30;
  svg_open(out, svg_w, svg_h, std::string("tip path over the vessel, ") + view.title, view.id);
  out += "<rect x=\"" + px(f.left) + "\" y=\"" + px(f.top) + "\" width=\"" + px(f.width) + "\" height=\"" +
         px(f.height) + "\" fill=\"#fbfbfb\" stroke=\"#999\"/>\n";
  out += "<text x=\"" + px(f.left) + "\" y=\"16\" font-weight=\"bold\">" + view.title + "</text>\n";
  const int ua = view.u_axis;
  const auto X = [&](const Eigen::Vector3d& p) { return f.x(p[ua]); };
  const auto Y = [&](const Eigen::Vector3d& p) { return f.y(p[2]); };

  // Vessel from the centerline: bands as wide as the lumen (2 r_p), light red.
  if (in.centerline != nullptr) {
    out += "<g class=\"vessel\" fill=\"none\" stroke=\"#f1c4c4\" stroke-linecap=\"round\" stroke-linejoin=\"round\">\n";
    std::string centre;
    for (const anatomy::CenterlineBranch& b : in.centerline->branches) {
      if (b.points.empty()) continue;
      std::string pts;
      double width_px = -1.0;
      double lx = 0, ly = 0;
      std::string line;
      for (std::size_t i = 0; i < b.points.size(); ++i) {
        const anatomy::CenterlinePoint& p = b.points[i];
        const double x = X(p.position), y = Y(p.position);
        const bool last = i + 1 == b.points.size();
        if (i > 0 && !last && std::hypot(x - lx, y - ly) < 1.0) continue;
        const double w = std::max(1.0, std::round(2.0 * p.radius * f.scale * 2.0) / 2.0);
        const std::string xy = px(x) + "," + px(y) + " ";
        if (width_px < 0.0) {
          width_px = w;
          pts = xy;
        } else if (w != width_px) {
          pts += xy;
          out += "<polyline stroke-width=\"" + px(width_px) + "\" points=\"" + pts + "\"/>\n";
          width_px = w;
          pts = xy;
        } else {
          pts += xy;
        }
        line += xy;
        lx = x;
        ly = y;
      }
      if (!pts.empty()) out += "<polyline stroke-width=\"" + px(width_px) + "\" points=\"" + pts + "\"/>\n";
      centre += "<polyline points=\"" + line + "\"/>\n";
    }
    out += "</g>\n<g class=\"centerline\" fill=\"none\" stroke=\"#d9a0a0\" stroke-width=\"0.6\">\n" + centre + "</g>\n";
  }

  // Lumen silhouette: edges whose two facets face opposite ways along the
  // viewing direction, and boundary edges (open ends).
  if (in.lumen != nullptr && !in.lumen->facets.empty()) {
    const anatomy::TriangleMesh& m = *in.lumen;
    const int view_axis = ua == 0 ? 1 : 0;  // AP looks along y, the lateral view along x
    std::unordered_map<std::uint64_t, std::pair<int, int>> edges;  // (a<b) → facets
    edges.reserve(m.facets.size() * 2);
    std::vector<double> facing(m.facets.size());
    for (std::size_t f_i = 0; f_i < m.facets.size(); ++f_i) {
      facing[f_i] = anatomy::facet_normal(m, static_cast<int>(f_i))[view_axis];
      const anatomy::Facet& fa = m.facets[f_i];
      for (int k = 0; k < 3; ++k) {
        const auto a = static_cast<std::uint32_t>(std::min(fa[k], fa[(k + 1) % 3]));
        const auto b = static_cast<std::uint32_t>(std::max(fa[k], fa[(k + 1) % 3]));
        const std::uint64_t key = (std::uint64_t{a} << 32) | b;
        auto [it, fresh] = edges.try_emplace(key, static_cast<int>(f_i), -1);
        if (!fresh) it->second.second = static_cast<int>(f_i);
      }
    }
    std::unordered_set<std::uint64_t> drawn;
    std::string d;
    std::size_t segments = 0;
    constexpr std::size_t kMaxSegments = 40000;
    for (const auto& [key, fs] : edges) {
      const bool boundary = fs.second < 0;
      if (!boundary && facing[static_cast<std::size_t>(fs.first)] * facing[static_cast<std::size_t>(fs.second)] > 0.0)
        continue;
      const Eigen::Vector3d& a = m.vertices[key >> 32];
      const Eigen::Vector3d& b = m.vertices[key & 0xffffffffu];
      // Quantised to 0.5 px: coincident segments are drawn once.
      const auto q = [](double v) { return static_cast<std::int64_t>(std::lround(v * 2.0)); };
      std::int64_t qa[2] = {q(X(a)), q(Y(a))}, qb[2] = {q(X(b)), q(Y(b))};
      if (qa[0] == qb[0] && qa[1] == qb[1]) continue;
      if (std::make_pair(qa[0], qa[1]) > std::make_pair(qb[0], qb[1])) std::swap(qa, qb);
      const std::uint64_t h = (static_cast<std::uint64_t>(qa[0] & 0xffff) << 48) |
                              (static_cast<std::uint64_t>(qa[1] & 0xffff) << 32) |
                              (static_cast<std::uint64_t>(qb[0] & 0xffff) << 16) |
                              static_cast<std::uint64_t>(qb[1] & 0xffff);
      if (!drawn.insert(h).second) continue;
      if (++segments > kMaxSegments) break;
      d += "M" + format("%.1f", qa[0] / 2.0) + " " + format("%.1f", qa[1] / 2.0) + "L" + format("%.1f", qb[0] / 2.0) +
           " " + format("%.1f", qb[1] / 2.0);
    }
    out += "<path class=\"lumen-outline\" fill=\"none\" stroke=\"#9a9a9a\" stroke-width=\"0.6\" d=\"" + d + "\"/>\n";
  }

  // Tip path: points ≥ 0.75 px apart, each segment coloured by the worst grade
  // since the previous kept point.
  if (!in.samples.empty()) {
    struct Kept {
      double x, y;
      anatomy::Grade grade;
    };
    std::vector<Kept> kept;
    anatomy::Grade worst = anatomy::Grade::Safe;
    for (std::size_t i = 0; i < in.samples.size(); ++i) {
      const Sample& s = in.samples[i];
      const Eigen::Vector3d p(s.tip_position[0], s.tip_position[1], s.tip_position[2]);
      if (!p.allFinite()) continue;
      worst = std::max(worst, s.grade);
      const double x = X(p), y = Y(p);
      const bool last = i + 1 == in.samples.size();
      if (!kept.empty() && !last && std::hypot(x - kept.back().x, y - kept.back().y) < 0.75) continue;
      kept.push_back({x, y, kept.empty() ? s.grade : worst});
      worst = anatomy::Grade::Safe;
    }
    out += "<g class=\"tip-path\" fill=\"none\" stroke-width=\"1.6\" stroke-linejoin=\"round\">\n";
    for (std::size_t i = 1; i < kept.size();) {
      const anatomy::Grade g = kept[i].grade;
      std::string pts = px(kept[i - 1].x) + "," + px(kept[i - 1].y);
      for (; i < kept.size() && kept[i].grade == g; ++i) pts += " " + px(kept[i].x) + "," + px(kept[i].y);
      out += "<polyline data-grade=\"" + std::string(anatomy::grade_name(g)) + "\" stroke=\"" + grade_css(g) +
             "\" points=\"" + pts + "\"/>\n";
    }
    out += "</g>\n";
    if (!kept.empty())
      out += "<circle class=\"tip-end\" cx=\"" + px(kept.back().x) + "\" cy=\"" + px(kept.back().y) +
             "\" r=\"3\" fill=\"#000\"><title>tip at the end</title></circle>\n";
  }

  // Entry and targets.
  if (entry) {
    const double x = X(*entry), y = Y(*entry);
    out += "<rect class=\"entry\" x=\"" + px(x - 4) + "\" y=\"" + px(y - 4) +
           "\" width=\"8\" height=\"8\" fill=\"#1f5fbf\"/><text x=\"" + px(x + 7) + "\" y=\"" + px(y + 4) +
           "\" fill=\"#1f5fbf\">entry</text>\n";
  }
  if (in.scenario != nullptr) {
    for (const ScenarioTarget& t : in.scenario->targets) {
      const double x = X(t.point), y = Y(t.point);
      const double r = std::max(3.0, t.success_radius * f.scale);
      out += "<circle class=\"target\" cx=\"" + px(x) + "\" cy=\"" + px(y) + "\" r=\"" + px(r) +
             "\" fill=\"none\" stroke=\"#000\" stroke-dasharray=\"3 2\"/>";
      // The name beside the circle, on the side with room for it (≈ 6 px a character).
      const bool right = x + r + 3 + 6.0 * static_cast<double>(t.name.size()) <= f.left + f.width;
      out += "<text x=\"" + px(right ? x + r + 3 : x - r - 3) + "\" y=\"" + px(y + 4) + "\" text-anchor=\"" +
             (right ? "start" : "end") + "\">" + html_escape(t.name) + "</text>\n";
    }
  }

  // Orientation letters and a scale bar.
  out += "<text x=\"" + px(f.left + 4) + "\" y=\"" + px(f.top + f.height / 2) + "\" font-weight=\"bold\">" +
         view.left_label + "</text><text x=\"" + px(f.left + f.width - 4) + "\" y=\"" + px(f.top + f.height / 2) +
         "\" text-anchor=\"end\" font-weight=\"bold\">" + view.right_label + "</text><text x=\"" +
         px(f.left + f.width / 2) + "\" y=\"" + px(f.top + 14) + "\" text-anchor=\"middle\" font-weight=\"bold\">S</text>\n";
  double bar_mm = 10.0;
  for (double c : {10.0, 20.0, 50.0, 100.0})
    if (c * 1e-3 * f.scale <= 130.0) bar_mm = c;  // the same bar in both views
  const double bar = bar_mm * 1e-3 * f.scale, by = f.top + f.height + 16;
  out += "<line x1=\"" + px(f.left) + "\" y1=\"" + px(by) + "\" x2=\"" + px(f.left + bar) + "\" y2=\"" + px(by) +
         "\" stroke=\"#000\" stroke-width=\"2\"/><text x=\"" + px(f.left + bar + 6) + "\" y=\"" + px(by + 4) + "\">" +
         format("%g", bar_mm) + " mm</text>\n</svg>\n";
  return out;
}

// The AP and lateral views at one common scale.
std::string path_svgs(const ReportInput& in) {
  // Bounds of everything drawn.
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  const auto add = [&](const Eigen::Vector3d& p, double r) {
    if (!p.allFinite() || !std::isfinite(r)) return;
    lo = lo.cwiseMin(p - Eigen::Vector3d::Constant(r));
    hi = hi.cwiseMax(p + Eigen::Vector3d::Constant(r));
  };
  if (in.centerline != nullptr)
    for (const auto& b : in.centerline->branches)
      for (const auto& p : b.points) add(p.position, p.radius);
  if (in.lumen != nullptr)
    for (const auto& v : in.lumen->vertices) add(v, 0.0);
  for (const Sample& s : in.samples) add(Eigen::Vector3d(s.tip_position[0], s.tip_position[1], s.tip_position[2]), 0.0);
  std::optional<Eigen::Vector3d> entry;
  if (in.scenario != nullptr && in.scenario->anatomy.entry_point) {
    entry = *in.scenario->anatomy.entry_point;
  } else if (in.centerline != nullptr) {
    for (const auto& b : in.centerline->branches)
      if (b.parent < 0 && !b.points.empty()) {
        entry = b.points.front().position;
        break;
      }
  }
  if (entry) add(*entry, 0.0);
  if (in.scenario != nullptr)
    for (const ScenarioTarget& t : in.scenario->targets) add(t.point, t.success_radius);
  if (!lo.allFinite()) return "<p>No geometry or tip positions to draw.</p>\n";
  const Eigen::Vector3d margin = Eigen::Vector3d::Constant(std::max(2e-3, 0.04 * (hi - lo).maxCoeff()));
  lo -= margin;
  hi += margin;
  const double box_w = 420, box_h = 540;
  const double range_x = hi[0] - lo[0], range_y = hi[1] - lo[1], range_z = hi[2] - lo[2];
  const double scale = std::min({box_w / range_x, box_w / range_y, box_h / range_z});
  const View views[2] = {{"path-ap", "AP projection", 0, "R", "L"}, {"path-lateral", "Left lateral projection", 1, "A", "P"}};
  std::string out = "<div class=\"views\">\n";
  for (const View& v : views) {
    ViewFrame f;
    f.scale = scale;
    f.u0 = lo[v.u_axis];
    f.z1 = hi[2];
    f.width = (hi[v.u_axis] - lo[v.u_axis]) * scale;
    constexpr double kMinWidth = 260.0;  // room for the title, the labels and a scale bar
    if (f.width < kMinWidth) {
      f.u0 -= (kMinWidth - f.width) / 2.0 / scale;
      f.width = kMinWidth;
    }
    f.height = range_z * scale;
    out += view_svg(in, v, f, entry);
  }
  out += "</div>\n";
  return out;
}

// ---------------------------------------------------------------------------
// HTML

const char* kStyle = R"(
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;color:#222;max-width:960px;margin:1.5em auto;padding:0 1em;line-height:1.4}
h1{font-size:1.6em;margin:.2em 0}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd;padding-bottom:.2em}
.meta{color:#555}.summary{display:flex;gap:2em;align-items:center;margin:1em 0;flex-wrap:wrap}
.badge{font-size:2em;font-weight:bold;padding:.2em .6em;border-radius:.2em;color:#fff}
.pass{background:#2e9e4f}.fail{background:#c62828}
.overall{font-size:3em;font-weight:bold}.overall small{font-size:.35em;color:#555;font-weight:normal}
.groups span{display:block}
table{border-collapse:collapse;width:100%;font-size:.92em}th,td{padding:.25em .5em;border-bottom:1px solid #eee;text-align:left}
td.num,th.num{text-align:right;font-variant-numeric:tabular-nums}tr.group th{background:#f3f3f3}
.ok{color:#2e7d32;font-weight:bold}.bad{color:#c62828;font-weight:bold}
svg{font-size:11px;font-family:inherit;max-width:100%;height:auto}.views{display:flex;gap:1em;flex-wrap:wrap}
figure{display:inline-block;margin:0 1em 1em 0;vertical-align:top}figure img{max-width:440px;border:1px solid #ccc}
.note{color:#666;font-size:.9em}
)";

std::string threshold_text(const ItemScore& i) {
  const MetricUnits u = metric_units(i.metric);
  const double v = i.threshold / metric_to_si(i.metric);
  return std::string(i.direction == Direction::LowerIsBetter ? "\xE2\x89\xA4 " : "\xE2\x89\xA5 ") + human(v) +
         (u.file[0] ? std::string(" ") + u.file : "");
}

std::string value_text(const std::string& metric, double si) {
  const MetricUnits u = metric_units(metric);
  return human(si / metric_to_si(metric)) + (u.file[0] && std::isfinite(si) ? std::string(" ") + u.file : "");
}

std::string description_of(const std::string& metric) {
  const MetricInfo* info = find_metric(metric);
  return info != nullptr ? info->description : "";
}

void html_header(std::string& out, const ReportInput& in) {
  const SessionInfo& s = in.session;
  std::string title = in.scenario != nullptr ? in.scenario->title : "";
  if (title.empty()) title = !s.scenario_id.empty() ? s.scenario_id : "Session report";
  out += "<header>\n<h1 id=\"title\">" + html_escape(title) + "</h1>\n";
  std::string meta = "Session #" + std::to_string(s.id) + " · " +
                     (s.trainee_id != 0 ? "trainee #" + std::to_string(s.trainee_id) : std::string("no trainee")) +
                     " · " + (s.started_utc.empty() ? std::string("start time unknown") : s.started_utc) +
                     " · " + session_status_name(s.status) + " · input: " +
                     (s.input_source.empty() ? std::string("unknown") : s.input_source) +
                     " · seed " + std::to_string(s.seed);
  const auto [t0, t1] = time_span(in);
  meta += " · " + human(t1 - t0) + " s, " + std::to_string(in.samples.size()) + " samples";
  out += "<p class=\"meta\">" + html_escape(meta) + "</p>\n";
  if (!in.note.empty()) out += "<p class=\"meta\" id=\"note\">" + html_escape(in.note) + "</p>\n";
  if (in.scenario != nullptr)
    out += "<p class=\"meta\">Scenario " + html_escape(in.scenario->id) + " (digest " + hex64(in.scenario->digest) +
           ")</p>\n";
  const Score& sc = in.score;
  out += "<div class=\"summary\">\n<div class=\"badge " + std::string(sc.passed ? "pass" : "fail") +
         "\" id=\"verdict\">" + (sc.passed ? "PASS" : "FAIL") + "</div>\n";
  out += "<div class=\"overall\"><span id=\"overall\" data-value=\"" + json_number(sc.overall) + "\">" +
         score_text(sc.overall) + "</span><small> / 100 overall</small></div>\n";
  out += "<div class=\"groups\"><span>Efficiency <b id=\"efficiency\" data-value=\"" + json_number(sc.efficiency) +
         "\">" + score_text(sc.efficiency) + "</b></span><span>Safety <b id=\"safety\" data-value=\"" +
         json_number(sc.safety) + "\">" + score_text(sc.safety) + "</b></span></div>\n</div>\n</header>\n";
}

void html_score_table(std::string& out, const ReportInput& in) {
  const Score& sc = in.score;
  out += "<h2>Score breakdown</h2>\n";
  if (sc.items.empty()) {
    out += "<p>The scenario has no scoring rubric.</p>\n";
    return;
  }
  out += "<table id=\"score-table\">\n<thead><tr><th>Metric</th><th class=\"num\">Value</th><th "
         "class=\"num\">Threshold</th><th class=\"num\">Weight</th><th>Required</th><th>Result</th><th "
         "class=\"num\">Score</th></tr></thead>\n<tbody>\n";
  for (MetricGroup g : {MetricGroup::Efficiency, MetricGroup::Safety}) {
    const double group_score = g == MetricGroup::Efficiency ? sc.efficiency : sc.safety;
    bool any = false;
    for (const ItemScore& i : sc.items) any = any || i.group == g;
    if (!any) continue;
    out += "<tr class=\"group\"><th colspan=\"6\">" + std::string(g == MetricGroup::Efficiency ? "Efficiency" : "Safety") +
           "</th><th class=\"num\">" + score_text(group_score) + "</th></tr>\n";
    for (const ItemScore& i : sc.items) {
      if (i.group != g) continue;
      out += "<tr class=\"item\" data-metric=\"" + html_escape(i.metric) + "\" data-value=\"" + json_number(i.value) +
             "\" data-threshold=\"" + json_number(i.threshold) + "\" data-score=\"" + json_number(i.score) +
             "\" data-passed=\"" + (i.passed ? "1" : "0") + "\"><td>" + html_escape(description_of(i.metric)) +
             " <span class=\"note\">" + html_escape(i.metric) + "</span></td><td class=\"num\">" +
             html_escape(value_text(i.metric, i.value)) + "</td><td class=\"num\">" + html_escape(threshold_text(i)) +
             "</td><td class=\"num\">" + human(i.weight) + "</td><td>" + (i.required ? "required" : "") + "</td><td>" +
             (i.passed ? "<span class=\"ok\">pass</span>" : "<span class=\"bad\">fail</span>") +
             "</td><td class=\"num\">" + score_text(i.score) + "</td></tr>\n";
    }
  }
  out += "</tbody>\n</table>\n";
  out += "<p class=\"note\">An item scores 100 when it passes; a failing item scores 0, or falls linearly to 0 at "
         "its zero-score value. Group score: weighted mean of its items; overall: weighted mean of the groups. The "
         "session passes when every required item passes.</p>\n";
}

void html_metrics(std::string& out, const Metrics& m) {
  out += "<h2>All metrics</h2>\n<table id=\"metrics-table\">\n<tbody>\n";
  for (const MetricInfo& info : metric_catalogue()) {
    const double v = m.*info.member;
    out += "<tr data-metric=\"" + std::string(info.name) + "\" data-value=\"" + json_number(v) + "\"><td>" +
           html_escape(info.description) + " <span class=\"note\">" + info.name + "</span></td><td class=\"num\">" +
           html_escape(value_text(info.name, v)) + "</td></tr>\n";
  }
  out += "</tbody>\n</table>\n";
}

std::string event_detail(const Event& e) {
  switch (e.kind) {
    case EventKind::ContactOnset: return std::to_string(e.value) + " nodes in contact";
    case EventKind::GradeChange:
      return e.value >= 0 && e.value <= 3 ? std::string("to ") + anatomy::grade_name(static_cast<anatomy::Grade>(e.value))
                                          : "grade " + std::to_string(e.value);
    case EventKind::ForceLimitExceeded:
    case EventKind::SuspectedPerforation: return human(e.magnitude) + " N";
    case EventKind::TargetReached: return human(e.magnitude * 1e3) + " mm from the target";
    default: return "";
  }
}

void html_events(std::string& out, const std::vector<Event>& events) {
  out += "<h2>Events</h2>\n";
  if (events.empty()) {
    out += "<p>No events.</p>\n";
    return;
  }
  std::array<std::size_t, 16> counts{};
  for (const Event& e : events) ++counts[static_cast<std::size_t>(e.kind) & 15];
  std::string summary;
  for (std::size_t k = 0; k < counts.size(); ++k)
    if (counts[k] > 0)
      summary += (summary.empty() ? "" : ", ") + std::string(event_kind_name(static_cast<EventKind>(k))) + " " +
                 std::to_string(counts[k]);
  out += "<p class=\"note\">" + std::to_string(events.size()) + " events: " + summary + ".</p>\n";
  out += "<table id=\"event-table\">\n<thead><tr><th class=\"num\">Time (s)</th><th>Event</th><th>Detail</th></tr></thead>\n<tbody>\n";
  const std::size_t n = std::min(events.size(), kMaxHtmlEvents);
  for (std::size_t i = 0; i < n; ++i) {
    const Event& e = events[i];
    out += "<tr><td class=\"num\">" + format("%.3f", e.time) + "</td><td>" + event_kind_name(e.kind) + "</td><td>" +
           html_escape(event_detail(e)) + "</td></tr>\n";
  }
  out += "</tbody>\n</table>\n";
  if (events.size() > n)
    out += "<p class=\"note\">The first " + std::to_string(n) + " of " + std::to_string(events.size()) +
           " events are listed; report.json has all of them.</p>\n";
}

void html_key_frames(std::string& out, const std::vector<KeyFrame>& frames) {
  if (frames.empty()) return;
  out += "<h2>Key frames</h2>\n<div class=\"frames\">\n";
  for (const KeyFrame& k : frames) {
    const std::string caption = format("t = %.2f s", k.time_s) + (k.caption.empty() ? "" : ": " + k.caption);
    out += "<figure><img alt=\"" + html_escape(caption) + "\" src=\"data:image/png;base64," +
           base64_encode(k.png.data(), k.png.size()) + "\"><figcaption>" + html_escape(caption) +
           "</figcaption></figure>\n";
  }
  out += "</div>\n";
}

}  // namespace

std::string report_html(const ReportInput& in) {
  std::string out;
  out.reserve(256 * 1024);
  std::string title = in.scenario != nullptr ? in.scenario->title : in.session.scenario_id;
  out += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" "
         "content=\"width=device-width, initial-scale=1\">\n<title>" +
         html_escape("endotrainer report: " + title + " (session " + std::to_string(in.session.id) + ")") +
         "</title>\n<style>" + kStyle + "</style>\n</head>\n<body>\n";
  html_header(out, in);
  html_score_table(out, in);
  out += "<h2>Force</h2>\n" + force_svg(in);
  out += "<h2>Grade of the tip</h2>\n" + grade_svg(in);
  out += "<p class=\"note\">Grades of seed 0 eq. 4: safe, warning and dangerous by the tip's distance from the "
         "centerline relative to the local radius and curvature; outside: beyond the lumen radius.</p>\n";
  out += "<h2>Insertion depth</h2>\n" + insertion_svg(in);
  out += "<h2>Tip path over the vessel</h2>\n" + path_svgs(in);
  out += "<p class=\"note\">Patient coordinates (LPS) projected: AP seen from the front (patient's right on the "
         "left), lateral seen from the patient's left. The tip path is coloured by grade.</p>\n";
  html_metrics(out, in.metrics);
  html_events(out, in.events);
  html_key_frames(out, in.key_frames);
  out += "<footer class=\"note\"><p>endotrainer report format " + std::to_string(kReportFormatVersion) +
         "; the same data in report.json.</p></footer>\n</body>\n</html>\n";
  return out;
}

std::vector<std::string> write_report(const ReportInput& input, const std::string& dir) {
  if (dir.empty()) throw InputError("(empty report folder)", "an empty folder name", "a folder to write the report in");
  // Both texts first: a failure while producing them writes nothing.
  const std::string json = report_json(input);
  const std::string html = report_html(input);
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec || !std::filesystem::is_directory(dir)) {
    throw InputError(dir, "cannot create the report folder" + (ec ? ": " + ec.message() : std::string()),
                     "a folder that exists or can be created");
  }
  const std::string json_path = (std::filesystem::path(dir) / "report.json").string();
  const std::string html_path = (std::filesystem::path(dir) / "report.html").string();
  write_files_atomic({{json_path, json}, {html_path, html}});  // both new, or both as they were
  return {json_path, html_path};
}

}  // namespace endo::trainer
