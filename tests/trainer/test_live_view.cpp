// The live view's HTTP server (trainer/live_view.h) against a frame source
// the test feeds (no VisualThread, no GL), fetched with a plain socket client:
// the page, single JPEG frames that decode to the published pixels, the MJPEG
// stream's parts as frames are published, 404/405, /status.json, a prompt
// stop with clients connected, and the --serve option checks (the functions
// and the command line).
#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include "engine/error.h"
#include "engine/render/jpeg.h"
#include "trainer/live_view.h"

namespace {

using namespace endo;
using namespace endo::trainer;

// A source the test publishes into (thread-safe like the VisualThread's).
class FedSource final : public LiveFrameSource {
 public:
  void publish(VisualView view, render::Frame frame) {
    std::lock_guard<std::mutex> lock(mutex_);
    LiveFrame& f = frames_[static_cast<int>(view)];
    f.frame = std::make_shared<const render::Frame>(std::move(frame));
    ++f.sequence;
  }
  void set_numbers(const LiveNumbers& n) {
    std::lock_guard<std::mutex> lock(mutex_);
    numbers_ = n;
  }
  LiveFrame latest(VisualView view) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return frames_[static_cast<int>(view)];
  }
  LiveNumbers numbers() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return numbers_;
  }

 private:
  mutable std::mutex mutex_;
  LiveFrame frames_[2];
  LiveNumbers numbers_;
};

// A frame constant over each 16 × 16 block (the 4:2:0 JPEG's MCU), block
// colours from a fixed LCG seeded with `seed`: each 8 × 8 block of every
// component is constant, so only DC coefficients are non-zero.
render::Frame block_frame(int width, int height, std::uint32_t seed) {
  render::Frame f;
  f.width = width;
  f.height = height;
  f.rgba.assign(static_cast<std::size_t>(width) * height * 4, 255);
  std::uint32_t x = seed;
  auto next = [&x] {
    x = x * 1664525u + 1013904223u;
    return static_cast<std::uint8_t>(x >> 24);
  };
  for (int by = 0; by < height / 16; ++by)
    for (int bx = 0; bx < width / 16; ++bx) {
      const std::uint8_t r = next(), g = next(), b = next();
      for (int y = by * 16; y < by * 16 + 16; ++y)
        for (int xx = bx * 16; xx < bx * 16 + 16; ++xx) {
          std::uint8_t* p = &f.rgba[(static_cast<std::size_t>(y) * width + xx) * 4];
          p[0] = r;
          p[1] = g;
          p[2] = b;
        }
    }
  return f;
}

// The largest error per RGB sample of a JPEG at quality 80 of a block_frame,
// decoded without fancy upsampling. libjpeg's jpeg_quality_scaling(80) = 40 %:
// DC quantiser (16·40 + 50)/100 = 6 for luminance, (17·40 + 50)/100 = 7 for
// chrominance (ITU-T T.81 Annex K tables K.1, K.2). With only the DC term
// (F(0,0) = 8·mean, T.81 A.3.3) a DC error ≤ q/2 is a sample error ≤ q/16:
// Y 0.375, Cb/Cr 0.44. Add ≤ 1 per component for the fixed-point colour
// conversion and DCT roundings, the inverse conversion's largest gain (B = Y +
// 1.772 Cb, JFIF) and the final rounding: 1.375 + 1.772·1.44 + 0.5 = 4.4 → 5.
// The 2 × 2 chroma average of a constant block is exact; clamping only shrinks
// errors. Wrong channel order, row order or size would exceed it by far.
constexpr int kMaxJpegError = 5;

struct Errors {
  int max = 0;
  double mean = 0.0;
};
Errors rgb_errors(const render::Frame& a, const render::Frame& b) {
  Errors e;
  long sum = 0, n = 0;
  for (std::size_t i = 0; i < a.rgba.size(); i += 4)
    for (int c = 0; c < 3; ++c) {
      const int d = std::abs(static_cast<int>(a.rgba[i + c]) - static_cast<int>(b.rgba[i + c]));
      e.max = std::max(e.max, d);
      sum += d;
      ++n;
    }
  e.mean = n ? static_cast<double>(sum) / static_cast<double>(n) : 0.0;
  return e;
}

// ---------------------------------------------------------------------------
// A plain HTTP client over a socket.

