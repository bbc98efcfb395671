#include "trainer/visual.h"

#include <pthread.h>
#include <sched.h>
#include <sys/prctl.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <string_view>

#include "engine/error.h"
#include "engine/file_util.h"
#include "haptics/loop.h"

namespace endo::trainer {

const char* visual_view_name(VisualView view) { return view == VisualView::Fluoro ? "fluoro" : "view3d"; }

namespace {
double visual_fps(const VisualStats& s) { return s.seconds > 0 ? static_cast<double>(s.frames_rendered) / s.seconds : 0.0; }
}  // namespace

std::string visual_stats_text(const VisualStats& s) {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "%llu frames in %.1f s (%.1f fps; %llu fluoroscopy, %llu 3D images), render p50 %.1f ms p99 %.1f ms per tick, "
                "%llu ticks late, %llu skipped, %llu errors; background CT %s",
                static_cast<unsigned long long>(s.frames_rendered), s.seconds, visual_fps(s),
                static_cast<unsigned long long>(s.fluoro_frames), static_cast<unsigned long long>(s.view3d_frames),
                1e-6 * s.render.p50_ns,
                1e-6 * s.render.p99_ns, static_cast<unsigned long long>(s.late_ticks),
                static_cast<unsigned long long>(s.frames_skipped), static_cast<unsigned long long>(s.errors),
                s.background_ct_done ? "loaded"
                : !s.background_ct_error.empty() ? "failed"
                : s.background_ct_requested ? "not ready before the last frame"
                                            : "none");
  std::string out = buf;
  if (s.background_ct_done) {
    std::snprintf(buf, sizeof buf, " in %.2f s, %llu fluoroscopy frames with it", s.background_ct_seconds,
                  static_cast<unsigned long long>(s.fluoro_frames_with_background));
    out += buf;
  }
  if (!s.background_ct_error.empty()) out += " (" + s.background_ct_error + ")";
  if (!s.last_error.empty()) out += "; last error: " + s.last_error;
  return out;
}

std::string visual_stats_json(const VisualStats& s) {
  auto quote = [](const std::string& t) {
    std::string q = "\"";
    for (char c : t) {
      if (c == '"' || c == '\\') q += '\\';
      if (static_cast<unsigned char>(c) < 0x20) c = ' ';
      q += c;
    }
    return q + "\"";
  };
  char buf[768];
  std::snprintf(buf, sizeof buf,
                "{\"frames_rendered\": %llu, \"fluoro_frames\": %llu, \"view3d_frames\": %llu, \"seconds\": %.3f, "
                "\"fps\": %.2f, \"ticks\": %llu, \"late_ticks\": %llu, "
                "\"frames_skipped\": %llu, \"errors\": %llu, \"render_ms_p50\": %.3f, \"render_ms_p99\": %.3f, "
                "\"render_ms_max\": %.3f, \"fluoro_frames_with_background\": %llu, \"background_ct_loaded\": %s, "
                "\"background_ct_seconds\": %.3f, ",
                static_cast<unsigned long long>(s.frames_rendered), static_cast<unsigned long long>(s.fluoro_frames),
                static_cast<unsigned long long>(s.view3d_frames), s.seconds, visual_fps(s),
                static_cast<unsigned long long>(s.ticks), static_cast<unsigned long long>(s.late_ticks),
                static_cast<unsigned long long>(s.frames_skipped), static_cast<unsigned long long>(s.errors),
                1e-6 * s.render.p50_ns, 1e-6 * s.render.p99_ns, 1e-6 * s.render.max_ns,
                static_cast<unsigned long long>(s.fluoro_frames_with_background), s.background_ct_done ? "true" : "false",
                s.background_ct_seconds);
  return buf + std::string("\"background_ct_error\": ") + quote(s.background_ct_error) +
         ", \"last_error\": " + quote(s.last_error) + "}";
}

