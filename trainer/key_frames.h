// Key frames of a recorded session (issue 6 item 7): the synthetic
// fluoroscopy and the 3D view at the session's key moments, for the report.
//
// They are rendered after the session, from the recording: the recorded
// inputs are replayed through run_offline (RecordedInputController, the same
// per-step sequence as the session, so the same states bit for bit), and at
// each key moment the live state is drawn by an offscreen render::Renderer
// the way the visual thread draws it (fill_render_snapshot with the session's
// C-arm, fluoroscopy time, contrast and target). A headless run therefore gets
// key frames too, and `endotrainer report` makes them again from the
// database. The replayed sample at every key moment must equal the recorded
// one bit for bit (all fields; the feedback force is skipped for device
// sessions, whose force went through the device's force safety), else
// render_key_frames throws: a frame that is not the session's is never shown.
//
// Key moments (key_moments), each the first sample where it happens:
//   first wall contact      contact_count > 0
//   dangerous grade         the tip's grade is Dangerous or Outside (seed 0 eq. 4)
//   force above the limit   contact_force > MetricParams::max_force
//   suspected perforation   contact_force > perforation_force for perforation_dwell
//                           (the sample where the dwell is complete, as the event)
//   target reached          target_distance ≤ target_radius
// and the sample of the peak contact force (the first of equal maxima; only
// when > 0) and the last sample (end of the session). Moments at the same
// sample are merged (their captions joined with "; "); the list is in sample
// order.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "engine/render/render.h"
#include "trainer/metrics.h"
#include "trainer/recorder.h"
#include "trainer/report.h"
#include "trainer/scenario_model.h"

namespace endo::trainer {

struct KeyMoment {
  std::int64_t sample = 0;  // index into the session's samples (step n has index n)
  double time_s = 0.0;      // the sample's time
  std::string caption;      // "first wall contact", "peak contact force 0.17 N", …
};

// The key moments of a session's samples (see the header comment); empty for no samples.
std::vector<KeyMoment> key_moments(const std::vector<Sample>& samples, const MetricParams& params);

struct KeyFrameOptions {
  int width = 640;                 // both views, pixels (the live view's size)
  int height = 480;
  bool fluoro = true;
  bool view3d = true;
  double view3d_distance_m = 0.12;  // the 3D camera orbits the tip at this distance
  render::FluoroSettings fluoro_settings;  // background_async is forced off
  render::View3dSettings view3d_settings;
  render::ContextParams context;
  // The fluoroscopy's CT background (HU, lumen blood-filled; e.g.
  // scenario_background_ct). Empty: no background.
  std::function<anatomy::Volume()> background_ct;
  // Optional: called every 1000 replayed steps with (steps, steps to the last moment).
  std::function<void(std::int64_t, std::int64_t)> progress;
};

// Replays `recorded` (a session of sm's scenario, `target_index` its active
// target, `compare_feedback_force` false for device sessions) up to the last
// moment and renders each moment's enabled views, fluoroscopy first. The
// frames. captions are "<view>: <moment caption>" (the report adds the time).
// Throws endo::InputError for a moment outside the recording or a replayed
// sample that differs from the recorded one (naming the sample and the
// field), render::RenderError without EGL.
std::vector<KeyFrame> render_key_frames(const ScenarioModel& sm, const std::vector<Sample>& recorded,
                                        std::size_t target_index, bool compare_feedback_force,
                                        const std::vector<KeyMoment>& moments, const KeyFrameOptions& options);

}  // namespace endo::trainer
