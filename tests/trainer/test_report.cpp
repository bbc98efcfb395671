// Session reports (trainer/report.h): the JSON parses back with a strict
// parser written here and round-trips every number bit for bit; text is
// escaped; the HTML's score numbers and SVG geometry are the known ones; the
// files are written atomically; the page stays small for a 10-minute session.
#include <gtest/gtest.h>

#include <algorithm>
#include <charconv>
#include <csignal>
#include <cmath>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <random>
#include <regex>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <sys/resource.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <vector>

#include "engine/anatomy/grading.h"
#include "engine/anatomy/marching_cubes.h"
#include "engine/anatomy/phantom.h"
#include "engine/anatomy/surface_ops.h"
#include "engine/error.h"
#include "engine/file_util.h"
#include "engine/render/frame.h"
#include "trainer/metrics.h"
#include "trainer/report.h"
#include "trainer/scenario.h"
#include "trainer/scoring.h"

namespace endo::trainer {
namespace {

namespace fs = std::filesystem;
using anatomy::Grade;

// ---------------------------------------------------------------------------
// A strict JSON parser (RFC 8259) for reading the report back.

struct Json {
  enum Type { Null, Bool, Number, String, Array, Object } type = Null;
  bool b = false;
  double num = 0.0;
  std::string str;
  std::vector<Json> arr;
  std::vector<std::pair<std::string, Json>> obj;

  bool has(const std::string& k) const {
    for (const auto& kv : obj)
      if (kv.first == k) return true;
    return false;
  }
  const Json& operator[](const std::string& k) const {
    if (type != Object) throw std::runtime_error("not an object looking up " + k);
    for (const auto& kv : obj)
      if (kv.first == k) return kv.second;
    throw std::runtime_error("no key " + k);
  }
  const Json& operator[](std::size_t i) const { return arr.at(i); }
  // A number, or NaN for null (the report's encoding of NaN/Inf).
  double number() const {
    if (type == Null) return std::numeric_limits<double>::quiet_NaN();
    if (type != Number) throw std::runtime_error("not a number");
    return num;
  }
};

class JsonParser {
 public:
  explicit JsonParser(std::string_view text) : s_(text) {}
  Json parse() {
    Json v = value();
    ws();
    if (i_ != s_.size()) fail("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw std::runtime_error("JSON at " + std::to_string(i_) + ": " + what);
  }
  void ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\n' || s_[i_] == '\r' || s_[i_] == '\t')) ++i_;
  }
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++i_;
  }
  void literal(std::string_view word) {
    if (s_.substr(i_, word.size()) != word) fail("bad literal");
    i_ += word.size();
  }
  Json value() {
    ws();
    Json v;
    const char c = peek();
    if (c == '{') {
      v.type = Json::Object;
      ++i_;
      ws();
      if (peek() == '}') {
        ++i_;
        return v;
      }
      for (;;) {
        ws();
        std::string k = string();
        ws();
        expect(':');
        v.obj.emplace_back(std::move(k), value());
        ws();
        if (peek() == ',') {
          ++i_;
          continue;
        }
        expect('}');
        return v;
      }
    }
    if (c == '[') {
      v.type = Json::Array;
      ++i_;
      ws();
      if (peek() == ']') {
        ++i_;
        return v;
      }
      for (;;) {
        v.arr.push_back(value());
        ws();
        if (peek() == ',') {
          ++i_;
          continue;
        }
        expect(']');
        return v;
      }
    }
    if (c == '"') {
      v.type = Json::String;
      v.str = string();
      return v;
    }
    if (c == 't') {
      literal("true");
      v.type = Json::Bool;
      v.b = true;
      return v;
    }
    if (c == 'f') {
      literal("false");
      v.type = Json::Bool;
      return v;
    }
    if (c == 'n') {
      literal("null");
      return v;
    }
    v.type = Json::Number;
    v.num = number();
    return v;
  }
  double number() {
    const std::size_t start = i_;
    if (peek() == '-') ++i_;
    if (peek() == '0') {
      ++i_;
    } else if (peek() >= '1' && peek() <= '9') {
      while (std::isdigit(static_cast<unsigned char>(peek()))) ++i_;
    } else {
      fail("bad number");
    }
    if (peek() == '.') {
      ++i_;
      if (!std::isdigit(static_cast<unsigned char>(peek()))) fail("bad fraction");
      while (std::isdigit(static_cast<unsigned char>(peek()))) ++i_;
    }
    if (peek() == 'e' || peek() == 'E') {
      ++i_;
      if (peek() == '+' || peek() == '-') ++i_;
      if (!std::isdigit(static_cast<unsigned char>(peek()))) fail("bad exponent");
      while (std::isdigit(static_cast<unsigned char>(peek()))) ++i_;
    }
    double d = 0.0;
    const auto r = std::from_chars(s_.data() + start, s_.data() + i_, d);
    if (r.ec != std::errc() || r.ptr != s_.data() + i_) fail("from_chars");
    return d;
  }
  unsigned hex4() {
    if (i_ + 4 > s_.size()) fail("short \\u");
    unsigned v = 0;
    for (int k = 0; k < 4; ++k) {
      const char c = s_[i_++];
      v <<= 4;
      if (c >= '0' && c <= '9') v |= static_cast<unsigned>(c - '0');
      else if (c >= 'a' && c <= 'f') v |= static_cast<unsigned>(c - 'a' + 10);
      else if (c >= 'A' && c <= 'F') v |= static_cast<unsigned>(c - 'A' + 10);
      else fail("bad hex");
    }
    return v;
  }
  static void utf8(std::string& out, unsigned cp) {
    if (cp < 0x80) {
      out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      out += static_cast<char>(0xC0 | (cp >> 6));
      out += static_cast<char>(0x80 | (cp & 63));
    } else if (cp < 0x10000) {
      out += static_cast<char>(0xE0 | (cp >> 12));
      out += static_cast<char>(0x80 | ((cp >> 6) & 63));
      out += static_cast<char>(0x80 | (cp & 63));
    } else {
      out += static_cast<char>(0xF0 | (cp >> 18));
      out += static_cast<char>(0x80 | ((cp >> 12) & 63));
      out += static_cast<char>(0x80 | ((cp >> 6) & 63));
      out += static_cast<char>(0x80 | (cp & 63));
    }
  }
  std::string string() {
    expect('"');
    std::string out;
    for (;;) {
      if (i_ >= s_.size()) fail("unterminated string");
      const unsigned char c = static_cast<unsigned char>(s_[i_++]);
      if (c == '"') return out;
      if (c < 0x20) fail("raw control character in a string");
      if (c != '\\') {
        out += static_cast<char>(c);
        continue;
      }
      const char e = s_[i_++];
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'n': out += '\n'; break;
        case 'r': out += '\r'; break;
        case 't': out += '\t'; break;
        case 'u': {
          unsigned cp = hex4();
          if (cp >= 0xD800 && cp < 0xDC00) {
            literal("\\u");
            const unsigned lo = hex4();
            if (lo < 0xDC00 || lo > 0xDFFF) fail("bad surrogate pair");
            cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
          }
          utf8(out, cp);
          break;
        }
        default: fail("bad escape");
      }
    }
  }
  std::string_view s_;
  std::size_t i_ = 0;
};

Json parse_json(const std::string& text) { return JsonParser(text).parse(); }

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// ---------------------------------------------------------------------------
// Inputs

// n samples at 1 kHz; fill(i, sample) sets the rest.
template <class Fill>
std::vector<Sample> make_samples(std::size_t n, Fill fill) {
  std::vector<Sample> out(n);
  for (std::size_t i = 0; i < n; ++i) {
    out[i].time = static_cast<double>(i) * 1e-3;
    fill(i, out[i]);
  }
  return out;
}

