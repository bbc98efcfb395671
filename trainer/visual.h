// The visual thread (issue 5, DESIGN.md "Threads and what they share"): renders
// the latest snapshot the haptic thread publishes, at its own rate, and hands
// the frames to its sinks. It never slows the haptic thread: the haptic side
// only fills a slot of a triple buffer and publishes it (lock-free, no
// allocation, never waits), the visual thread takes the newest complete one.
//
//   setup:           render::RenderSnapshot proto; prepare_render_snapshot(model, proto);
//                    VisualThread v(scene, proto, params);   (scene: make_model_scene(model, …))
//   haptic thread:   fill_render_snapshot(model, state, output, extras, v.write_snapshot());
//                    v.publish();                       (every step, or every few)
//   session/UI:      v.start(); v.send(command); v.latest_png(view); v.stop();
//
// Loop (in its own thread, which owns the GL context and the Renderer): sleep
// to the next absolute deadline (clock_nanosleep TIMER_ABSTIME, period
// 1/rate_hz; a tick that starts more than a period late re-anchors, it never
// bursts to catch up), drain the command mailbox, take the newest snapshot,
// and render the enabled views only when something changed: a new snapshot, a
// camera command, a key-frame request, or an asynchronous fluoroscopy
// background (a new C-arm angle) that just became ready. Otherwise the tick is
// counted as skipped. A C-arm angle change never stalls the loop: the
// background is computed on a worker (FluoroSettings::background_async is
// forced on) and the previous background is shown meanwhile.
//
// CPU: Mesa llvmpipe is limited to ContextParams::llvmpipe_threads (1) and,
// with `cpu` ≥ 0, the visual thread pins itself to that CPU before creating
// the context, so llvmpipe's rasteriser thread and the background worker
// (created by it) inherit the pinning and stay off the haptic core.
//
// Sinks (each frame rendered, per view): numbered PNG files in png_dir
// (fluoro_000001.png, view3d_000001.png, …, written atomically; the encoding,
// ~21 ms per 1024 × 768 frame, is done in the visual thread), the latest frame
// in memory (latest_frame; latest_png encodes it on demand in the caller's
// thread, once per frame, for streaming), and key frames:
// send(VisualCommand::key_frame(id)) passes the next frame of each view to
// on_key_frame(view, id, frame) (called in the visual thread). A render or
// sink error in that tick fails the pending requests instead: each gets
// on_key_frame_failed(id, error text) once (it may have had some views'
// frames before the error) and is not retried.
//
// The C-arm command, contrast and fluoroscopy time travel in the snapshot
// (SnapshotExtras); the orbit camera and key-frame requests through the
// mailbox. The fluoroscopy image size is the params' width × height (it
// overrides the snapshot's carm.pixels_u/v).
//
// No EGL (no Mesa, no device): start() returns false and error() holds the
// RenderError text; the session can run without video.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "engine/render/render.h"
#include "haptics/exchange.h"
#include "haptics/histogram.h"

namespace endo::trainer {

enum class VisualView : std::uint8_t { Fluoro = 0, View3d = 1 };
const char* visual_view_name(VisualView view);  // "fluoro", "view3d"

// A command to the visual thread (trivially copyable, for the SPSC mailbox).
struct VisualCommand {
  enum class Kind : std::uint8_t { Orbit, KeyFrame };
  Kind kind = Kind::Orbit;
  double azimuth_rad = 0.0;    // Orbit: the camera's new absolute angles and distance
  double elevation_rad = 0.0;
  double distance_m = 0.0;     // ≤ 0 keeps the current distance
  std::int64_t id = 0;         // KeyFrame: passed to on_key_frame