VisualThread::VisualThread(std::shared_ptr<const render::Scene> scene, const render::RenderSnapshot& prototype,
                           VisualParams params)
    : scene_(std::move(scene)), params_(std::move(params)), buffer_(prototype), local_(prototype) {
  if (!scene_) throw InputError("VisualThread", "a null scene", "a render::Scene");
  if (!(params_.rate_hz > 0.0 && params_.rate_hz <= 240.0))
    throw InputError("VisualParams.rate_hz", std::to_string(params_.rate_hz), "a rate in (0, 240] Hz");
  if (!(params_.fluoro_pulse_hz >= 0.0 && params_.fluoro_pulse_hz <= 240.0))
    throw InputError("VisualParams.fluoro_pulse_hz", std::to_string(params_.fluoro_pulse_hz),
                     "0 (every tick) or a pulse rate in (0, 240] Hz");
  if (params_.width < 1 || params_.height < 1 || params_.width > 8192 || params_.height > 8192)
    throw InputError("VisualParams.width/height", std::to_string(params_.width) + "x" + std::to_string(params_.height),
                     "1..8192 pixels each");
  if (!params_.fluoro && !params_.view3d)
    throw InputError("VisualParams.fluoro/view3d", "both views off", "at least one view to render");
  if (!params_.png_dir.empty() && !std::filesystem::is_directory(params_.png_dir))
    throw InputError("VisualParams.png_dir", params_.png_dir, "an existing directory");
  // Copying a vector does not copy its capacity: give each of the three slots
  // the prototype's room (write, publish, take: the slots rotate through the
  // writer's place; no thread runs yet), so the haptic side never allocates.
  for (int k = 0; k < 3; ++k) {
    render::RenderSnapshot& slot = buffer_.write_buffer();
    slot.wire_nodes.reserve(prototype.wire_nodes.capacity());
    slot.contacts.reserve(prototype.contacts.capacity());
    slot.wall.reserve(prototype.wall.capacity());
    buffer_.publish();
    buffer_.update();
  }
  params_.fluoro_settings.background_async = true;
  camera_ = params_.camera;
  camera_.width = params_.width;
  camera_.height = params_.height;
  key_frames_.reserve(64);
}

VisualThread::~VisualThread() { stop(); }

bool VisualThread::start() {
  if (thread_.joinable()) return started_.load() == 1;
  started_.store(0);
  ct_cancel_.store(false, std::memory_order_release);
  running_.store(true, std::memory_order_release);
  thread_ = std::thread([this] { run(); });
  started_.wait(0, std::memory_order_acquire);
  if (started_.load(std::memory_order_acquire) == 1) return true;
  thread_.join();
  running_.store(false, std::memory_order_release);
  return false;
}

void VisualThread::stop() {
  ct_cancel_.store(true, std::memory_order_release);
  running_.store(false, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

std::string VisualThread::error() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return error_;
}

std::string VisualThread::gl_renderer() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return gl_renderer_;
}

std::shared_ptr<const render::Frame> VisualThread::latest_frame(VisualView view) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return latest_[static_cast<int>(view)];
}

VisualLatest VisualThread::latest(VisualView view) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return latest_info_[static_cast<int>(view)];
}

std::shared_ptr<const std::vector<std::uint8_t>> VisualThread::latest_png(VisualView view) const {
  const int v = static_cast<int>(view);
  std::shared_ptr<const render::Frame> frame;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    frame = latest_[v];
    if (!frame) return nullptr;
    if (encoded_frame_[v] == frame) return encoded_png_[v];
  }
  auto png = std::make_shared<const std::vector<std::uint8_t>>(render::encode_png(*frame));  // outside the lock
  std::lock_guard<std::mutex> lock(mutex_);
  encoded_frame_[v] = frame;
  encoded_png_[v] = png;
  return png;
}

VisualStats VisualThread::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