Scenario small_scenario() {
  Scenario sc;
  sc.id = "unit_case";
  sc.title = "Unit case";
  sc.digest = 0xfedcba9876543210ull;
  sc.limits.time = 600;
  sc.limits.fluoroscopy_time = 300;
  sc.limits.contrast = 50e-6;
  sc.limits.max_force = 1.5;
  sc.limits.perforation_force = 3.0;
  sc.limits.perforation_dwell = 0.2;
  ScenarioTarget t;
  t.name = "target";
  t.point = Eigen::Vector3d(0.02, 0.0, 0.05);
  t.success_radius = 4e-3;
  sc.targets.push_back(t);
  return sc;
}

Score some_score() {
  Score s;
  ItemScore a;
  a.metric = "path_length_mm";
  a.group = MetricGroup::Efficiency;
  a.value = 0.4123456789012345;
  a.threshold = 0.4;
  a.weight = 1.0;
  a.passed = false;
  a.score = 97.94238683127572;
  ItemScore b;
  b.metric = "max_contact_force_n";
  b.group = MetricGroup::Safety;
  b.value = 1.2345678901234567;
  b.threshold = 1.5;
  b.weight = 2.0;
  b.required = true;
  b.passed = true;
  b.score = 100.0;
  ItemScore c;
  c.metric = "time_to_target_s";
  c.group = MetricGroup::Efficiency;
  c.value = std::numeric_limits<double>::quiet_NaN();
  c.threshold = 120.0;
  c.passed = false;
  c.score = 0.0;
  s.items = {a, b, c};
  s.efficiency = 48.97119341563786;
  s.safety = 100.0;
  s.overall = 74.48559670781893;
  s.passed = true;
  return s;
}

ReportInput basic_input(const Scenario* sc) {
  ReportInput in;
  in.scenario = sc;
  in.session.id = 42;
  in.session.trainee_id = 7;
  in.session.scenario_id = "unit_case";
  in.session.scenario_digest = 0xfedcba9876543210ull;
  in.session.seed = 18446744073709551557ull;  // needs all 64 bits
  in.session.input_source = "script";
  in.session.started_utc = "2026-12-12T10:00:00Z";
  in.session.ended_utc = "2026-12-12T10:00:04Z";
  in.session.status = SessionStatus::Complete;
  in.samples = make_samples(4000, [](std::size_t i, Sample& s) {
    const double t = static_cast<double>(i) * 1e-3;
    s.insertion = 0.01 * t;
    s.tip_position = {0.005 * t, 0.001 * t, 0.0125 * t};
    s.contact_force = 0.1 + 0.05 * std::sin(t);
    s.feedback_force = 0.8 * s.contact_force;
  });
  in.metrics.path_length = 0.05431;
  in.metrics.sparc = std::numeric_limits<double>::quiet_NaN();
  in.metrics.time_to_target = std::numeric_limits<double>::quiet_NaN();
  in.metrics.max_contact_force = 0.15;
  in.score = some_score();
  in.events = {{0.5, EventKind::ContactOnset, 3, 0.0},
               {1.25, EventKind::GradeChange, 1, std::numeric_limits<double>::quiet_NaN()},
               {2.0, EventKind::SuspectedPerforation, 0, 3.25}};
  return in;
}

// Attribute `name` of every element matching `tag` inside the element with id.
std::string element_by_id(const std::string& html, const std::string& id) {
  const std::size_t at = html.find("id=\"" + id + "\"");
  if (at == std::string::npos) throw std::runtime_error("no element " + id);
  const std::size_t open = html.rfind('<', at);
  const std::size_t close = html.find('>', at);
  return html.substr(open, close - open + 1);
}

std::string attr(const std::string& element, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const std::size_t at = element.find(key);
  if (at == std::string::npos) throw std::runtime_error("no attribute " + name + " in " + element);
  const std::size_t start = at + key.size();
  return element.substr(start, element.find('"', start) - start);
}

double attr_number(const std::string& element, const std::string& name) {
  const std::string v = attr(element, name);
  if (v == "null") return std::numeric_limits<double>::quiet_NaN();
  double d = 0.0;
  const auto r = std::from_chars(v.data(), v.data() + v.size(), d);
  if (r.ec != std::errc() || r.ptr != v.data() + v.size()) throw std::runtime_error("not a number: " + v);
  return d;
}

// All start tags <tag ...> inside the (first) svg with the given id.
std::vector<std::string> tags_in_svg(const std::string& html, const std::string& svg_id, const std::string& tag) {
  const std::size_t start = html.find("id=\"" + svg_id + "\"");
  if (start == std::string::npos) throw std::runtime_error("no svg " + svg_id);
  const std::size_t end = html.find("</svg>", start);
  std::vector<std::string> out;
  for (std::size_t at = html.find("<" + tag + " ", start); at != std::string::npos && at < end;
       at = html.find("<" + tag + " ", at + 1))
    out.push_back(html.substr(at, html.find('>', at) - at + 1));
  return out;
}

std::vector<std::pair<double, double>> points_of(const std::string& element) {
  std::vector<std::pair<double, double>> out;
  const std::string p = attr(element, "points");
  std::size_t i = 0;
  while (i < p.size()) {
    while (i < p.size() && p[i] == ' ') ++i;
    if (i >= p.size()) break;
    double x = 0, y = 0;
    auto r = std::from_chars(p.data() + i, p.data() + p.size(), x);
    i = static_cast<std::size_t>(r.ptr - p.data()) + 1;  // the comma
    r = std::from_chars(p.data() + i, p.data() + p.size(), y);
    i = static_cast<std::size_t>(r.ptr - p.data());
    out.emplace_back(x, y);
  }
  return out;
}

// ---------------------------------------------------------------------------
// Text helpers

TEST(Report, JsonNumbersRoundTripExactly) {
  std::mt19937_64 rng(20261212);
  for (int k = 0; k < 100000; ++k) {
    double d = 0.0;
    const std::uint64_t bits = rng();
    std::memcpy(&d, &bits, sizeof d);
    if (!std::isfinite(d)) {
      EXPECT_EQ(json_number(d), "null");
      continue;
    }
    const Json j = parse_json(json_number(d));
    ASSERT_EQ(j.type, Json::Number);
    ASSERT_TRUE(same_bits(j.num, d)) << json_number(d);
  }
  EXPECT_EQ(json_number(0.1), "0.1");  // shortest form
  EXPECT_EQ(json_number(1e-3), "0.001");
  EXPECT_EQ(json_number(std::numeric_limits<double>::quiet_NaN()), "null");
  EXPECT_EQ(json_number(std::numeric_limits<double>::infinity()), "null");
  EXPECT_EQ(json_number(-std::numeric_limits<double>::infinity()), "null");
  EXPECT_TRUE(same_bits(parse_json(json_number(-0.0)).num, -0.0));
}

TEST(Report, JsonStringEscaping) {
  const std::string raw = std::string("q\"b\\s/n\nt\tr\rb\bf\f") + '\x01' + '\x1f' + "</script>" + "\xC3\xA9\xE2\x89\xA4\xF0\x9F\x98\x80" + "\x7f";
  const std::string q = json_quote(raw);
  for (char c : q) EXPECT_GE(static_cast<unsigned char>(c), 0x20) << "raw control character in " << q;
  EXPECT_NE(q.find("\\u0001"), std::string::npos);
  EXPECT_NE(q.find("\\u001f"), std::string::npos);
  EXPECT_NE(q.find("<\\/script>"), std::string::npos);
  EXPECT_EQ(q.find("</"), std::string::npos);
  EXPECT_NE(q.find("\xC3\xA9\xE2\x89\xA4\xF0\x9F\x98\x80"), std::string::npos);  // UTF-8 passes through
  const Json j = parse_json(q);
  ASSERT_EQ(j.type, Json::String);
  EXPECT_EQ(j.str, raw);
  // Invalid UTF-8 (a lone continuation byte, a truncated sequence, an overlong
  // form, a surrogate) → one U+FFFD per byte.
  const Json bad = parse_json(json_quote("a\x80" "b\xE2\x89" "c\xC0\xAF" "d\xED\xA0\x80"));
  EXPECT_EQ(bad.str, "a\xEF\xBF\xBD" "b\xEF\xBF\xBD\xEF\xBF\xBD" "c\xEF\xBF\xBD\xEF\xBF\xBD"
                     "d\xEF\xBF\xBD\xEF\xBF\xBD\xEF\xBF\xBD");
}