  static VisualCommand orbit(double azimuth_rad, double elevation_rad, double distance_m = 0.0) {
    VisualCommand c;
    c.kind = Kind::Orbit;
    c.azimuth_rad = azimuth_rad;
    c.elevation_rad = elevation_rad;
    c.distance_m = distance_m;
    return c;
  }
  static VisualCommand key_frame(std::int64_t id) {
    VisualCommand c;
    c.kind = Kind::KeyFrame;
    c.id = id;
    return c;
  }
};

struct VisualParams {
  double rate_hz = 30.0;                 // (0, 240]
  // Pulsed fluoroscopy (the scenario's imaging.fluoroscopy_frame_rate_fps):
  // > 0 makes a new fluoroscopy image at most this often, by the snapshots'
  // simulated time, and only while the pedal is pressed (the snapshot's
  // fluoroscopy time advanced since the last image); between pulses, and
  // with the pedal released, the last image holds (last-image hold), as on a
  // C-arm's monitor. Pulses fall on the first snapshot at or after each pulse
  // time (a steady cadence); pressing the pedal again starts the train anew. The 3D view is rendered every tick regardless. 0: a
  // fluoroscopy image every rendered tick. [0, 240].
  double fluoro_pulse_hz = 0.0;
  bool fluoro = true;                    // render the synthetic fluoroscopy
  bool view3d = true;                    // render the 3D view
  int width = 1024;                      // both views, pixels
  int height = 768;
  render::FluoroSettings fluoro_settings;
  render::View3dSettings view3d_settings;
  render::OrbitCamera camera;            // initial camera (its width/height are replaced)
  render::ContextParams context;         // llvmpipe_threads 1 by default
  int cpu = -1;                          // ≥ 0: pin the visual thread (and llvmpipe's) to this CPU
  std::string png_dir;                   // non-empty: every frame as numbered PNG files there
  bool keep_latest = true;               // keep each view's latest frame for latest_frame()/latest_png()
  std::function<void(VisualView, std::int64_t id, const render::Frame&)> on_key_frame;
  std::function<void(std::int64_t id, const std::string& error)> on_key_frame_failed;
  // The fluoroscopy's CT, when the scene has none yet (e.g. scenario_background_ct):
  // called once on a worker thread the visual thread starts after its renderer
  // (so it shares the visual thread's CPU pinning), never on the haptic
  // thread and without delaying start(). Its volume replaces the scene's CT
  // (Renderer::set_ct); the frames before show no background. An exception
  // leaves the fluoroscopy without background (VisualStats::background_ct_error),
  // and so does an empty volume (no voxels: e.g. a Surface source; neither
  // done nor an error), or a worker thread that cannot be started (an error).
  // `cancelled` becomes true when stop() is called: the function should check
  // it between its phases and return early (what it returns is then not
  // installed; scenario_background_ct does so). stop() waits for the worker,
  // i.e. for the phase it is in (a phase cannot be interrupted: a phantom's
  // make_phantom takes up to ~4.5 s at load 7, so a short session's `run` may
  // wait that long before it writes the report).
  std::function<anatomy::Volume(const std::atomic<bool>& cancelled)> background_ct;
};

struct VisualStats {
  std::uint64_t ticks = 0;            // loop periods run
  std::uint64_t frames_rendered = 0;  // ticks that rendered (every enabled view, or with pulsed
                                      // fluoroscopy the 3D view and a fluoroscopy pulse if due)
  std::uint64_t fluoro_frames = 0;    // fluoroscopy images rendered
  std::uint64_t view3d_frames = 0;    // 3D view images rendered
  std::uint64_t frames_skipped = 0;   // ticks with nothing new to render
  std::uint64_t late_ticks = 0;       // ticks that started more than a period late (re-anchored)
  std::uint64_t errors = 0;           // frames that threw (last_error holds the text)
  std::uint64_t snapshots_taken = 0;  // new snapshots taken from the triple buffer
  std::uint64_t fluoro_frames_with_background = 0;  // fluoroscopy frames that showed a CT background
  haptics::TimingSummary render;      // per rendered tick, all views and sinks (ns)
  std::string last_error;
  // VisualParams::background_ct: requested, done (installed), its wall time, or what it threw.
  bool background_ct_requested = false;
  bool background_ct_done = false;
  double background_ct_seconds = 0.0;
  std::string background_ct_error;
  double seconds = 0.0;               // wall time of the loop so far (fps = frames_rendered / seconds)
};

// One line for the console: frames, achieved fps, render time per tick,
// late/skipped ticks, errors and the background CT's state.
std::string visual_stats_text(const VisualStats& stats);
// The same as a JSON object (no trailing newline): frames_rendered, seconds,
// fps, ticks, late_ticks, frames_skipped, errors, render_ms_p50/p99/max,
// fluoro_frames_with_background, background_ct (loaded / seconds / error).
std::string visual_stats_json(const VisualStats& stats);

// A view's latest frame, its number, and the numbers of the snapshot it shows
// (for a live display: trainer/live_view.h).
struct VisualLatest {
  std::shared_ptr<const render::Frame> frame;  // nullptr before the view's first frame
  std::uint64_t sequence = 0;                  // the view's frames kept so far (1: its first)
  double time_s = 0.0;                         // RenderSnapshot::time_s (simulated)
  double feedback_force_n = 0.0;               // RenderSnapshot::feedback_force_n
  anatomy::Grade tip_grade = anatomy::Grade::Safe;
  double fluoro_time_s = 0.0;
  bool contrast_on = false;
};

class VisualThread {
 public:
  // `prototype` sizes the triple buffer's three slots (prepare_render_snapshot).
  // Throws endo::InputError for a null scene or bad params (rate, size, no
  // view enabled, a png_dir that is not a directory).
  VisualThread(std::shared_ptr<const render::Scene> scene, const render::RenderSnapshot& prototype,
               VisualParams params);
  ~VisualThread();  // stop()
  VisualThread(const VisualThread&) = delete;
  VisualThread& operator=(const VisualThread&) = delete;

