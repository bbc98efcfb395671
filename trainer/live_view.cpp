// The live view's HTTP server (libmicrohttpd, thread per connection) and its
// JPEG frame cache. See live_view.h.
#include "trainer/live_view.h"

#include <arpa/inet.h>
#include <microhttpd.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>

#include "engine/error.h"
#include "engine/render/jpeg.h"

namespace endo::trainer {

namespace {

constexpr const char* kBoundary = "endoframe";

int view_index(VisualView view) { return static_cast<int>(view); }

// A JSON number, or null for a value JSON cannot hold.
std::string json_number(double v, const char* format) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

std::int64_t thread_cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

bool parse_address(const std::string& text, sockaddr_storage& out, socklen_t& length) {
  out = {};
  auto* v4 = reinterpret_cast<sockaddr_in*>(&out);
  if (inet_pton(AF_INET, text.c_str(), &v4->sin_addr) == 1) {
    v4->sin_family = AF_INET;
    length = sizeof(sockaddr_in);
    return true;
  }
  auto* v6 = reinterpret_cast<sockaddr_in6*>(&out);
  if (inet_pton(AF_INET6, text.c_str(), &v6->sin6_addr) == 1) {
    v6->sin6_family = AF_INET6;
    length = sizeof(sockaddr_in6);
    return true;
  }
  return false;
}

const char kPage[] = R"html(<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>endotrainer live view</title>
<style>
body { margin: 0; background: #111; color: #ddd; font: 15px/1.4 sans-serif; }
header { padding: 6px 12px; display: flex; flex-wrap: wrap; gap: 18px; align-items: baseline; }
header h1 { font-size: 16px; margin: 0; color: #fff; }
.num b { color: #fff; font-variant-numeric: tabular-nums; }
.grade-safe { color: #5d5; } .grade-warning { color: #fc3; } .grade-dangerous, .grade-outside { color: #f55; }
main { display: flex; flex-wrap: wrap; gap: 8px; padding: 0 8px 8px; }
figure { margin: 0; flex: 1 1 480px; }
figure img { width: 100%; height: auto; background: #000; display: block; }
figcaption { padding: 2px 0; color: #999; }
</style>
</head>
<body>
<header>
<h1>endotrainer live view</h1>
<span class="num">time <b id="time">&ndash;</b> s</span>
<span class="num">force <b id="force">&ndash;</b> N</span>
<span class="num">tip <b id="grade">&ndash;</b></span>
<span class="num">fluoroscopy <b id="fluoro">&ndash;</b> s</span>
<span class="num">contrast <b id="contrast">&ndash;</b></span>
<span class="num" id="state"></span>
</header>
<main>
<figure><img src="/fluoro.mjpg" alt="synthetic fluoroscopy (live)"><figcaption>fluoroscopy &middot; <a href="/fluoro.jpg">still</a></figcaption></figure>
<figure><img src="/view3d.mjpg" alt="3D view (live)"><figcaption>3D view &middot; <a href="/view3d.jpg">still</a></figcaption></figure>
</main>
<script>
"use strict";
const el = (id) => document.getElementById(id);
const fixed = (v, d) => (typeof v === "number" ? v.toFixed(d) : "\u2013");
async function poll() {
  try {
    const r = await fetch("/status.json", { cache: "no-store" });
    const s = await r.json();
    el("time").textContent = fixed(s.time_s, 2);
    el("force").textContent = fixed(s.feedback_force_n, 2);
    el("fluoro").textContent = fixed(s.fluoro_time_s, 1);
    el("contrast").textContent = s.contrast === undefined ? "\u2013" : (s.contrast ? "on" : "off");
    const g = el("grade");
    g.textContent = s.tip_grade || "\u2013";
    g.className = s.tip_grade ? "grade-" + s.tip_grade : "";
    el("state").textContent = s.valid ? "" : "waiting for the first frame";
  } catch (e) {
    el("state").textContent = "session ended (no answer)";
  }
  setTimeout(poll, 250);
}
poll();
</script>
</body>
</html>
)html";

}  // namespace

LiveFrame VisualFrameSource::latest(VisualView view) const {
  VisualLatest l = visual_.latest(view);
  return {std::move(l.frame), l.sequence};
}

LiveNumbers VisualFrameSource::numbers() const {
  VisualLatest l = visual_.latest(VisualView::Fluoro);
  if (l.sequence == 0) l = visual_.latest(VisualView::View3d);
  LiveNumbers n;
  n.valid = l.sequence > 0;
  n.time_s = l.time_s;
  n.feedback_force_n = l.feedback_force_n;
  n.tip_grade = l.tip_grade;
  n.fluoro_time_s = l.fluoro_time_s;
  n.contrast_on = l.contrast_on;
  return n;
}

std::string live_view_stats_text(const LiveViewStats& s) {
  std::string text = std::to_string(s.requests) + " requests";
  for (VisualView view : {VisualView::Fluoro, VisualView::View3d}) {
    const auto v = static_cast<std::size_t>(view_index(view));
    const double n = static_cast<double>(s.jpeg_encoded[v]);
    char buf[160];
    std::snprintf(buf, sizeof buf, "; %s: %llu JPEG frames (mean %.1f kB, %.2f ms CPU each), %llu stream parts",
                  visual_view_name(view), static_cast<unsigned long long>(s.jpeg_encoded[v]),
                  n > 0 ? 1e-3 * static_cast<double>(s.jpeg_bytes[v]) / n : 0.0,
                  n > 0 ? 1e-6 * static_cast<double>(s.encode_cpu_ns[v]) / n : 0.0,
                  static_cast<unsigned long long>(s.parts_sent[v]));
    text += buf;
  }
  return text;
}

int parse_live_view_port(const std::string& option, const std::string& text) {
  const bool digits = !text.empty() && text.size() <= 5 &&
                      std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; });
  const int port = digits ? std::stoi(text) : -1;
  if (port < 0 || port > 65535)
    throw InputError(option, "'" + text + "'", "a TCP port from 0 to 65535 (0: any free port)");
  return port;
}

void check_live_view_address(const std::string& option, const std::string& text) {
  sockaddr_storage ss;
  socklen_t length = 0;
  if (!parse_address(text, ss, length))
    throw InputError(option, "'" + text + "'", "an IPv4 or IPv6 address (127.0.0.1, 0.0.0.0, ::1)");
}

// The libmicrohttpd callbacks (C linkage not needed: plain function pointers).
struct LiveViewAccess {
  struct Stream {
    LiveViewServer* server;
    VisualView view;
    std::uint64_t sent = 0;   // sequence of the last part
    std::string part;         // the part being sent: boundary, headers, JPEG, CRLF
    std::size_t offset = 0;
  };

  static ssize_t read_stream(void* cls, std::uint64_t /*pos*/, char* buf, std::size_t max) {
    Stream& s = *static_cast<Stream*>(cls);
    while (s.offset >= s.part.size()) {
      if (!s.server->wait_newer(s.view, s.sent)) return MHD_CONTENT_READER_END_OF_STREAM;
      std::shared_ptr<const LiveViewServer::Encoded> e;
      try {
        e = s.server->encoded(s.view);
      } catch (const std::exception&) {
        return MHD_CONTENT_READER_END_WITH_ERROR;
      }
      if (!e || e->sequence <= s.sent) continue;
      char head[160];
      const int n = std::snprintf(head, sizeof head,
                                  "--%s\r\nContent-Type: image/jpeg\r\nContent-Length: %zu\r\nX-Frame-Sequence: %llu\r\n\r\n",
                                  kBoundary, e->jpeg.size(), static_cast<unsigned long long>(e->sequence));
      s.part.assign(head, static_cast<std::size_t>(n));
      s.part.append(reinterpret_cast<const char*>(e->jpeg.data()), e->jpeg.size());
      s.part.append("\r\n");
      s.offset = 0;
      s.sent = e->sequence;
      std::lock_guard<std::mutex> lock(s.server->mutex_);
      ++s.server->stats_.parts_sent[static_cast<std::size_t>(view_index(s.view))];
    }
    const std::size_t n = std::min(max, s.part.size() - s.offset);
    std::memcpy(buf, s.part.data() + s.offset, n);
    s.offset += n;
    return static_cast<ssize_t>(n);
  }
  static void free_stream(void* cls) { delete static_cast<Stream*>(cls); }

  static MHD_Result send(MHD_Connection* connection, unsigned status, const std::string& body, const char* type) {
    MHD_Response* r = MHD_create_response_from_buffer(body.size(), const_cast<char*>(body.data()), MHD_RESPMEM_MUST_COPY);
    if (!r) return MHD_NO;
    MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, type);
    MHD_add_response_header(r, MHD_HTTP_HEADER_CACHE_CONTROL, "no-store");
    if (status == MHD_HTTP_METHOD_NOT_ALLOWED) MHD_add_response_header(r, MHD_HTTP_HEADER_ALLOW, "GET");
    if (status == MHD_HTTP_SERVICE_UNAVAILABLE) MHD_add_response_header(r, MHD_HTTP_HEADER_RETRY_AFTER, "1");
    const MHD_Result ok = MHD_queue_response(connection, status, r);
    MHD_destroy_response(r);
    return ok;
  }

  static MHD_Result handle(void* cls, MHD_Connection* connection, const char* url, const char* method,
                           const char* /*version*/, const char* /*upload_data*/, std::size_t* /*upload_data_size*/,
                           void** /*con_cls*/) {
    auto& server = *static_cast<LiveViewServer*>(cls);
    {
      std::lock_guard<std::mutex> lock(server.mutex_);
      ++server.stats_.requests;
    }
    const std::string path = url ? url : "";
    if (std::strcmp(method, MHD_HTTP_METHOD_GET) != 0)
      return send(connection, MHD_HTTP_METHOD_NOT_ALLOWED, "405 method not allowed: the live view answers GET only\n",
                  "text/plain; charset=utf-8");
    if (path == "/" || path == "/index.html") return send(connection, MHD_HTTP_OK, kPage, "text/html; charset=utf-8");
    if (path == "/status.json") return send(connection, MHD_HTTP_OK, server.status_json(), "application/json");
    for (VisualView view : {VisualView::Fluoro, VisualView::View3d}) {
      const std::string name = std::string("/") + visual_view_name(view);
      if (path == name + ".jpg") {
        std::shared_ptr<const LiveViewServer::Encoded> e;
        try {
          e = server.encoded(view);
        } catch (const std::exception& ex) {
          return send(connection, MHD_HTTP_INTERNAL_SERVER_ERROR, std::string(ex.what()) + "\n", "text/plain; charset=utf-8");
        }
        if (!e) return send(connection, MHD_HTTP_SERVICE_UNAVAILABLE, "no frame yet\n", "text/plain; charset=utf-8");
        return send(connection, MHD_HTTP_OK, std::string(e->jpeg.begin(), e->jpeg.end()), "image/jpeg");
      }
      if (path == name + ".mjpg") {
        auto* stream = new Stream{&server, view, 0, {}, 0};
        MHD_Response* r = MHD_create_response_from_callback(MHD_SIZE_UNKNOWN, 32 * 1024, read_stream, stream, free_stream);
        if (!r) {
          delete stream;
          return MHD_NO;
        }
        // No chunked encoding, the connection closes when the stream ends.
        MHD_set_response_options(r, MHD_RF_HTTP_1_0_COMPATIBLE_STRICT, MHD_RO_END);
        const std::string type = std::string("multipart/x-mixed-replace; boundary=") + kBoundary;
        MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, type.c_str());
        MHD_add_response_header(r, MHD_HTTP_HEADER_CACHE_CONTROL, "no-store");
        const MHD_Result ok = MHD_queue_response(connection, MHD_HTTP_OK, r);
        MHD_destroy_response(r);
        return ok;
      }
    }
    return send(connection, MHD_HTTP_NOT_FOUND,
                "404 not found: the live view serves /, /fluoro.mjpg, /view3d.mjpg, /fluoro.jpg, /view3d.jpg, "
                "/status.json\n",
                "text/plain; charset=utf-8");
  }
};

LiveViewServer::LiveViewServer(const LiveFrameSource& source, LiveViewParams params)
    : source_(source), params_(std::move(params)) {
  check_live_view_address("live view: bind_address", params_.bind_address);
  if (params_.port < 0 || params_.port > 65535)
    throw InputError("live view: port", std::to_string(params_.port), "a TCP port from 0 to 65535");
  if (params_.jpeg_quality < 1 || params_.jpeg_quality > 100)
    throw InputError("live view: jpeg_quality", std::to_string(params_.jpeg_quality), "a quality from 1 to 100");
  if (!(params_.poll_hz > 0.0 && params_.poll_hz <= 1000.0))
    throw InputError("live view: poll_hz", std::to_string(params_.poll_hz), "a rate in (0, 1000] Hz");
  if (params_.max_connections < 1)
    throw InputError("live view: max_connections", "0", "at least 1");
}

LiveViewServer::~LiveViewServer() { stop(); }

void LiveViewServer::start() {
  if (daemon_) return;
  const std::string where = "--serve " + params_.bind_address + ":" + std::to_string(params_.port);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stopping_) throw InputError(where, "a stopped server", "a new LiveViewServer");
  }
  sockaddr_storage addr;
  socklen_t length = 0;
  parse_address(params_.bind_address, addr, length);  // checked in the constructor
  const bool v6 = addr.ss_family == AF_INET6;
  if (v6)
    reinterpret_cast<sockaddr_in6*>(&addr)->sin6_port = htons(static_cast<std::uint16_t>(params_.port));
  else
    reinterpret_cast<sockaddr_in*>(&addr)->sin_port = htons(static_cast<std::uint16_t>(params_.port));
  // Our own listening socket (MHD_OPTION_LISTEN_SOCKET): its bind error
  // names the cause, and getsockname gives the port that 0 picked.
  const int fd = ::socket(addr.ss_family, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw InputError(where, std::string("socket(): ") + std::strerror(errno), "a TCP socket");
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (v6) setsockopt(fd, IPPROTO_IPV6, IPV6_V6ONLY, &one, sizeof one);
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&addr), length) != 0 || ::listen(fd, 32) != 0) {
    const int e = errno;
    ::close(fd);
    throw InputError(where, std::string("cannot listen: ") + std::strerror(e),
                     "a free port on a local address (another server on it? try another --serve port)");
  }
  sockaddr_storage bound{};
  socklen_t bound_length = sizeof bound;
  getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &bound_length);
  bound_port_ = ntohs(v6 ? reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port : reinterpret_cast<sockaddr_in*>(&bound)->sin_port);

  const unsigned flags = MHD_USE_INTERNAL_POLLING_THREAD | MHD_USE_THREAD_PER_CONNECTION | MHD_USE_POLL | MHD_USE_ITC |
                         (v6 ? MHD_USE_IPv6 : 0);
  daemon_ = MHD_start_daemon(flags, 0, nullptr, nullptr, &LiveViewAccess::handle, this,  //
                             MHD_OPTION_LISTEN_SOCKET, fd,                                 //
                             MHD_OPTION_CONNECTION_LIMIT, params_.max_connections,         //
                             MHD_OPTION_CONNECTION_TIMEOUT, 30u,                           // idle keep-alive, s
                             MHD_OPTION_END);
  if (!daemon_) {
    ::close(fd);  // MHD closes the listening socket only in MHD_stop_daemon
    throw InputError(where, "libmicrohttpd did not start", "an HTTP server (threads available?)");
  }
}