TEST(Report, HtmlEscapeAndBase64) {
  EXPECT_EQ(html_escape("<a href=\"x\">Tom & Jerry's</a>"),
            "&lt;a href=&quot;x&quot;&gt;Tom &amp; Jerry&#39;s&lt;/a&gt;");
  // RFC 4648 §10 test vectors.
  const auto b64 = [](const std::string& s) {
    return base64_encode(reinterpret_cast<const unsigned char*>(s.data()), s.size());
  };
  EXPECT_EQ(b64(""), "");
  EXPECT_EQ(b64("f"), "Zg==");
  EXPECT_EQ(b64("fo"), "Zm8=");
  EXPECT_EQ(b64("foo"), "Zm9v");
  EXPECT_EQ(b64("foob"), "Zm9vYg==");
  EXPECT_EQ(b64("fooba"), "Zm9vYmE=");
  EXPECT_EQ(b64("foobar"), "Zm9vYmFy");
  const unsigned char high[] = {0xff, 0xfe, 0xfd};
  EXPECT_EQ(base64_encode(high, 3), "//79");
}

// ---------------------------------------------------------------------------
// JSON document

TEST(Report, JsonDocumentCarriesEverythingExactly) {
  const Scenario sc = small_scenario();
  ReportInput in = basic_input(&sc);
  const Json j = parse_json(report_json(in));
  EXPECT_EQ(j["endotrainer_report"].number(), 1.0);
  EXPECT_EQ(j["scenario"]["id"].str, "unit_case");
  EXPECT_EQ(j["scenario"]["digest"].str, "fedcba9876543210");
  EXPECT_TRUE(same_bits(j["scenario"]["limits"]["contrast_m3"].number(), 50e-6));
  EXPECT_EQ(j["scenario"]["limits"]["max_force_n"].number(), 1.5);
  EXPECT_EQ(j["session"]["id"].number(), 42.0);
  EXPECT_EQ(j["session"]["status"].str, "complete");
  EXPECT_EQ(j["session"]["seed"].str, "18446744073709551557");
  EXPECT_EQ(j["session"]["input_source"].str, "script");
  EXPECT_EQ(j["session"]["sample_count"].number(), 4000.0);
  EXPECT_TRUE(same_bits(j["session"]["duration_s"].number(), in.samples.back().time + 1e-3));

  // Every catalogue metric, bit-exact, NaN → null, with its SI unit.
  const Json& m = j["metrics"];
  EXPECT_EQ(m.obj.size(), metric_catalogue().size());
  for (const MetricInfo& info : metric_catalogue()) {
    const double v = in.metrics.*info.member;
    const Json& e = m[info.name];
    if (std::isnan(v)) {
      EXPECT_EQ(e["value"].type, Json::Null) << info.name;
    } else {
      EXPECT_TRUE(same_bits(e["value"].number(), v)) << info.name;
    }
  }
  EXPECT_EQ(m["path_length_mm"]["unit"].str, "m");
  EXPECT_EQ(m["contrast_ml"]["unit"].str, "m^3");
  EXPECT_EQ(m["max_contact_force_n"]["unit"].str, "N");
  EXPECT_EQ(m["sparc"]["unit"].str, "1");
  EXPECT_EQ(m["sparc"]["value"].type, Json::Null);

  // The score, bit-exact.
  const Json& s = j["score"];
  EXPECT_TRUE(same_bits(s["overall"].number(), in.score.overall));
  EXPECT_TRUE(same_bits(s["efficiency"].number(), in.score.efficiency));
  EXPECT_TRUE(same_bits(s["safety"].number(), in.score.safety));
  EXPECT_EQ(s["passed"].b, true);
  ASSERT_EQ(s["items"].arr.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    const ItemScore& want = in.score.items[i];
    const Json& got = s["items"][i];
    EXPECT_EQ(got["metric"].str, want.metric);
    EXPECT_EQ(got["group"].str, metric_group_name(want.group));
    EXPECT_EQ(got["direction"].str, direction_name(want.direction));
    EXPECT_EQ(got["required"].b, want.required);
    EXPECT_EQ(got["passed"].b, want.passed);
    EXPECT_TRUE(same_bits(got["threshold"].number(), want.threshold));
    EXPECT_TRUE(same_bits(got["weight"].number(), want.weight));
    EXPECT_TRUE(same_bits(got["score"].number(), want.score));
    if (std::isnan(want.value)) {
      EXPECT_EQ(got["value"].type, Json::Null);
    } else {
      EXPECT_TRUE(same_bits(got["value"].number(), want.value));
    }
  }

  ASSERT_EQ(j["events"].arr.size(), 3u);
  EXPECT_EQ(j["events"][1]["kind"].str, "grade_change");
  EXPECT_EQ(j["events"][1]["value"].number(), 1.0);
  EXPECT_EQ(j["events"][1]["magnitude"].type, Json::Null);
  EXPECT_EQ(j["events"][2]["magnitude"].number(), 3.25);
}

TEST(Report, TimeSeriesBinsAt20HzWithPeaksAndWorstGrade) {
  ReportInput in = basic_input(nullptr);
  // A 1 ms force spike at t = 1.017 s and a 1 ms dangerous sample at 2.049 s.
  in.samples[1017].contact_force = 2.75;
  in.samples[1017].feedback_force = 2.5;
  in.samples[2049].grade = Grade::Dangerous;
  in.samples[3000].target_distance = std::numeric_limits<double>::infinity();
  const Json j = parse_json(report_json(in));
  EXPECT_EQ(j["scenario"].type, Json::Null);
  const Json& ts = j["time_series"];
  ASSERT_EQ(ts["time_s"].arr.size(), 80u);  // 4 s at 20 Hz
  for (std::size_t b = 0; b < 80; ++b) {
    const std::size_t first = b * 50;
    ASSERT_TRUE(same_bits(ts["time_s"][b].number(), in.samples[first].time)) << b;
    ASSERT_TRUE(same_bits(ts["insertion_m"][b].number(), in.samples[first].insertion)) << b;
    ASSERT_TRUE(same_bits(ts["tip_position_m"][b][2].number(), in.samples[first].tip_position[2])) << b;
    double peak = 0.0;
    for (std::size_t i = first; i < first + 50; ++i) peak = std::max(peak, in.samples[i].contact_force);
    ASSERT_TRUE(same_bits(ts["contact_force_n"][b].number(), peak)) << b;
    ASSERT_EQ(ts["grade"][b].number(), b == 40 ? 2.0 : 0.0) << b;
  }
  EXPECT_EQ(ts["contact_force_n"][20].number(), 2.75);
  EXPECT_EQ(ts["feedback_force_n"][20].number(), 2.5);
  EXPECT_EQ(ts["target_distance_m"][60].type, Json::Null);  // +Inf
  EXPECT_EQ(ts["grade_names"][2].str, "dangerous");
}

// ---------------------------------------------------------------------------
// HTML page