int connect_to(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  timeval tv{20, 0};  // a hang guard: a broken server fails the test instead of blocking it
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

bool send_all(int fd, const std::string& s) {
  std::size_t done = 0;
  while (done < s.size()) {
    const ssize_t n = ::send(fd, s.data() + done, s.size() - done, MSG_NOSIGNAL);
    if (n <= 0) return false;
    done += static_cast<std::size_t>(n);
  }
  return true;
}

struct Reader {
  int fd;
  std::string buf;
  bool eof = false;
  bool fill() {  // false: end of stream (or error / timeout)
    char tmp[16384];
    const ssize_t n = recv(fd, tmp, sizeof tmp, 0);
    if (n <= 0) {
      eof = true;
      return false;
    }
    buf.append(tmp, static_cast<std::size_t>(n));
    return true;
  }
  // Up to and including `delim`; "" at end of stream.
  std::string until(const std::string& delim) {
    std::size_t at;
    while ((at = buf.find(delim)) == std::string::npos)
      if (!fill()) return "";
    std::string out = buf.substr(0, at + delim.size());
    buf.erase(0, at + delim.size());
    return out;
  }
  std::string bytes(std::size_t n) {
    while (buf.size() < n)
      if (!fill()) return "";
    std::string out = buf.substr(0, n);
    buf.erase(0, n);
    return out;
  }
  std::string rest() {
    while (fill()) {
    }
    std::string out;
    out.swap(buf);
    return out;
  }
};

struct Head {
  int status = 0;
  std::map<std::string, std::string> headers;  // names lower-case
};
Head parse_head(const std::string& text) {
  Head h;
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);
  std::istringstream first(line);
  std::string version;
  first >> version >> h.status;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string name = line.substr(0, colon);
    std::transform(name.begin(), name.end(), name.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    std::string value = line.substr(colon + 1);
    value.erase(0, value.find_first_not_of(' '));
    h.headers[name] = value;
  }
  return h;
}

struct Response {
  Head head;
  std::string body;
};
// One request (HTTP/1.1, Connection: close), read to the end.
Response fetch(int port, const std::string& method, const std::string& path, const std::string& body = "") {
  Response r;
  const int fd = connect_to(port);
  if (fd < 0) return r;
  std::string req = method + " " + path + " HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n";
  if (!body.empty()) req += "Content-Type: text/plain\r\nContent-Length: " + std::to_string(body.size()) + "\r\n";
  req += "\r\n" + body;
  if (send_all(fd, req)) {
    Reader rd{fd, {}};
    r.head = parse_head(rd.until("\r\n\r\n"));
    r.body = rd.rest();
  }
  close(fd);
  return r;
}

std::vector<std::uint8_t> as_bytes(const std::string& s) { return {s.begin(), s.end()}; }

struct Server {
  FedSource source;
  LiveViewServer server;
  Server() : server(source, LiveViewParams{}) { server.start(); }
};

// ---------------------------------------------------------------------------

TEST(LiveView, PageIsSelfContainedHtmlWithTheStreams) {
  Server s;
  ASSERT_GT(s.server.port(), 0);
  EXPECT_EQ(s.server.url(), "http://127.0.0.1:" + std::to_string(s.server.port()) + "/");
  Response r = fetch(s.server.port(), "GET", "/");
  EXPECT_EQ(r.head.status, 200);
  EXPECT_EQ(r.head.headers["content-type"].rfind("text/html", 0), 0u) << r.head.headers["content-type"];
  EXPECT_NE(r.body.find("<img src=\"/fluoro.mjpg\""), std::string::npos);
  EXPECT_NE(r.body.find("<img src=\"/view3d.mjpg\""), std::string::npos);
  EXPECT_NE(r.body.find("/status.json"), std::string::npos);
  EXPECT_EQ(r.body.find("://"), std::string::npos) << "an external resource in the page";
  EXPECT_EQ(r.body, LiveViewServer::page_html());
}