void VisualThread::run() noexcept {
  // Pin first: llvmpipe's threads and the background worker inherit the affinity.
  std::string setup_error;
  if (params_.cpu >= 0) {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(params_.cpu, &one);
    if (const int rc = pthread_setaffinity_np(pthread_self(), sizeof one, &one); rc != 0)
      setup_error = std::string("VisualThread: pinning to CPU ") + std::to_string(params_.cpu) + " refused: " +
                    std::strerror(rc);
  }
  prctl(PR_SET_TIMERSLACK, 50'000UL, 0UL, 0UL, 0UL);  // 50 µs: a 30 Hz deadline needs no more
  if (setup_error.empty()) {
    try {
      renderer_ = std::make_unique<render::Renderer>(scene_, params_.context);
      std::lock_guard<std::mutex> lock(mutex_);
      gl_renderer_ = renderer_->gl_renderer();
    } catch (const std::exception& e) {
      setup_error = std::string("VisualThread: no rendering (") + e.what() + ")";
    }
  }
  if (!setup_error.empty()) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      error_ = setup_error;
    }
    running_.store(false, std::memory_order_release);
    started_.store(-1, std::memory_order_release);
    started_.notify_all();
    return;
  }
  started_.store(1, std::memory_order_release);
  started_.notify_all();
  if (params_.background_ct && params_.fluoro) {
    // Inherits this thread's affinity. Normal priority: until it is done the
    // fluoroscopy has no background to show, and a niced worker is starved on a
    // loaded CPU (measured: 4.5 s for the CT and no projection within 16 s at
    // load 7 with nice 10).
    // Creating the thread may throw (std::system_error: no resources); run()
    // is noexcept, so that is caught and reported like the CT's own failure.
    std::string start_error;
    try {
      ct_worker_ = std::thread([this] {
        const auto t0 = std::chrono::steady_clock::now();
        try {
          ct_result_ = params_.background_ct(ct_cancel_);
        } catch (const std::exception& e) {
          ct_error_ = e.what();
        }
        ct_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        ct_done_.store(true, std::memory_order_release);
      });
    } catch (const std::exception& e) {
      start_error = std::string("the background CT worker could not be started: ") + e.what();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    stats_.background_ct_requested = true;
    stats_.background_ct_error = start_error;
  }
  bool ct_installed = false;

  const haptics::MonotonicClock clock(0);  // clock_nanosleep to the deadline, no spinning
  const std::int64_t period = static_cast<std::int64_t>(std::llround(1e9 / params_.rate_hz));
  const std::int64_t loop_start = clock.now_ns();
  std::int64_t deadline = loop_start + period;
  bool camera_changed = true;
  while (running_.load(std::memory_order_acquire)) {
    clock.sleep_until(deadline);
    const std::int64_t start = clock.now_ns();
    bool late = false;
    if (start - deadline > period) {
      late = true;
      deadline = start + period;  // re-anchor: skip the missed periods
    } else {
      deadline += period;
    }
    VisualCommand c;
    while (mailbox_.try_pop(c)) {
      if (c.kind == VisualCommand::Kind::Orbit) {
        if (std::isfinite(c.azimuth_rad) && std::isfinite(c.elevation_rad)) {
          camera_.azimuth_rad = c.azimuth_rad;
          camera_.elevation_rad = c.elevation_rad;
          if (c.distance_m > 0 && std::isfinite(c.distance_m)) camera_.distance_m = c.distance_m;
          camera_changed = true;
        }
      } else if (key_frames_.size() < key_frames_.capacity()) {
        key_frames_.push_back(c.id);
      }
    }
    // The background CT arrived: install it (its projection is then computed
    // asynchronously like a new C-arm angle's) and render to start that.
    bool ct_arrived = false;
    if (ct_worker_.joinable() && !ct_installed && ct_done_.load(std::memory_order_acquire)) {
      ct_worker_.join();
      ct_installed = true;
      // An empty volume (no voxels, e.g. a Surface source's) is no CT: nothing installed.
      const bool have_ct = !ct_result_.voxels.empty() && ct_result_.geometry.voxel_count() > 0;
      // Nor is a volume that arrives after stop() cancelled the worker (the loop is ending).
      const bool cancelled = ct_cancel_.load(std::memory_order_acquire);
      if (ct_error_.empty() && params_.fluoro && have_ct && !cancelled) {
        try {
          renderer_->set_ct(std::make_shared<const anatomy::Volume>(std::move(ct_result_)));
          ct_arrived = true;
        } catch (const std::exception& e) {
          ct_error_ = e.what();
        }
      }
      std::lock_guard<std::mutex> lock(mutex_);
      stats_.background_ct_done = ct_arrived;
      stats_.background_ct_seconds = ct_seconds_;
      stats_.background_ct_error = ct_error_;
    }
    const bool fresh = buffer_.update();
    const bool view_changed = camera_changed && params_.view3d;
    if (fresh) have_snapshot_ = true;
    // The asynchronous background of a new C-arm angle finished: show it.
    const bool background_ready = params_.fluoro && renderer_->background_ready();
    const bool render =
        have_snapshot_ && (fresh || view_changed || !key_frames_.empty() || background_ready || ct_arrived);
    std::string error;
    bool rendered = false;
    if (render) {
      try {
        // A new background, or a key frame asked for: the fluoroscopy now, pulse or not.
        rendered = render_tick(fresh, background_ready || ct_arrived || !key_frames_.empty());
        camera_changed = false;
      } catch (const std::exception& e) {
        error = e.what();
        // The pending key frames will not come: fail them, do not re-render for them.
        for (std::int64_t id : key_frames_) {
          try {
            if (params_.on_key_frame_failed) params_.on_key_frame_failed(id, error);
          } catch (...) {  // the sink's own failure: nothing more to tell it
          }
        }
        key_frames_.clear();
      }
    }
    const std::int64_t end = clock.now_ns();
    if (rendered || !error.empty()) render_ns_.add(end - start);
    std::lock_guard<std::mutex> lock(mutex_);
    ++stats_.ticks;
    if (late) ++stats_.late_ticks;
    if (fresh) ++stats_.snapshots_taken;
    if (rendered && error.empty()) ++stats_.frames_rendered;
    if (!rendered && error.empty()) ++stats_.frames_skipped;
    if (!error.empty()) {
      ++stats_.errors;
      stats_.last_error = error;
    }
    stats_.render = haptics::summarize(render_ns_);
    stats_.seconds = 1e-9 * static_cast<double>(end - loop_start);
  }
  if (ct_worker_.joinable()) ct_worker_.join();
  renderer_.reset();  // the GL context goes with the thread that made it
}