TEST(Report, HtmlEscapesUserTextAndIsSelfContained) {
  Scenario sc = small_scenario();
  sc.title = "</script><script>alert('x')</script> & \"quoted\" <b>bold</b>";
  sc.targets[0].name = "<img src=x onerror=alert(1)>";
  ReportInput in = basic_input(&sc);
  in.session.input_source = "</style>";
  KeyFrame k;
  k.time_s = 1.5;
  k.caption = "ostium <\"reached\">";
  render::Frame frame;
  frame.width = 4;
  frame.height = 3;
  for (int i = 0; i < 12; ++i) frame.rgba.insert(frame.rgba.end(), {std::uint8_t(20 * i), 100, 200, 255});
  const std::vector<std::uint8_t> png = render::encode_png(frame);
  k.png.assign(png.begin(), png.end());
  in.key_frames.push_back(k);
  const std::string html = report_html(in);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("</script>"), std::string::npos);
  EXPECT_EQ(html.find("<img src=x"), std::string::npos);
  EXPECT_EQ(html.find("<b>bold"), std::string::npos);
  EXPECT_EQ(html.find("</style>"), html.find("</style>\n</head>"));  // only the page's own
  EXPECT_NE(html.find("&lt;/script&gt;&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt; &amp; &quot;quoted&quot;"),
            std::string::npos);
  EXPECT_NE(html.find("&lt;img src=x onerror=alert(1)&gt;"), std::string::npos);
  EXPECT_NE(html.find("ostium &lt;&quot;reached&quot;&gt;"), std::string::npos);
  // No external resource: every src/href is a data: URI.
  for (const char* key : {"src=\"", "href=\""}) {
    for (std::size_t at = html.find(key); at != std::string::npos; at = html.find(key, at + 1))
      EXPECT_EQ(html.compare(at + std::strlen(key), 5, "data:"), 0) << html.substr(at, 60);
  }
  EXPECT_EQ(html.find("http://", html.find("<body")), html.find("http://www.w3.org/2000/svg"));
  EXPECT_EQ(html.find("https://"), std::string::npos);
  // The key frame decodes back to the same image.
  const std::string b64 = base64_encode(k.png.data(), k.png.size());
  const std::size_t at = html.find("data:image/png;base64," + b64 + "\"");
  ASSERT_NE(at, std::string::npos);
  EXPECT_EQ(render::decode_png(png).rgba, frame.rgba);
}

TEST(Report, HtmlScoreNumbersAreTheScores) {
  const Scenario sc = small_scenario();
  const ReportInput in = basic_input(&sc);
  const std::string html = report_html(in);
  EXPECT_TRUE(same_bits(attr_number(element_by_id(html, "overall"), "data-value"), in.score.overall));
  EXPECT_TRUE(same_bits(attr_number(element_by_id(html, "efficiency"), "data-value"), in.score.efficiency));
  EXPECT_TRUE(same_bits(attr_number(element_by_id(html, "safety"), "data-value"), in.score.safety));
  EXPECT_NE(html.find(">74.5</span><small> / 100 overall"), std::string::npos);  // displayed, 1 decimal
  EXPECT_NE(html.find("id=\"verdict\">PASS<"), std::string::npos);
  // One row per item with its exact numbers; displayed in the metric's file unit.
  for (const ItemScore& i : in.score.items) {
    const std::size_t at = html.find("<tr class=\"item\" data-metric=\"" + i.metric + "\"");
    ASSERT_NE(at, std::string::npos) << i.metric;
    const std::string row = html.substr(at, html.find('>', at) - at + 1);
    EXPECT_TRUE(same_bits(attr_number(row, "data-score"), i.score));
    EXPECT_TRUE(same_bits(attr_number(row, "data-threshold"), i.threshold));
    if (std::isnan(i.value)) {
      EXPECT_EQ(attr(row, "data-value"), "null");
    } else {
      EXPECT_TRUE(same_bits(attr_number(row, "data-value"), i.value));
    }
    EXPECT_EQ(attr(row, "data-passed"), i.passed ? "1" : "0");
  }
  EXPECT_NE(html.find(">412.3 mm</td><td class=\"num\">\xE2\x89\xA4 400 mm</td>"), std::string::npos);
  EXPECT_NE(html.find(">97.9</td></tr>"), std::string::npos);
  // Failing the verdict flips the badge.
  ReportInput failed = in;
  failed.score.passed = false;
  EXPECT_NE(report_html(failed).find("id=\"verdict\">FAIL<"), std::string::npos);
}

TEST(Report, GradeBandBoundariesAtTheKnownTimes) {
  ReportInput in = basic_input(nullptr);
  // safe [0, 1.5), warning [1.5, 2.25), dangerous [2.25, 2.5), outside
  // [2.5, 2.501), safe [2.501, 4.0).
  const std::size_t bounds[] = {0, 1500, 2250, 2500, 2501, 4000};
  const Grade grades[] = {Grade::Safe, Grade::Warning, Grade::Dangerous, Grade::Outside, Grade::Safe};
  for (std::size_t r = 0; r < 5; ++r)
    for (std::size_t i = bounds[r]; i < bounds[r + 1]; ++i) in.samples[i].grade = grades[r];
  const std::string html = report_html(in);
  EXPECT_EQ(attr(element_by_id(html, "grade-timeline").substr(0), "id"), "grade-timeline");
  const std::vector<std::string> rects = tags_in_svg(html, "grade-timeline", "rect");
  std::vector<std::string> band;
  for (const std::string& r : rects)
    if (r.find("data-t0=") != std::string::npos) band.push_back(r);
  ASSERT_EQ(band.size(), 5u);
  const double t_end = in.samples.back().time + 1e-3;
  const double x_start = attr_number(band.front(), "x");
  double total = 0.0;
  for (const std::string& r : band) total += attr_number(r, "width");
  for (std::size_t r = 0; r < 5; ++r) {
    const double t0 = attr_number(band[r], "data-t0"), t1 = attr_number(band[r], "data-t1");
    EXPECT_TRUE(same_bits(t0, in.samples[bounds[r]].time)) << r;
    EXPECT_TRUE(same_bits(t1, bounds[r + 1] < 4000 ? in.samples[bounds[r + 1]].time : t_end)) << r;
    EXPECT_EQ(attr(band[r], "data-grade"), anatomy::grade_name(grades[r]));
    // Geometry: x and width proportional to the times (to the 0.001 px written).
    EXPECT_NEAR(attr_number(band[r], "x"), x_start + t0 / t_end * total, 2e-3) << r;
    EXPECT_NEAR(attr_number(band[r], "width"), (t1 - t0) / t_end * total, 2e-3) << r;
  }
  EXPECT_NEAR(attr_number(band[0], "data-t1"), 1.5, 1e-12);
  EXPECT_NEAR(attr_number(band[3], "width"), 1e-3 / t_end * total, 2e-3);  // a 1 ms excursion stays visible in the data
}

TEST(Report, GradeBandBinsFlickerToTheWorstGradePerColumn) {
  ReportInput in = basic_input(nullptr);
  in.samples = make_samples(10000, [](std::size_t i, Sample& s) { s.grade = i % 2 ? Grade::Warning : Grade::Safe; });
  in.samples[5003].grade = Grade::Dangerous;  // [5.003, 5.004), inside one column
  const std::string html = report_html(in);
  EXPECT_NE(html.find("class=\"grade-band\" data-binned=\"1\""), std::string::npos);
  std::vector<std::string> band;
  for (const std::string& r : tags_in_svg(html, "grade-timeline", "rect"))
    if (r.find("data-t0=") != std::string::npos) band.push_back(r);
  // Every column holds safe and warning samples (a column is 10 s / width ≥ 2 ms):
  // warning everywhere except the one column with the dangerous sample.
  ASSERT_EQ(band.size(), 3u);
  EXPECT_EQ(attr(band[0], "data-grade"), "warning");
  EXPECT_EQ(attr(band[1], "data-grade"), "dangerous");
  EXPECT_EQ(attr(band[2], "data-grade"), "warning");
  EXPECT_LE(attr_number(band[1], "data-t0"), 5.003);
  EXPECT_GE(attr_number(band[1], "data-t1"), 5.004);
  EXPECT_LT(attr_number(band[1], "data-t1") - attr_number(band[1], "data-t0"), 0.03);  // one column
  EXPECT_EQ(attr_number(band[0], "data-t0"), 0.0);
  EXPECT_NEAR(attr_number(band[2], "data-t1"), 10.0, 1e-9);
}

