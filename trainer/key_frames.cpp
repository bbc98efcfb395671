#include "trainer/key_frames.h"

#include <algorithm>
#include <cstdio>
#include <memory>

#include "engine/error.h"
#include "engine/state.h"
#include "trainer/offline.h"
#include "trainer/session.h"
#include "trainer/snapshot.h"

namespace endo::trainer {

namespace {

std::string format(const char* f, double a) {
  char buf[96];
  std::snprintf(buf, sizeof buf, f, a);
  return buf;
}

void add_moment(std::vector<KeyMoment>& moments, std::int64_t sample, double time_s, const std::string& caption) {
  for (KeyMoment& m : moments)
    if (m.sample == sample) {
      m.caption += "; " + caption;
      return;
    }
  moments.push_back({sample, time_s, caption});
}

}  // namespace

std::vector<KeyMoment> key_moments(const std::vector<Sample>& samples, const MetricParams& params) {
  std::vector<KeyMoment> moments;
  if (samples.empty()) return moments;
  // The first event of each kind, at its sample (events carry their sample's time).
  auto sample_at = [&samples](double time) {
    const auto it = std::lower_bound(samples.begin(), samples.end(), time,
                                     [](const Sample& s, double t) { return s.time < t; });
    return static_cast<std::int64_t>(it - samples.begin());
  };
  bool contact = false, dangerous = false, over = false, perforation = false, target = false;
  for (const Event& e : detect_events(samples, params)) {
    const std::int64_t i = sample_at(e.time);
    if (i >= static_cast<std::int64_t>(samples.size())) continue;
    if (e.kind == EventKind::ContactOnset && !contact) {
      contact = true;
      add_moment(moments, i, e.time, "first wall contact");
    } else if (e.kind == EventKind::GradeChange && !dangerous &&
               e.value >= static_cast<std::int32_t>(anatomy::Grade::Dangerous)) {
      dangerous = true;
      add_moment(moments, i, e.time, std::string("tip enters the ") + anatomy::grade_name(static_cast<anatomy::Grade>(e.value)) + " grade");
    } else if (e.kind == EventKind::ForceLimitExceeded && !over) {
      over = true;
      add_moment(moments, i, e.time, format("contact force above the limit (%.2f N)", e.magnitude));
    } else if (e.kind == EventKind::SuspectedPerforation && !perforation) {
      perforation = true;
      add_moment(moments, i, e.time, format("suspected perforation (%.2f N)", e.magnitude));
    } else if (e.kind == EventKind::TargetReached && !target) {
      target = true;
      add_moment(moments, i, e.time, "target reached");
    }
  }
  std::size_t peak = 0;
  for (std::size_t i = 1; i < samples.size(); ++i)
    if (samples[i].contact_force > samples[peak].contact_force) peak = i;
  if (samples[peak].contact_force > 0.0)
    add_moment(moments, static_cast<std::int64_t>(peak), samples[peak].time,
               format("peak contact force (%.3f N)", samples[peak].contact_force));
  add_moment(moments, static_cast<std::int64_t>(samples.size()) - 1, samples.back().time, "end of the session");
  std::sort(moments.begin(), moments.end(), [](const KeyMoment& a, const KeyMoment& b) { return a.sample < b.sample; });
  return moments;
}

std::vector<KeyFrame> render_key_frames(const ScenarioModel& sm, const std::vector<Sample>& recorded,
                                        std::size_t target_index, bool compare_feedback_force,
                                        const std::vector<KeyMoment>& moments, const KeyFrameOptions& options) {
  std::vector<KeyFrame> frames;
  if (moments.empty() || (!options.fluoro && !options.view3d)) return frames;
  if (!sm.model) throw InputError("key frames", "a ScenarioModel without a Model", "build_scenario_model's result");
  if (options.width < 16 || options.height < 16 || options.width > 8192 || options.height > 8192)
    throw InputError("key frames: image size", std::to_string(options.width) + " x " + std::to_string(options.height),
                     "16 … 8192 pixels a side");
  for (std::size_t k = 0; k < moments.size(); ++k) {
    const KeyMoment& m = moments[k];
    if (m.sample < 0 || m.sample >= static_cast<std::int64_t>(recorded.size()))
      throw InputError("key frames: moment '" + m.caption + "'", "sample " + std::to_string(m.sample),
                       "a sample of the recording (0 … " + std::to_string(recorded.size()) + ")");
    if (k > 0 && m.sample <= moments[k - 1].sample)
      throw InputError("key frames: moment '" + m.caption + "'", "out of order", "moments in increasing sample order");
  }
  const Model& model = *sm.model;

  anatomy::Volume ct;
  if (options.fluoro && options.background_ct) ct = options.background_ct();
  auto scene = std::make_shared<const render::Scene>(make_model_scene(model));
  render::Renderer renderer(scene, options.context);
  if (options.fluoro && !ct.voxels.empty()) renderer.set_ct(std::make_shared<const anatomy::Volume>(std::move(ct)));
  render::FluoroSettings fluoro_settings = options.fluoro_settings;
  fluoro_settings.background_async = false;

  render::RenderSnapshot snapshot;
  prepare_render_snapshot(model, snapshot);
  SnapshotExtras extras = session_snapshot_extras(sm, target_index);
  extras.carm.pixels_u = options.width;
  extras.carm.pixels_v = options.height;
  const double dt = model.params.dt;

  RecordedInputController controller(recorded);
  State state = make_state(model);
  OfflineOptions oo;
  oo.max_time_s = (static_cast<double>(moments.back().sample) + 1.5) * dt;
  oo.stop_when_finished = true;
  oo.sample = sample_context(sm, target_index);
  std::size_t next = 0;
  std::int64_t n = 0;
  oo.on_sample = [&](const Sample& replayed, const State& s, const Output& out) {
    // As VisualPublisher::publish: fluoroscopy time accumulates per step.
    if (replayed.fluoroscopy_on) extras.fluoro_time_s += dt;
    extras.contrast_on = replayed.contrast_flow > 0.0;
    const std::int64_t i = n++;
    if (options.progress && (i + 1) % 1000 == 0) options.progress(i + 1, moments.back().sample + 1);
    if (next >= moments.size() || i != moments[next].sample) return;
    const KeyMoment& m = moments[next++];
    Sample rep = replayed;
    if (!compare_feedback_force) rep.feedback_force = recorded[static_cast<std::size_t>(i)].feedback_force;
    const std::string diff = sample_difference(recorded[static_cast<std::size_t>(i)], rep);
    if (!diff.empty())
      throw InputError("key frames: sample " + std::to_string(i) + " (" + format("%.3f s", m.time_s) + ")",
                       "a replay that differs from the recording (" + diff + ")",
                       "the recorded session's inputs on the scenario it ran");
    fill_render_snapshot(model, s, out, extras, snapshot);
    if (options.fluoro) {
      KeyFrame f;
      f.time_s = replayed.time;
      f.caption = "fluoroscopy: " + m.caption;
      const render::Frame img = renderer.render_fluoro(snapshot, fluoro_settings);
      const std::vector<std::uint8_t> png = render::encode_png(img);
      f.png.assign(png.begin(), png.end());
      frames.push_back(std::move(f));
    }
    if (options.view3d) {
      render::OrbitCamera camera;
      camera.target = Eigen::Vector3d(replayed.tip_position[0], replayed.tip_position[1], replayed.tip_position[2]);
      camera.distance_m = options.view3d_distance_m;
      camera.width = options.width;
      camera.height = options.height;
      KeyFrame f;
      f.time_s = replayed.time;
      f.caption = "3D view: " + m.caption;
      const render::Frame img = renderer.render_3d(snapshot, camera, options.view3d_settings);
      const std::vector<std::uint8_t> png = render::encode_png(img);
      f.png.assign(png.begin(), png.end());
      frames.push_back(std::move(f));
    }
  };
  const OfflineRun run = run_offline(model, state, controller, oo);
  if (next < moments.size())
    throw InputError("key frames: moment '" + moments[next].caption + "'",
                     "a replay that ended after " + std::to_string(run.steps) + " steps",
                     "sample " + std::to_string(moments[next].sample) + " in the replay");
  return frames;
}

}  // namespace endo::trainer