TEST(LiveView, JpegIsTheLatestFrameEncodedOncePerFrame) {
  Server s;
  // Before the view's first frame: 503 (the 3D view stays empty here).
  EXPECT_EQ(fetch(s.server.port(), "GET", "/fluoro.jpg").head.status, 503);
  const render::Frame frame = block_frame(640, 480, 7);
  s.source.publish(VisualView::Fluoro, frame);
  Response a = fetch(s.server.port(), "GET", "/fluoro.jpg");
  ASSERT_EQ(a.head.status, 200);
  EXPECT_EQ(a.head.headers["content-type"], "image/jpeg");
  const render::Frame decoded = render::decode_jpeg(as_bytes(a.body), "fluoro.jpg", false);
  ASSERT_EQ(decoded.width, 640);
  ASSERT_EQ(decoded.height, 480);
  const Errors e = rgb_errors(frame, decoded);
  EXPECT_LE(e.max, kMaxJpegError) << "mean " << e.mean;
  EXPECT_LE(e.mean, kMaxJpegError);
  // A second client gets the same bytes without a second encoding.
  const Response b = fetch(s.server.port(), "GET", "/fluoro.jpg");
  EXPECT_EQ(b.body, a.body);
  EXPECT_EQ(s.server.stats().jpeg_encoded[0], 1u);
  EXPECT_EQ(s.server.stats().jpeg_encoded[1], 0u);
  EXPECT_EQ(s.server.stats().jpeg_bytes[0], a.body.size());
  EXPECT_NE(live_view_stats_text(s.server.stats()).find("fluoro: 1 JPEG frames"), std::string::npos)
      << live_view_stats_text(s.server.stats());
  EXPECT_EQ(fetch(s.server.port(), "GET", "/view3d.jpg").head.status, 503);
  // A new frame is encoded anew.
  const render::Frame next = block_frame(640, 480, 8);
  s.source.publish(VisualView::Fluoro, next);
  const Response c = fetch(s.server.port(), "GET", "/fluoro.jpg");
  EXPECT_LE(rgb_errors(next, render::decode_jpeg(as_bytes(c.body), "fluoro.jpg", false)).max, kMaxJpegError);
  EXPECT_EQ(s.server.stats().jpeg_encoded[0], 2u);
}

TEST(LiveView, MjpegStreamSendsEachNewFrameOnce) {
  Server s;
  const render::Frame first = block_frame(64, 48, 1), second = block_frame(64, 48, 2);
  s.source.publish(VisualView::View3d, first);
  const int fd = connect_to(s.server.port());
  ASSERT_GE(fd, 0);
  ASSERT_TRUE(send_all(fd, "GET /view3d.mjpg HTTP/1.1\r\nHost: localhost\r\n\r\n"));
  Reader rd{fd, {}};
  const Head h = parse_head(rd.until("\r\n\r\n"));
  EXPECT_EQ(h.status, 200);
  EXPECT_EQ(h.headers.at("content-type"), "multipart/x-mixed-replace; boundary=endoframe");
  EXPECT_EQ(h.headers.count("transfer-encoding"), 0u) << "a browser's <img> wants the parts unchunked";
  struct Part {
    Head head;
    render::Frame frame;
  };
  auto read_part = [&rd]() {
    Part p;
    const std::string start = rd.until("\r\n\r\n");
    EXPECT_EQ(start.rfind("--endoframe\r\n", 0), 0u) << start;
    p.head = parse_head("HTTP/1.1 200 part\r\n" + start.substr(start.find("\r\n") + 2));
    const std::size_t length = std::stoul(p.head.headers.at("content-length"));
    p.frame = render::decode_jpeg(as_bytes(rd.bytes(length)), "part", false);
    EXPECT_EQ(rd.bytes(2), "\r\n");
    return p;
  };
  const Part p1 = read_part();
  EXPECT_EQ(p1.head.headers.at("content-type"), "image/jpeg");
  EXPECT_EQ(p1.head.headers.at("x-frame-sequence"), "1");
  ASSERT_EQ(p1.frame.width, 64);
  EXPECT_LE(rgb_errors(first, p1.frame).max, kMaxJpegError);
  s.source.publish(VisualView::View3d, second);
  const Part p2 = read_part();
  EXPECT_EQ(p2.head.headers.at("x-frame-sequence"), "2");
  EXPECT_LE(rgb_errors(second, p2.frame).max, kMaxJpegError);
  EXPECT_GT(rgb_errors(first, p2.frame).max, kMaxJpegError) << "the second part is still the first frame";
  // Two frames, two parts, two encodings: nothing re-sent, nothing encoded twice.
  const LiveViewStats st = s.server.stats();
  EXPECT_EQ(st.parts_sent[1], 2u);
  EXPECT_EQ(st.jpeg_encoded[1], 2u);
  EXPECT_EQ(st.jpeg_encoded[0], 0u) << "the fluoroscopy has no client";
  close(fd);
}