bool VisualThread::render_tick(bool fresh, bool fluoro_forced) {
  if (fresh) local_ = buffer_.read_buffer();  // capacity reused: no allocation after the first
  local_.carm.pixels_u = params_.width;
  local_.carm.pixels_v = params_.height;
  bool any = false;
  for (VisualView view : {VisualView::Fluoro, VisualView::View3d}) {
    if (view == VisualView::Fluoro ? !params_.fluoro : !params_.view3d) continue;
    const bool pulsed = view == VisualView::Fluoro && params_.fluoro_pulse_hz > 0.0;
    if (pulsed && have_fluoro_ && !fluoro_forced) {
      // Last-image hold: no new image before the next pulse, nor while the pedal is up
      // (the fluoroscopy time has not advanced since the last image).
      const bool pedal = local_.fluoro_time_s > last_pulse_fluoro_s_;
      const double period = 1.0 / params_.fluoro_pulse_hz;
      if (!pedal) {
        pedal_up_ = true;
        continue;
      }
      if (pedal_up_) {  // pressed again: the pulse train starts anew
        pedal_up_ = false;
        next_pulse_s_ = local_.time_s + period;
      } else {
        if (local_.time_s < next_pulse_s_) continue;
        next_pulse_s_ += period;  // a steady cadence (the first snapshot at or after each pulse time) …
        if (next_pulse_s_ <= local_.time_s) next_pulse_s_ = local_.time_s + period;  // … unless far behind
      }
    } else if (pulsed && !have_fluoro_) {
      next_pulse_s_ = local_.time_s + 1.0 / params_.fluoro_pulse_hz;
    }
    if (view == VisualView::Fluoro) {
      have_fluoro_ = true;
      last_pulse_fluoro_s_ = local_.fluoro_time_s;
    }
    any = true;
    auto frame = std::make_shared<const render::Frame>(
        view == VisualView::Fluoro ? renderer_->render_fluoro(local_, params_.fluoro_settings)
                                   : renderer_->render_3d(local_, camera_, params_.view3d_settings));
    const bool with_background = view == VisualView::Fluoro && renderer_->background_shown();
    if (!params_.png_dir.empty()) {
      const std::vector<std::uint8_t> png = render::encode_png(*frame);
      char name[64];
      std::snprintf(name, sizeof name, "/%s_%06d.png", visual_view_name(view), png_number_);
      write_file_atomic(params_.png_dir + name, std::string_view(reinterpret_cast<const char*>(png.data()), png.size()));
    }
    if (params_.on_key_frame)
      for (std::int64_t id : key_frames_) params_.on_key_frame(view, id, *frame);
    {
      std::lock_guard<std::mutex> lock(mutex_);  // the count and the frame it counts change together
      if (with_background) ++stats_.fluoro_frames_with_background;
      ++(view == VisualView::Fluoro ? stats_.fluoro_frames : stats_.view3d_frames);
      if (params_.keep_latest) {
        VisualLatest& info = latest_info_[static_cast<int>(view)];
        info.frame = frame;
        ++info.sequence;
        info.time_s = local_.time_s;
        info.feedback_force_n = local_.feedback_force_n;
        info.tip_grade = local_.tip_grade;
        info.fluoro_time_s = local_.fluoro_time_s;
        info.contrast_on = local_.contrast_on;
        latest_[static_cast<int>(view)] = std::move(frame);
      }
    }
  }
  key_frames_.clear();
  if (any) ++png_number_;
  return any;
}

}  // namespace endo::trainer