  // Haptic side (one thread): fill the slot, then publish it. Lock-free and
  // allocation-free (given a prepared prototype), never waits.
  render::RenderSnapshot& write_snapshot() noexcept { return buffer_.write_buffer(); }
  void publish() noexcept { buffer_.publish(); }

  // Control side (one thread). start() returns once the thread has its GL
  // context and renderer (true), or failed to get them (false, error()).
  bool start();
  // Ends the loop after its current tick and joins; raises the background CT
  // worker's cancel flag and waits for it (for the phase it is in).
  void stop();
  bool running() const noexcept { return running_.load(std::memory_order_acquire); }
  std::string error() const;
  // Into the mailbox (one producer thread); false when it is full.
  bool send(const VisualCommand& command) noexcept { return mailbox_.try_push(command); }

  // Any thread. nullptr before the view's first frame (or with keep_latest off).
  std::shared_ptr<const render::Frame> latest_frame(VisualView view) const;
  // The same frame with its sequence number and snapshot numbers (sequence 0
  // and no frame before the first).
  VisualLatest latest(VisualView view) const;
  // The latest frame as PNG, encoded in the calling thread the first time it is
  // asked for (later calls for the same frame return the same bytes).
  std::shared_ptr<const std::vector<std::uint8_t>> latest_png(VisualView view) const;
  VisualStats stats() const;
  std::string gl_renderer() const;  // "" before start()

 private:
  void run() noexcept;
  // Renders the views due this tick; returns whether any was rendered.
  bool render_tick(bool fresh, bool fluoro_forced);

  std::shared_ptr<const render::Scene> scene_;
  VisualParams params_;
  haptics::TripleBuffer<render::RenderSnapshot> buffer_;
  haptics::Mailbox<VisualCommand, 64> mailbox_;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<int> started_{0};  // 0 pending, 1 ready, −1 failed

  // Visual thread only.
  std::unique_ptr<render::Renderer> renderer_;
  render::RenderSnapshot local_;
  render::OrbitCamera camera_;
  std::vector<std::int64_t> key_frames_;
  bool have_snapshot_ = false;
  int png_number_ = 1;
  // Pulsed fluoroscopy (VisualParams::fluoro_pulse_hz): the simulated time the
  // next pulse is due, and the fluoroscopy time at the last image.
  bool have_fluoro_ = false;
  double next_pulse_s_ = 0.0;
  double last_pulse_fluoro_s_ = 0.0;
  bool pedal_up_ = false;  // the last due pulse was held for the pedal
  haptics::TimingHistogram render_ns_;
  std::thread ct_worker_;
  std::atomic<bool> ct_done_{false};
  std::atomic<bool> ct_cancel_{false};  // stop(): the worker returns at its next check
  anatomy::Volume ct_result_;
  std::string ct_error_;
  double ct_seconds_ = 0.0;

  mutable std::mutex mutex_;  // guards what other threads read
  std::string error_;
  std::string gl_renderer_;
  std::shared_ptr<const render::Frame> latest_[2];
  VisualLatest latest_info_[2];  // latest_[v] with its sequence and numbers
  mutable std::shared_ptr<const render::Frame> encoded_frame_[2];          // latest_png's cache:
  mutable std::shared_ptr<const std::vector<std::uint8_t>> encoded_png_[2];  // the frame and its PNG
  VisualStats stats_;
};

}  // namespace endo::trainer