TEST(LiveView, StatusJsonHasTheSnapshotNumbers) {
  Server s;
  Response r = fetch(s.server.port(), "GET", "/status.json");
  EXPECT_EQ(r.head.status, 200);
  EXPECT_EQ(r.head.headers["content-type"], "application/json");
  EXPECT_EQ(r.body, "{\"valid\": false, \"frames\": {\"fluoro\": 0, \"view3d\": 0}}\n");
  LiveNumbers n;
  n.valid = true;
  n.time_s = 12.345;
  n.feedback_force_n = 0.5;
  n.tip_grade = anatomy::Grade::Dangerous;
  n.fluoro_time_s = 3.25;
  n.contrast_on = true;
  s.source.set_numbers(n);
  s.source.publish(VisualView::Fluoro, block_frame(16, 16, 3));
  r = fetch(s.server.port(), "GET", "/status.json");
  EXPECT_EQ(r.body,
            "{\"valid\": true, \"time_s\": 12.345, \"feedback_force_n\": 0.5000, \"tip_grade\": \"dangerous\", "
            "\"fluoro_time_s\": 3.25, \"contrast\": true, \"frames\": {\"fluoro\": 1, \"view3d\": 0}}\n");
}

TEST(LiveView, UnknownPathIs404AndOtherMethods405) {
  Server s;
  s.source.publish(VisualView::Fluoro, block_frame(16, 16, 3));
  EXPECT_EQ(fetch(s.server.port(), "GET", "/nothing").head.status, 404);
  EXPECT_EQ(fetch(s.server.port(), "GET", "/fluoro.png").head.status, 404);
  EXPECT_EQ(fetch(s.server.port(), "GET", "/fluoro.jpg/x").head.status, 404);
  Response post = fetch(s.server.port(), "POST", "/", "x=1");
  EXPECT_EQ(post.head.status, 405);
  EXPECT_EQ(post.head.headers["allow"], "GET");
  EXPECT_EQ(fetch(s.server.port(), "PUT", "/fluoro.jpg", "data").head.status, 405);
  EXPECT_EQ(fetch(s.server.port(), "DELETE", "/fluoro.mjpg").head.status, 405);
  EXPECT_EQ(s.server.stats().jpeg_encoded[0], 0u);
}

TEST(LiveView, StopsWithClientsConnected) {
  auto s = std::make_unique<Server>();
  s->source.publish(VisualView::Fluoro, block_frame(32, 32, 4));
  // One client mid-stream (its first part read), one waiting for a first frame
  // that never comes, one connected without a request.
  const int streaming = connect_to(s->server.port()), waiting = connect_to(s->server.port()),
            idle = connect_to(s->server.port());
  ASSERT_GE(streaming, 0);
  ASSERT_GE(waiting, 0);
  ASSERT_GE(idle, 0);
  ASSERT_TRUE(send_all(streaming, "GET /fluoro.mjpg HTTP/1.1\r\nHost: x\r\n\r\n"));
  ASSERT_TRUE(send_all(waiting, "GET /view3d.mjpg HTTP/1.1\r\nHost: x\r\n\r\n"));
  Reader rs{streaming, {}};
  ASSERT_NE(rs.until("\r\n\r\n"), "");                // the response head
  ASSERT_NE(rs.until("--endoframe\r\n"), "");         // and the first part's start
  Reader rw{waiting, {}};
  ASSERT_NE(rw.until("\r\n\r\n"), "");                // the waiting stream's head
  // stop() returns (a hang fails here after the guard, not at ctest's timeout)
  // and every client then sees the end of its stream.
  auto stopped = std::async(std::launch::async, [&s] { s->server.stop(); });
  ASSERT_EQ(stopped.wait_for(std::chrono::seconds(30)), std::future_status::ready);
  EXPECT_FALSE(s->server.running());
  rs.rest();
  rw.rest();
  EXPECT_TRUE(rs.eof);
  EXPECT_TRUE(rw.eof);
  EXPECT_EQ(rw.buf.find("--endoframe"), std::string::npos);
  Reader ri{idle, {}};
  EXPECT_EQ(ri.rest(), "");
  // The port is free again: a new server can bind it.
  const int port = s->server.port();
  s.reset();
  FedSource source;
  LiveViewParams p;
  p.port = port;
  LiveViewServer again(source, p);
  EXPECT_NO_THROW(again.start());
  EXPECT_EQ(again.port(), port);
  close(streaming);
  close(waiting);
  close(idle);
}

