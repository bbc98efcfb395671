// The live view (`endotrainer run --render --serve PORT`): an HTTP server in
// the run process that shows the visual thread's two views while the session
// runs, for a trainee at the haptic device.
//
//   GET /              a self-contained HTML page (no external resources): both
//                      views side by side as <img> of the streams below, and the
//                      live numbers from /status.json (a few lines of inline
//                      script; the images need none)
//   GET /fluoro.mjpg   multipart/x-mixed-replace stream of JPEG frames, each new
//   GET /view3d.mjpg   frame of the view sent once (a browser shows it in <img>)
//   GET /fluoro.jpg    the view's latest frame (503 before its first)
//   GET /view3d.jpg
//   GET /status.json   the numbers of the latest frame's snapshot: simulated time,
//                      feedback force, tip grade, fluoroscopy time, contrast, and
//                      each view's frame count
//   anything else: 404; a method other than GET: 405.
//
// Threads: libmicrohttpd's (one listening thread and one per connection, at
// most LiveViewParams::max_connections). Nothing here touches the haptic
// thread: frames come from a LiveFrameSource (the VisualThread's latest frame
// under its mutex, a shared_ptr copy). JPEG encoding runs in the connection
// threads, on demand, at most once per frame and view (the encoded frame is
// shared between clients), so nothing is encoded while no client is
// connected and the visual thread's 30 Hz rendering does not pay for it. A
// stream waits for the next frame by polling the source's sequence number at
// LiveViewParams::poll_hz on a condition variable that stop() signals, so a
// stream with nothing new costs one mutex lock per poll and stop() ends it at
// once. The server's threads are not pinned (they inherit the starting
// thread's affinity): on the haptic loop's CPU they only get the time its
// SCHED_FIFO thread leaves (haptics/loop.h), so they never delay a step, and
// they need not compete with the visual thread on its CPU. Encoding costs
// ~1–1.7 ms CPU per 640 × 480 frame (docs/benchmarks.md, "Live view").
//
// Security: no authentication and no TLS; the default address is 127.0.0.1.
#pragma once

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "engine/anatomy/grading.h"
#include "engine/render/frame.h"
#include "trainer/visual.h"

struct MHD_Daemon;

namespace endo::trainer {

// The latest frame of a view and its sequence number (increases with each new
// frame of that view; 0 and no frame: none yet).
struct LiveFrame {
  std::shared_ptr<const render::Frame> frame;
  std::uint64_t sequence = 0;
};

// The numbers /status.json reports (from the latest frame's snapshot).
struct LiveNumbers {
  bool valid = false;  // false: no frame yet (the JSON then has only the frame counts)
  double time_s = 0.0;
  double feedback_force_n = 0.0;
  anatomy::Grade tip_grade = anatomy::Grade::Safe;
  double fluoro_time_s = 0.0;
  bool contrast_on = false;
};

// What the server shows. Called from the server's threads, often (every poll
// of every stream): must be cheap and thread-safe.
class LiveFrameSource {
 public:
  virtual ~LiveFrameSource() = default;
  virtual LiveFrame latest(VisualView view) const = 0;
  virtual LiveNumbers numbers() const = 0;
};

// The VisualThread's latest frames (VisualThread::latest; it must keep them:
// VisualParams::keep_latest) and the fluoroscopy's (else the 3D view's) numbers.
class VisualFrameSource final : public LiveFrameSource {
 public:
  explicit VisualFrameSource(const VisualThread& visual) : visual_(visual) {}
  LiveFrame latest(VisualView view) const override;
  LiveNumbers numbers() const override;

 private:
  const VisualThread& visual_;
};

struct LiveViewParams {
  std::string bind_address = "127.0.0.1";  // IPv4 or IPv6 literal
  int port = 0;                            // [0, 65535]; 0: a free port (LiveViewServer::port())
  int jpeg_quality = 80;                   // render::JpegParams::quality
  double poll_hz = 60.0;                   // streams look for a new frame this often, (0, 1000]
  unsigned max_connections = 16;           // one thread each
};

struct LiveViewStats {
  std::array<std::uint64_t, 2> jpeg_encoded{};  // frames encoded, per view (Fluoro, View3d)
  std::array<std::uint64_t, 2> jpeg_bytes{};    // their total size
  std::array<std::int64_t, 2> encode_cpu_ns{};  // their encoding's CPU time (the encoding thread's clock)
  std::array<std::uint64_t, 2> parts_sent{};    // stream parts queued, per view
  std::uint64_t requests = 0;
};

// One line for the console: requests, and per view the frames encoded, their
// mean size and CPU time per frame, and the stream parts sent.
std::string live_view_stats_text(const LiveViewStats& stats);

// "--serve" values: a port in [0, 65535] (text of decimal digits), an IPv4 or
// IPv6 address literal. Throw endo::InputError whose where() is `option`.
int parse_live_view_port(const std::string& option, const std::string& text);
void check_live_view_address(const std::string& option, const std::string& text);

class LiveViewServer {
 public:
  // Does not start. Throws endo::InputError for bad params (where: "live view").
  LiveViewServer(const LiveFrameSource& source, LiveViewParams params);
  ~LiveViewServer();  // stop()
  LiveViewServer(const LiveViewServer&) = delete;
  LiveViewServer& operator=(const LiveViewServer&) = delete;

  // Binds, listens and starts the server's threads. Throws endo::InputError
  // (where: "--serve ADDR:PORT") when the address cannot be bound (in use, not
  // local, …) or the server cannot start.
  void start();
  // Ends every stream (each returns from its wait at once), closes the
  // connections and joins the server's threads. Idempotent.
  void stop();
  bool running() const { return daemon_ != nullptr; }
  int port() const { return bound_port_; }  // the bound port once started
  std::string url() const;                  // http://ADDR:PORT/ ([ADDR] for IPv6)
  LiveViewStats stats() const;

  // The JPEG of the view's latest frame with its sequence number (nullptr
  // before the first frame): encoded here the first time a frame is asked for,
  // later calls for the same frame share the bytes. Any thread.
  struct Encoded {
    std::uint64_t sequence = 0;
    std::vector<std::uint8_t> jpeg;
  };
  std::shared_ptr<const Encoded> encoded(VisualView view);

  // The page GET / serves.
  static std::string page_html();

 private:
  friend struct LiveViewAccess;
  std::string status_json() const;
  // Streams: wait until the view has a frame newer than `after` (true) or the
  // server stops (false), polling at poll_hz.
  bool wait_newer(VisualView view, std::uint64_t after);

  const LiveFrameSource& source_;
  LiveViewParams params_;
  MHD_Daemon* daemon_ = nullptr;
  int bound_port_ = 0;

  std::array<std::mutex, 2> encode_mutex_;  // held while a view's frame is encoded
  std::array<std::shared_ptr<const Encoded>, 2> cache_;  // under encode_mutex_

  mutable std::mutex mutex_;  // stopping_ and stats_
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  LiveViewStats stats_;
};

}  // namespace endo::trainer