void LiveViewServer::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  stop_cv_.notify_all();  // every stream's wait returns: its reader ends the stream
  if (daemon_) {
    MHD_stop_daemon(daemon_);  // closes the connections, joins their threads
    daemon_ = nullptr;
  }
}

std::string LiveViewServer::url() const {
  const bool v6 = params_.bind_address.find(':') != std::string::npos;
  return "http://" + (v6 ? "[" + params_.bind_address + "]" : params_.bind_address) + ":" + std::to_string(bound_port_) + "/";
}

LiveViewStats LiveViewServer::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

std::shared_ptr<const LiveViewServer::Encoded> LiveViewServer::encoded(VisualView view) {
  const auto v = static_cast<std::size_t>(view_index(view));
  std::lock_guard<std::mutex> lock(encode_mutex_[v]);  // a second client waits for this encoding, then shares it
  LiveFrame f = source_.latest(view);
  if (!f.frame) return nullptr;
  if (cache_[v] && cache_[v]->sequence == f.sequence) return cache_[v];
  auto e = std::make_shared<Encoded>();
  e->sequence = f.sequence;
  render::JpegParams jp;
  jp.quality = params_.jpeg_quality;
  const std::int64_t t0 = thread_cpu_ns();
  e->jpeg = render::encode_jpeg(*f.frame, jp);
  const std::int64_t cpu = thread_cpu_ns() - t0;
  cache_[v] = e;
  std::lock_guard<std::mutex> stats_lock(mutex_);
  ++stats_.jpeg_encoded[v];
  stats_.jpeg_bytes[v] += e->jpeg.size();
  stats_.encode_cpu_ns[v] += cpu;
  return e;
}