TEST(Report, ForcePlotKeepsAOneMillisecondSpikeAndDrawsTheLimits) {
  const Scenario sc = small_scenario();
  ReportInput in = basic_input(&sc);
  in.samples[2345].contact_force = 2.2;  // between the limit (1.5) and perforation (3.0)
  const std::string html = report_html(in);
  const std::vector<std::string> lines = tags_in_svg(html, "force-plot", "line");
  double y_limit = NAN, y_perf = NAN;
  for (const std::string& l : lines) {
    if (l.find("class=\"limit-max-force\"") != std::string::npos) {
      EXPECT_EQ(attr_number(l, "data-value"), 1.5);
      y_limit = attr_number(l, "y1");
    }
    if (l.find("class=\"limit-perforation\"") != std::string::npos) {
      EXPECT_EQ(attr_number(l, "data-value"), 3.0);
      y_perf = attr_number(l, "y1");
    }
  }
  ASSERT_TRUE(std::isfinite(y_limit) && std::isfinite(y_perf));
  // The value axis from the two limit lines: v(y) linear.
  const auto value_at = [&](double y) { return 1.5 + (y - y_limit) * (3.0 - 1.5) / (y_perf - y_limit); };
  std::string contact;
  for (const std::string& p : tags_in_svg(html, "force-plot", "polyline"))
    if (p.find("class=\"contact-force\"") != std::string::npos) contact = p;
  ASSERT_FALSE(contact.empty());
  const auto pts = points_of(contact);
  double top = 1e9;
  for (const auto& p : pts) top = std::min(top, p.second);
  const double px_per_n = std::abs((y_perf - y_limit) / 1.5);
  EXPECT_NEAR(value_at(top), 2.2, 0.06 / px_per_n + 1e-9);  // the peak, to the 0.1 px written
  EXPECT_LE(pts.size(), 4u * 820u + 1u);  // M4: ≤ 4 points per pixel column
  EXPECT_GT(pts.size(), 820u);
  // The suspected perforation event is marked.
  EXPECT_NE(html.find("<title>suspected_perforation at 2 s</title>"), std::string::npos);
}

TEST(Report, TipPathProjectionsAreOrientedAndGraded) {
  const Scenario sc = small_scenario();
  ReportInput in = basic_input(&sc);
  // 0–1 s: +x (towards patient left); 1–2 s: +z (superior); 2–3 s: +y
  // (posterior) while dangerous; 3–4 s: still.
  in.samples = make_samples(4000, [](std::size_t i, Sample& s) {
    const double t = static_cast<double>(i) * 1e-3;
    s.tip_position = {0.02 * std::min(t, 1.0), 0.02 * std::clamp(t - 2.0, 0.0, 1.0), 0.05 * std::clamp(t - 1.0, 0.0, 1.0)};
    s.grade = (t >= 2.0 && t < 3.0) ? Grade::Dangerous : Grade::Safe;
  });
  const std::string html = report_html(in);
  const auto path = [&](const std::string& svg) {
    std::vector<std::pair<std::string, std::vector<std::pair<double, double>>>> out;
    for (const std::string& p : tags_in_svg(html, svg, "polyline"))
      if (p.find("data-grade=") != std::string::npos) out.emplace_back(attr(p, "data-grade"), points_of(p));
    return out;
  };
  const auto ap = path("path-ap");
  ASSERT_EQ(ap.size(), 2u);  // safe up to 2 s, then dangerous (the still end adds no point)
  EXPECT_EQ(ap[0].first, "safe");
  EXPECT_EQ(ap[1].first, "dangerous");
  const auto& a = ap[0].second;
  // AP: +x to the right, +z up; scale: 20 mm in x equals 20 mm in z.
  const auto p0 = a.front();
  double max_x = -1e9;
  for (const auto& q : a) max_x = std::max(max_x, q.first);
  const auto p_corner = *std::find_if(a.begin(), a.end(), [&](const auto& q) { return q.first >= max_x - 0.05; });
  const auto p_top = a.back();
  EXPECT_GT(p_corner.first - p0.first, 10.0);             // moved right
  EXPECT_NEAR(p_corner.second, p0.second, 0.11);
  EXPECT_LT(p_top.second - p_corner.second, -10.0);       // moved up
  EXPECT_NEAR((p0.second - p_top.second) / (p_corner.first - p0.first), 2.5, 0.02);  // 50 mm / 20 mm
  // In AP the posterior motion is along the viewing direction: no travel.
  for (const auto& q : ap[1].second) EXPECT_NEAR(q.first, p_top.first, 0.11);
  // Lateral: +y to the right.
  const auto lat = path("path-lateral");
  bool posterior = false;
  for (const auto& [grade, pts] : lat)
    if (grade == "dangerous") posterior = posterior || pts.back().first - pts.front().first > 10.0;
  EXPECT_TRUE(posterior);
  // The target is drawn at its success radius.
  const auto circles = tags_in_svg(html, "path-ap", "circle");
  ASSERT_FALSE(circles.empty());
  const double scale = (p_corner.first - p0.first) / 0.02;  // px per m
  bool found = false;
  for (const auto& c : circles)
    if (c.find("class=\"target\"") != std::string::npos) {
      found = true;
      EXPECT_NEAR(attr_number(c, "r"), 4e-3 * scale, 0.11);
      EXPECT_NEAR(attr_number(c, "cx"), p0.first + 0.02 * scale, 0.2);
      EXPECT_NEAR(attr_number(c, "cy"), p0.second - 0.05 * scale, 0.2);
    }
  EXPECT_TRUE(found);
}

TEST(Report, LumenSilhouetteOfACylinderIsItsOutline) {
  // An open cylinder along z (radius 10 mm, 50 mm long, 24 sides with vertices
  // at 0° and 180°): in AP the silhouette is the two lines x = ±R and the two
  // end rims (boundary edges) seen edge-on as horizontal lines.
  anatomy::TriangleMesh m;
  const int sides = 24, rings = 11;
  const double R = 0.01, L = 0.05;
  for (int k = 0; k < rings; ++k)
    for (int j = 0; j < sides; ++j) {
      const double phi = 2.0 * M_PI * j / sides;
      m.vertices.emplace_back(R * std::cos(phi), R * std::sin(phi), L * k / (rings - 1));
    }
  for (int k = 0; k + 1 < rings; ++k)
    for (int j = 0; j < sides; ++j) {
      const int a = k * sides + j, b = k * sides + (j + 1) % sides, c = a + sides, d = b + sides;
      m.facets.push_back({a, b, d});
      m.facets.push_back({a, d, c});
    }
  ReportInput in = basic_input(nullptr);
  in.samples.clear();
  in.lumen = &m;
  const std::string html = report_html(in);
  for (const char* svg : {"path-ap", "path-lateral"}) {
    const std::vector<std::string> paths = tags_in_svg(html, svg, "path");
    std::string d;
    for (const auto& p : paths)
      if (p.find("class=\"lumen-outline\"") != std::string::npos) d = attr(p, "d");
    ASSERT_FALSE(d.empty()) << svg;
    const std::regex seg("M([-0-9.]+) ([-0-9.]+)L([-0-9.]+) ([-0-9.]+)");
    std::set<double> xs, ys;
    double vertical = 0.0;
    int count = 0;
    for (auto it = std::sregex_iterator(d.begin(), d.end(), seg); it != std::sregex_iterator(); ++it, ++count) {
      const double x0 = std::stod((*it)[1]), y0 = std::stod((*it)[2]), x1 = std::stod((*it)[3]), y1 = std::stod((*it)[4]);
      if (x0 == x1) {
        xs.insert(x0);
        vertical += std::abs(y1 - y0);
      } else {
        ASSERT_EQ(y0, y1) << svg << ": a segment that is neither an outline nor a rim";
        ys.insert(y0);
      }
    }
    ASSERT_EQ(xs.size(), 2u) << svg;
    ASSERT_EQ(ys.size(), 2u) << svg;
    const double width = *xs.rbegin() - *xs.begin(), height = *ys.rbegin() - *ys.begin();
    EXPECT_NEAR(height / width, L / (2 * R), 0.02) << svg;
    EXPECT_NEAR(vertical, 2 * height, 1.01) << svg;  // both outlines cover the whole length
    // 2 outlines of 10 edges; 2 rims of 24 edges, front and back halves drawn once.
    EXPECT_EQ(count, 2 * (rings - 1) + 2 * (sides / 2)) << svg;
  }
}