TEST(LiveView, PortInUseIsAnErrorNamingTheOption) {
  Server s;
  FedSource source;
  LiveViewParams p;
  p.port = s.server.port();
  LiveViewServer second(source, p);
  try {
    second.start();
    FAIL() << "a second server started on port " << p.port;
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "--serve 127.0.0.1:" + std::to_string(p.port));
    EXPECT_NE(std::string(e.what()).find("in use"), std::string::npos) << e.what();
  }
}

TEST(LiveView, ServeValuesAreChecked) {
  EXPECT_EQ(parse_live_view_port("--serve", "8080"), 8080);
  EXPECT_EQ(parse_live_view_port("--serve", "0"), 0);
  EXPECT_EQ(parse_live_view_port("--serve", "65535"), 65535);
  for (const char* bad : {"65536", "-1", "80a", "", "http", "8080.5", "123456"}) {
    try {
      parse_live_view_port("--serve", bad);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), "--serve");
      EXPECT_NE(std::string(e.what()).find(std::string("'") + bad + "'"), std::string::npos) << e.what();
    }
  }
  EXPECT_NO_THROW(check_live_view_address("--serve-bind", "0.0.0.0"));
  EXPECT_NO_THROW(check_live_view_address("--serve-bind", "::1"));
  for (const char* bad : {"localhost", "1.2.3", "256.1.1.1", ""}) {
    try {
      check_live_view_address("--serve-bind", bad);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const InputError& e) {
      EXPECT_EQ(e.where(), "--serve-bind");
    }
  }
  FedSource source;
  LiveViewParams p;
  p.jpeg_quality = 0;
  EXPECT_THROW(LiveViewServer(source, p), InputError);
}

// `endotrainer run` rejects bad --serve values before it loads anything (exit 2,
// the option named on stderr). Tests run in <build>/tests; the command is <build>/bin.
struct Cli {
  int code = -1;
  std::string err;
};
Cli run_endotrainer(const std::vector<std::string>& args) {
  namespace fs = std::filesystem;
  const fs::path binary = fs::absolute("../bin/endotrainer");
  const fs::path err = fs::absolute("live_view_cli.err");
  const pid_t pid = fork();
  if (pid == 0) {
    if (!freopen("/dev/null", "w", stdout) || !freopen(err.c_str(), "w", stderr)) _exit(127);
    std::vector<std::string> copy = args;
    std::vector<char*> argv{const_cast<char*>(binary.c_str())};
    for (std::string& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  Cli c;
  c.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream in(err);
  std::stringstream s;
  s << in.rdbuf();
  c.err = s.str();
  return c;
}

TEST(LiveView, RunRejectsBadServeOptions) {
  ASSERT_TRUE(std::filesystem::exists("../bin/endotrainer")) << "build the endotrainer target";
  const std::string scenario = std::string(ENDO_SOURCE_DIR) + "/scenarios/renal_artery_cannulation.yaml";
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {{"--render", "--serve", "70000"}, "--serve"},
      {{"--render", "--serve", "web"}, "--serve"},
      {{"--render", "--serve"}, "--serve: missing value"},
      {{"--serve", "8080"}, "--serve needs --render"},
      {{"--render", "--serve", "8080", "--serve-bind", "localhost"}, "--serve-bind"},
      {{"--render", "--serve-bind", "0.0.0.0"}, "--serve-bind needs --serve"},
  };
  for (const Case& c : cases) {
    std::vector<std::string> args = {"run", scenario, "--autopilot", "--no-cache"};
    args.insert(args.end(), c.args.begin(), c.args.end());
    const Cli r = run_endotrainer(args);
    EXPECT_EQ(r.code, 2) << c.args.back() << ": " << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << r.err;
  }
}

}  // namespace