bool LiveViewServer::wait_newer(VisualView view, std::uint64_t after) {
  const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(1.0 / params_.poll_hz));
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stopping_) {
    lock.unlock();
    const std::uint64_t sequence = source_.latest(view).sequence;  // the source's lock, not ours
    lock.lock();
    if (stopping_) break;
    if (sequence > after) return true;
    stop_cv_.wait_for(lock, period, [this] { return stopping_; });
  }
  return false;
}

std::string LiveViewServer::status_json() const {
  const LiveNumbers n = source_.numbers();
  const std::uint64_t fluoro = source_.latest(VisualView::Fluoro).sequence;
  const std::uint64_t view3d = source_.latest(VisualView::View3d).sequence;
  std::string s = "{\"valid\": ";
  s += n.valid ? "true" : "false";
  if (n.valid) {
    s += ", \"time_s\": " + json_number(n.time_s, "%.3f");
    s += ", \"feedback_force_n\": " + json_number(n.feedback_force_n, "%.4f");
    s += std::string(", \"tip_grade\": \"") + anatomy::grade_name(n.tip_grade) + "\"";
    s += ", \"fluoro_time_s\": " + json_number(n.fluoro_time_s, "%.2f");
    s += std::string(", \"contrast\": ") + (n.contrast_on ? "true" : "false");
  }
  s += ", \"frames\": {\"fluoro\": " + std::to_string(fluoro) + ", \"view3d\": " + std::to_string(view3d) + "}}\n";
  return s;
}

std::string LiveViewServer::page_html() { return kPage; }

}  // namespace endo::trainer