TEST(Report, EmptySessionAndEmptyRubric) {
  ReportInput in;  // no scenario, no samples, no events, default metrics
  in.score.overall = in.score.efficiency = in.score.safety = std::numeric_limits<double>::quiet_NaN();
  const Json j = parse_json(report_json(in));
  EXPECT_EQ(j["scenario"].type, Json::Null);
  EXPECT_EQ(j["session"]["sample_count"].number(), 0.0);
  EXPECT_EQ(j["session"]["first_sample_time_s"].type, Json::Null);
  EXPECT_EQ(j["session"]["duration_s"].number(), 0.0);
  EXPECT_EQ(j["score"]["overall"].type, Json::Null);
  EXPECT_TRUE(j["score"]["items"].arr.empty());
  EXPECT_TRUE(j["time_series"]["time_s"].arr.empty());
  EXPECT_TRUE(j["events"].arr.empty());
  const std::string html = report_html(in);
  EXPECT_EQ(attr(element_by_id(html, "overall"), "data-value"), "null");
  EXPECT_NE(html.find("id=\"overall\" data-value=\"null\">\xE2\x80\x94<"), std::string::npos);  // an em dash
  EXPECT_NE(html.find("The scenario has no scoring rubric."), std::string::npos);
  EXPECT_NE(html.find("No samples recorded."), std::string::npos);
  EXPECT_NE(html.find("No geometry or tip positions to draw."), std::string::npos);
  EXPECT_NE(html.find("<p>No events.</p>"), std::string::npos);
  EXPECT_EQ(html.find("id=\"verdict\">FAIL<") != std::string::npos, true);
}

// ---------------------------------------------------------------------------
// Files

std::string temp_dir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("endo_report_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p.string();
}

TEST(Report, WritesBothFilesAtomicallyIntoANewFolder) {
  const Scenario sc = small_scenario();
  const ReportInput in = basic_input(&sc);
  const std::string root = temp_dir("write");
  const std::string dir = root + "/a/b";
  const std::vector<std::string> paths = write_report(in, dir);
  ASSERT_EQ(paths.size(), 2u);
  EXPECT_EQ(paths[0], dir + "/report.json");
  EXPECT_EQ(paths[1], dir + "/report.html");
  EXPECT_EQ(read_file(paths[0]), report_json(in));
  EXPECT_EQ(read_file(paths[1]), report_html(in));
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"report.html", "report.json"}));  // no temporary left
  // Rewriting replaces both.
  ReportInput again = in;
  again.session.id = 43;
  write_report(again, dir);
  EXPECT_NE(read_file(paths[0]).find("\"id\":43"), std::string::npos);
  fs::remove_all(root);
}

TEST(Report, UnwritableFolderIsAnInputErrorNamingIt) {
  const ReportInput in = basic_input(nullptr);
  const std::string root = temp_dir("unwritable");
  fs::create_directories(root);
  write_file_atomic(root + "/plain_file", "x");
  const std::string dir = root + "/plain_file/reports";  // a folder under a regular file
  try {
    write_report(in, dir);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), dir);
  }
  // The second file failing writes neither: report.html is a folder here.
  const std::string dir2 = root + "/half";
  fs::create_directories(dir2 + "/report.html");
  try {
    write_report(in, dir2);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), dir2 + "/report.html");
  }
  EXPECT_FALSE(fs::exists(dir2 + "/report.json"));
  std::size_t entries = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir2)) ++entries;
  EXPECT_EQ(entries, 1u);  // only the folder that was in the way
  // A previous report.json stays as it was when report.html is in the way.
  write_file_atomic(dir2 + "/report.json", "previous");
  EXPECT_THROW(write_report(in, dir2), InputError);
  EXPECT_EQ(read_file(dir2 + "/report.json"), "previous");
  try {
    write_report(in, "");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("empty"), std::string::npos);
  }
  fs::remove_all(root);
}

// A write of report.html that fails half-way (the file size limit, as a full
// disk would: write() returns EFBIG) leaves the previous report's pair as it
// was: its report.json is not replaced by the new one, nor removed, and no
// temporary is left. The message names report.html.
TEST(Report, FailedHtmlWriteKeepsThePreviousPair) {
  const Scenario sc = small_scenario();
  const ReportInput old_in = basic_input(&sc);
  ReportInput new_in = old_in;
  new_in.session.id = 99;
  const std::string dir = temp_dir("pair");
  write_report(old_in, dir);
  const std::string old_json = read_file(dir + "/report.json"), old_html = read_file(dir + "/report.html");
  const std::size_t json_size = report_json(new_in).size(), html_size = report_html(new_in).size();
  ASSERT_LT(json_size + 4096, html_size) << "the test needs an HTML text larger than the JSON one";

  struct rlimit saved {};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &saved), 0);
  void (*saved_handler)(int) = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit limit = saved;
  limit.rlim_cur = static_cast<rlim_t>(json_size + 2048);  // the JSON fits, the HTML does not
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &limit), 0);
  std::string where, what;
  try {
    write_report(new_in, dir);
  } catch (const InputError& e) {
    where = e.where();
    what = e.what();
  }
  setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, saved_handler);

  EXPECT_EQ(where, dir + "/report.html") << what;
  EXPECT_NE(what.find("write failed"), std::string::npos) << what;
  EXPECT_EQ(read_file(dir + "/report.json"), old_json);
  EXPECT_EQ(read_file(dir + "/report.html"), old_html);
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"report.html", "report.json"}));  // no temporary left
  // And once the limit is gone the new pair replaces the old one.
  write_report(new_in, dir);
  EXPECT_EQ(read_file(dir + "/report.json"), report_json(new_in));
  EXPECT_EQ(read_file(dir + "/report.html"), report_html(new_in));
  fs::remove_all(dir);
}

// ---------------------------------------------------------------------------
// Size of a long session

// The HTML rename fails and so does putting the old report.json back: the new
// JSON stays (nothing can undo it), and the old JSON — now its only copy — is
// kept as report.json.old.<pid> and named in the error, never unlinked.
int fail_html_and_json_restore(const char* from, const char* to) {
  const std::string f = from, t = to;
  const auto ends = [](const std::string& s, const std::string& tail) {
    return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
  };
  if (ends(t, "/report.html") || (f.find(".old.") != std::string::npos && ends(t, "/report.json"))) {
    errno = EACCES;
    return -1;
  }
  return std::rename(from, to);
}

TEST(Report, UnrestorableJsonIsKeptAndNamed) {
  const Scenario sc = small_scenario();
  const ReportInput old_in = basic_input(&sc);
  ReportInput new_in = old_in;
  new_in.session.id = 99;
  const std::string dir = temp_dir("unrestorable");
  write_report(old_in, dir);
  const std::string old_json = read_file(dir + "/report.json"), old_html = read_file(dir + "/report.html");
  endo::file_util_testing::set_write_files_rename(&fail_html_and_json_restore);
  std::string where, what;
  try {
    write_report(new_in, dir);
  } catch (const InputError& e) {
    where = e.where();
    what = e.what();
  }
  endo::file_util_testing::set_write_files_rename(nullptr);
  const std::string kept = dir + "/report.json.old." + std::to_string(getpid());
  EXPECT_EQ(where, dir + "/report.html") << what;
  EXPECT_NE(what.find("kept '" + kept + "'"), std::string::npos) << what;
  EXPECT_EQ(read_file(dir + "/report.json"), report_json(new_in));
  EXPECT_EQ(read_file(dir + "/report.html"), old_html);
  ASSERT_TRUE(fs::exists(kept));
  EXPECT_EQ(read_file(kept), old_json);
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"report.html", "report.json", fs::path(kept).filename().string()}));
  fs::remove_all(dir);
}

// A note (e.g. a truncated record's) is in the JSON session and, escaped, under the HTML header.
TEST(Report, NoteIsInBothDocuments) {
  const Scenario sc = small_scenario();
  ReportInput in = basic_input(&sc);
  EXPECT_NE(report_json(in).find("\"note\":\"\""), std::string::npos);
  EXPECT_EQ(report_html(in).find("id=\"note\""), std::string::npos);
  in.note = "the recorder failed <disk full>";
  EXPECT_NE(report_json(in).find("\"note\":\"the recorder failed <disk full>\""), std::string::npos);
  EXPECT_NE(report_html(in).find("<p class=\"meta\" id=\"note\">the recorder failed &lt;disk full&gt;</p>"),
            std::string::npos);
}

TEST(Report, TenMinuteSessionPageStaysSmall) {
  const Scenario sc = small_scenario();
  ReportInput in = basic_input(&sc);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 1.0);
  double x = 0, y = 0, z = 0;
  in.samples = make_samples(600000, [&](std::size_t i, Sample& s) {
    const double t = static_cast<double>(i) * 1e-3;
    // A random walk of the tip (≈ 1.4 m of path), noisy forces, grade flicker.
    x += 2e-6 * noise(rng);
    y += 2e-6 * noise(rng);
    z += 2e-6 * noise(rng) + 1e-7;
    s.tip_position = {x, y, z};
    s.insertion = 0.3 * t / 600.0;
    s.contact_force = std::abs(0.5 * noise(rng));
    s.feedback_force = 0.8 * s.contact_force;
    s.grade = static_cast<Grade>((i / 37) % 3);
  });
  for (int k = 0; k < 3000; ++k)
    in.events.push_back({k * 0.2, k % 2 ? EventKind::ContactEnd : EventKind::ContactOnset, 2, 0.0});
  const std::string html = report_html(in);
  EXPECT_LT(html.size(), 2u * 1024u * 1024u);
  EXPECT_NE(html.find("class=\"grade-band\" data-binned=\"1\""), std::string::npos);
  EXPECT_NE(html.find("The first 500 of 3003 events are listed"), std::string::npos);
  const std::string json = report_json(in);
  const Json j = parse_json(json);
  EXPECT_EQ(j["time_series"]["time_s"].arr.size(), 12000u);  // 600 s at 20 Hz
  EXPECT_EQ(j["events"].arr.size(), 3003u);
  RecordProperty("html_bytes", static_cast<int>(html.size()));
  RecordProperty("json_bytes", static_cast<int>(json.size()));
  std::printf("10-minute session: HTML %zu bytes, JSON %zu bytes\n", html.size(), json.size());
}

// ---------------------------------------------------------------------------
// A plausible session on the library's renal scenario: the tip follows the
// phantom's analytic centerline from the femoral entry up the aorta, overshoots
// the left renal ostium, probes against the wall, is pulled back and rotated,
// enters the renal artery and reaches the hilum. Offsets from the centerline,
// grades (seed 0 eq. 4 with the scenario's weights), contact forces,
// fluoroscopy and contrast follow from that motion; metrics, events and score
// come from the real compute_metrics / detect_events / score_session. With
// ENDO_REPORT_EXAMPLE_DIR set the report is written there (docs/examples).

struct PathPoint {
  Eigen::Vector3d p;
  double r, c, s;
};

std::vector<PathPoint> along(const std::vector<anatomy::CenterlinePoint>& pts, std::size_t from, std::size_t to,
                             std::vector<PathPoint> out = {}) {
  for (std::size_t i = from; i < to; ++i) {
    const double s = out.empty() ? 0.0 : out.back().s + (pts[i].position - out.back().p).norm();
    if (!out.empty() && s == out.back().s) continue;
    out.push_back({pts[i].position, pts[i].radius, pts[i].curvature, s});
  }
  return out;
}

PathPoint at(const std::vector<PathPoint>& path, double s) {
  s = std::clamp(s, 0.0, path.back().s);
  const auto it = std::lower_bound(path.begin(), path.end(), s, [](const PathPoint& a, double v) { return a.s < v; });
  if (it == path.begin()) return path.front();
  const PathPoint& b = *it;
  const PathPoint& a = *(it - 1);
  const double u = (s - a.s) / (b.s - a.s);
  return {a.p + u * (b.p - a.p), a.r + u * (b.r - a.r), a.c + u * (b.c - a.c), s};
}

// Minimum-jerk interpolation (Flash & Hogan 1985): 10τ³ − 15τ⁴ + 6τ⁵.
double min_jerk(double a, double b, double tau) {
  tau = std::clamp(tau, 0.0, 1.0);
  return a + (b - a) * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
}

TEST(Report, PlausibleRenalSessionReport) {
  const std::string file = std::string(ENDO_SOURCE_DIR) + "/scenarios/renal_artery_cannulation.yaml";
  ValidateOptions vo;
  vo.check_phantom_geometry = false;
  const Scenario sc = load_scenario(file, vo);
  ASSERT_EQ(sc.targets.size(), 1u);
  anatomy::PhantomParams pp = sc.anatomy.phantom;
  pp.spacing = Eigen::Vector3d::Constant(4e-3);
  pp.supersampling = 1;
  pp.noise_sigma_hu = 0.0;
  pp.threads = 1;
  pp = anatomy::cropped_phantom_params(pp, 4e-3);
  const anatomy::Phantom ph = anatomy::make_phantom(pp);
  const anatomy::CenterlineGraph& g = ph.truth_centerline;
  int target_branch = -1;
  for (std::size_t b = 0; b < g.branches.size(); ++b)
    if (g.branches[b].name == sc.targets[0].branch) target_branch = static_cast<int>(b);
  ASSERT_GE(target_branch, 0);
  const int aorta = g.branches[static_cast<std::size_t>(target_branch)].parent;
  ASSERT_GE(aorta, 0);
  // Entry → ostium (up the parent chain), then the renal branch; and the aorta beyond the ostium.
  std::vector<int> chain;
  for (int b = aorta; b >= 0; b = g.branches[static_cast<std::size_t>(b)].parent) chain.insert(chain.begin(), b);
  std::vector<PathPoint> main_path;
  for (std::size_t k = 0; k < chain.size(); ++k) {
    const auto& br = g.branches[static_cast<std::size_t>(chain[k])];
    const std::size_t end = k + 1 < chain.size()
                                ? static_cast<std::size_t>(g.branches[static_cast<std::size_t>(chain[k + 1])].parent_point) + 1
                                : static_cast<std::size_t>(g.branches[static_cast<std::size_t>(target_branch)].parent_point) + 1;
    main_path = along(br.points, 0, end, std::move(main_path));
  }
  const double s_ostium = main_path.back().s;
  const auto& renal = g.branches[static_cast<std::size_t>(target_branch)].points;
  main_path = along(renal, 0, renal.size(), std::move(main_path));
  const double s_end = main_path.back().s;
  const auto& ab = g.branches[static_cast<std::size_t>(aorta)].points;
  const std::vector<PathPoint> overshoot =
      along(ab, static_cast<std::size_t>(g.branches[static_cast<std::size_t>(target_branch)].parent_point), ab.size());

  // Phases: {t0, t1, curve (0 main, 1 aorta beyond the ostium), s0, s1}.
  struct Phase {
    double t0, t1;
    int curve;
    double s0, s1;
  };
  const double s_renal_in = s_ostium + 0.012;
  const std::vector<Phase> phases = {
      {0.0, 4.0, 0, 0.0, 0.0},                      // prepare
      {4.0, 14.0, 0, 0.0, 0.45 * s_ostium},         // advance
      {14.0, 18.0, 0, 0.45 * s_ostium, 0.45 * s_ostium},  // look (contrast)
      {18.0, 28.0, 0, 0.45 * s_ostium, s_ostium},   // to the ostium level
      {28.0, 33.0, 1, 0.0, 0.03},                   // overshoot up the aorta, against the wall
      {33.0, 37.0, 1, 0.03, 0.0},                   // pull back
      {37.0, 41.0, 0, s_ostium, s_ostium},          // rotate the tip towards the ostium
      {41.0, 46.0, 0, s_ostium, s_renal_in},        // engage the ostium (the bend)
      {46.0, 56.0, 0, s_renal_in, s_end - 0.002},   // to the hilum
      {56.0, 60.0, 0, s_end - 0.002, s_end - 0.002},  // hold
  };
  const Eigen::Vector3d target = sc.targets[0].point;
  const double dt = 1e-3;
  const std::size_t n = 60000;
  std::mt19937_64 rng(sc.seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Sample> samples(n);
  Eigen::Vector3d prev = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const double t = static_cast<double>(i) * dt;
    const Phase* ph_ = &phases.back();
    for (const Phase& p : phases)
      if (t >= p.t0 && t < p.t1) ph_ = &p;
    const double tau = (t - ph_->t0) / (ph_->t1 - ph_->t0);
    const double s = min_jerk(ph_->s0, ph_->s1, tau);
    const PathPoint c = ph_->curve == 0 ? at(main_path, s) : at(overshoot, s);
    const PathPoint ahead = ph_->curve == 0 ? at(main_path, s + 1e-3) : at(overshoot, s + 1e-3);
    const PathPoint behind = ph_->curve == 0 ? at(main_path, s - 1e-3) : at(overshoot, s - 1e-3);
    Eigen::Vector3d tangent = ahead.p - behind.p;
    tangent.normalize();
    Eigen::Vector3d normal = tangent.cross(Eigen::Vector3d::UnitY());
    if (normal.norm() < 1e-6) normal = tangent.cross(Eigen::Vector3d::UnitX());
    normal.normalize();
    const Eigen::Vector3d binormal = tangent.cross(normal);
    // Radial offset as a fraction of r: wandering, pressed to the wall while
    // overshooting and while engaging the bend.
    double f = 0.22 + 0.12 * std::sin(0.9 * t) + 0.05 * std::sin(3.1 * t);
    if (ph_ == &phases[4]) f = min_jerk(f, 0.93, 4.0 * tau);
    if (ph_ == &phases[5]) f = min_jerk(0.93, f, 3.0 * tau);
    if (ph_ == &phases[7]) f = 0.5 + 0.38 * std::sin(M_PI * tau);
    const double phi = 0.4 * t + (t >= 37.0 ? 1.2 : 0.0);
    const Eigen::Vector3d tip = c.p + f * c.r * (std::cos(phi) * normal + std::sin(phi) * binormal);
    Sample& smp = samples[i];
    smp.time = t;
    const double wire_s = ph_->curve == 0 ? s : s_ostium + s;
    smp.insertion = wire_s + 0.004 * f;  // the wire bows against the wall
    smp.rotation = t < 37.0 ? 0.0 : min_jerk(0.0, 1.2, (t - 37.0) / 4.0);
    smp.tip_position = {tip.x(), tip.y(), tip.z()};
    smp.tip_speed = i == 0 ? 0.0 : (tip - prev).norm() / dt;
    prev = tip;
    const double contact = std::max(0.0, (f - 0.7) / 0.3);
    smp.contact_force = contact > 0.0 ? std::max(0.0, 1.25 * contact + 0.03 * noise(rng)) : 0.0;
    smp.contact_count = contact > 0.0 ? 1 + static_cast<std::int32_t>(6 * contact) : 0;
    smp.feedback_force = 0.75 * smp.contact_force + (smp.tip_speed > 1e-3 ? 0.04 : 0.0);
    smp.grade = anatomy::grade(sc.bake.grading, f * c.r, c.r, c.c);
    const bool moving = smp.tip_speed > 1e-3;
    smp.fluoroscopy_on = moving || (t >= 14.0 && t < 16.0) || (t >= 37.0 && t < 41.0);
    smp.contrast_flow = ((t >= 14.5 && t < 16.0) || (t >= 38.0 && t < 39.5)) ? 2e-6 : 0.0;
    smp.target_distance = (tip - target).norm();
  }
  const MetricParams mp = metric_params(sc);
  ReportInput in;
  in.scenario = &sc;
  in.session.id = 17;
  in.session.trainee_id = 3;
  in.session.scenario_id = sc.id;
  in.session.scenario_digest = sc.digest;
  in.session.seed = sc.seed;
  in.session.input_source = "script";
  in.session.started_utc = "2026-12-12T14:00:00Z";
  in.session.ended_utc = "2026-12-12T14:01:00Z";
  in.session.status = SessionStatus::Complete;
  in.session.samples = static_cast<std::int64_t>(n);
  in.samples = samples;
  in.metrics = compute_metrics(samples, mp);
  in.events = detect_events(samples, mp);
  in.score = score_session(in.metrics, sc.rubric);
  in.centerline = &g;
  // The lumen: marching cubes of the phantom's truth mask on a 1.5 mm grid,
  // Taubin-smoothed (the bake's first stages, coarse).
  anatomy::PhantomParams lp = sc.anatomy.phantom;
  lp.spacing = Eigen::Vector3d::Constant(1.5e-3);
  lp.supersampling = 1;
  lp.noise_sigma_hu = 0.0;
  lp.threads = 1;
  lp = anatomy::cropped_phantom_params(lp, 4e-3);
  anatomy::TriangleMesh lumen = anatomy::marching_cubes(anatomy::make_phantom(lp).truth_mask);
  anatomy::taubin_smooth(lumen, 10);
  in.lumen = &lumen;

  // The designed motion gives known outcomes.
  EXPECT_EQ(in.metrics.target_reached, 1.0);
  EXPECT_GT(in.metrics.time_to_target, 46.0);
  EXPECT_LT(in.metrics.time_to_target, 56.0);
  EXPECT_NEAR(in.metrics.contrast_volume, 6e-6, 1e-9);  // 2 × 1.5 s × 2 ml/s
  EXPECT_GT(in.metrics.max_contact_force, 0.8);
  EXPECT_GT(in.metrics.dangerous_time, 0.5);

  const std::string html = report_html(in);
  const std::string json = report_json(in);
  const Json j = parse_json(json);
  EXPECT_TRUE(same_bits(j["score"]["overall"].number(), in.score.overall));
  EXPECT_EQ(j["score"]["items"].arr.size(), sc.rubric.items.size());
  EXPECT_EQ(j["scenario"]["title"].str, sc.title);
  EXPECT_NE(html.find(html_escape(sc.title)), std::string::npos);
  EXPECT_LT(html.size(), 300u * 1024u);
  std::printf("example: HTML %zu bytes, JSON %zu bytes, overall %.1f, %s\n", html.size(), json.size(),
              in.score.overall, in.score.passed ? "pass" : "fail");
  if (const char* out = std::getenv("ENDO_REPORT_EXAMPLE_DIR")) write_report(in, out);
}

}  // namespace
}  // namespace endo::trainer
