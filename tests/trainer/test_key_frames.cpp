// Key frames of a recorded session (trainer/key_frames.h, issue 6 item 7).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "engine/error.h"
#include "engine/render/render.h"
#include "haptics/scripted_device.h"
#include "test_session_model.h"
#include "trainer/key_frames.h"
#include "trainer/offline.h"
#include "trainer/session.h"
#include "trainer/snapshot.h"

namespace {

using namespace endo;
using namespace endo::trainer;
using session_testing::small_scenario_model;

// Samples every 0.125 s (exact in binary, so the perforation dwell adds up exactly).
std::vector<Sample> synthetic_session() {
  std::vector<Sample> s(100);
  for (int i = 0; i < 100; ++i) {
    Sample& x = s[static_cast<std::size_t>(i)];
    x.time = 0.125 * i;
    x.target_distance = 1.0;
    if (i >= 10) {
      x.contact_count = 1;
      x.contact_force = 0.1;
      x.grade = anatomy::Grade::Dangerous;  // together with the first contact
    }
    if (i >= 20) x.grade = anatomy::Grade::Warning;
    if (i >= 25) x.grade = anatomy::Grade::Outside;  // a later, worse grade is not a new moment
    if (i >= 30 && i < 35) x.contact_force = 1.5;   // above the 1 N limit
    if (i >= 40 && i < 50) x.contact_force = 2.5;   // above the 2 N perforation force
    if (i == 45) x.contact_force = 3.0;             // the peak
    if (i >= 60) x.target_distance = 0.005;         // within the 10 mm success radius
  }
  return s;
}

MetricParams synthetic_params() {
  MetricParams p;
  p.sample_period = 0.125;
  p.max_force = 1.0;
  p.perforation_force = 2.0;
  p.perforation_dwell = 0.5;  // 4 samples: complete at sample 43
  p.target_radius = 0.01;
  return p;
}

TEST(KeyMoments, FirstOfEachKindThePeakAndTheEndInSampleOrder) {
  const std::vector<KeyMoment> m = key_moments(synthetic_session(), synthetic_params());
  const std::vector<std::int64_t> want{10, 30, 43, 45, 60, 99};
  ASSERT_EQ(m.size(), want.size());
  for (std::size_t k = 0; k < m.size(); ++k) {
    EXPECT_EQ(m[k].sample, want[k]) << m[k].caption;
    EXPECT_EQ(m[k].time_s, 0.125 * static_cast<double>(want[k]));
  }
  // Two moments at one sample are merged.
  EXPECT_NE(m[0].caption.find("first wall contact"), std::string::npos) << m[0].caption;
  EXPECT_NE(m[0].caption.find("dangerous grade"), std::string::npos) << m[0].caption;
  EXPECT_NE(m[1].caption.find("above the limit (1.50 N)"), std::string::npos) << m[1].caption;
  EXPECT_NE(m[2].caption.find("suspected perforation (2.50 N)"), std::string::npos) << m[2].caption;
  EXPECT_NE(m[3].caption.find("peak contact force (3.000 N)"), std::string::npos) << m[3].caption;
  EXPECT_EQ(m[4].caption, "target reached");
  EXPECT_EQ(m[5].caption, "end of the session");
}

TEST(KeyMoments, NoContactMeansNoPeakAndNoSamplesNoMoments) {
  std::vector<Sample> s = synthetic_session();
  for (Sample& x : s) {
    x.contact_count = 0;
    x.contact_force = 0.0;
  }
  const std::vector<KeyMoment> m = key_moments(s, synthetic_params());
  ASSERT_EQ(m.size(), 3u);  // dangerous grade, target, end
  EXPECT_EQ(m[0].sample, 10);
  EXPECT_EQ(m[1].sample, 60);
  EXPECT_EQ(m[2].sample, 99);
  EXPECT_TRUE(key_moments({}, synthetic_params()).empty());
}

// 30 mm/s insertion into the small renal phantom, fluoroscopy on throughout,
// contrast over [1, 1.5) s.
constexpr const char* kScript = R"(# t_s insertion_mm rotation_deg buttons
0.0   0.0   0  1
1.0  30.0  45  3
1.5  45.0  90  1
2.5  75.0  90  1
)";

std::vector<Sample> scripted_session() {
  static const std::vector<Sample> samples = [] {
    const ScenarioModel& sm = small_scenario_model();
    ScriptController c(haptics::parse_script(kScript, haptics::DeviceKind::Coaxial2Dof, "test script"));
    State st = make_state(*sm.model);
    OfflineOptions o;
    o.sample = sample_context(sm, 0);
    return run_offline(*sm.model, st, c, o).samples;
  }();
  return samples;
}

KeyFrameOptions small_frames() {
  KeyFrameOptions o;
  o.width = 160;
  o.height = 120;
  return o;
}

TEST(KeyFrames, EachFrameIsTheRecordedSessionsStateAtItsMoment) {
  const ScenarioModel& sm = small_scenario_model();
  const std::vector<Sample> samples = scripted_session();
  const std::vector<KeyMoment> moments = key_moments(samples, session_metric_params(sm, 0));
  ASSERT_GE(moments.size(), 2u);  // at least the first contact and the end
  const KeyFrameOptions ko = small_frames();
  std::vector<KeyFrame> frames;
  try {
    frames = render_key_frames(sm, samples, 0, true, moments, ko);
  } catch (const render::RenderError& e) {
    GTEST_SKIP() << "no EGL: " << e.what();
  }
  ASSERT_EQ(frames.size(), 2 * moments.size());
  for (std::size_t k = 0; k < moments.size(); ++k) {
    EXPECT_EQ(frames[2 * k].time_s, moments[k].time_s);
    EXPECT_EQ(frames[2 * k].caption, "fluoroscopy: " + moments[k].caption);
    EXPECT_EQ(frames[2 * k + 1].caption, "3D view: " + moments[k].caption);
  }

  // The middle moment drawn independently: the script run again to its step,
  // the snapshot filled and rendered by a renderer of our own.
  const KeyMoment& m = moments[moments.size() / 2];
  ScriptController c(haptics::parse_script(kScript, haptics::DeviceKind::Coaxial2Dof, "test script"));
  State st = make_state(*sm.model);
  Output out;
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  SnapshotExtras extras = session_snapshot_extras(sm, 0);
  extras.carm.pixels_u = ko.width;
  extras.carm.pixels_v = ko.height;
  OfflineOptions o;
  o.sample = sample_context(sm, 0);
  o.max_time_s = (static_cast<double>(m.sample) + 1.5) * sm.model->params.dt;
  o.on_sample = [&](const Sample& x, const State&, const Output& y) {
    if (x.fluoroscopy_on) extras.fluoro_time_s += sm.model->params.dt;
    extras.contrast_on = x.contrast_flow > 0.0;
    out = y;
    tip = Eigen::Vector3d(x.tip_position[0], x.tip_position[1], x.tip_position[2]);
  };
  const OfflineRun run = run_offline(*sm.model, st, c, o);
  ASSERT_EQ(run.steps, m.sample + 1);
  render::RenderSnapshot snap;
  prepare_render_snapshot(*sm.model, snap);
  fill_render_snapshot(*sm.model, st, out, extras, snap);
  render::Renderer r(std::make_shared<const render::Scene>(make_model_scene(*sm.model)));
  const std::vector<std::uint8_t> fluoro = render::encode_png(r.render_fluoro(snap, ko.fluoro_settings));
  render::OrbitCamera cam;
  cam.target = tip;
  cam.distance_m = ko.view3d_distance_m;
  cam.width = ko.width;
  cam.height = ko.height;
  const std::vector<std::uint8_t> view = render::encode_png(r.render_3d(snap, cam, ko.view3d_settings));
  const std::size_t k = moments.size() / 2;
  EXPECT_TRUE(frames[2 * k].png == std::vector<unsigned char>(fluoro.begin(), fluoro.end())) << m.caption;
  EXPECT_TRUE(frames[2 * k + 1].png == std::vector<unsigned char>(view.begin(), view.end())) << m.caption;
  // And the moments differ: the first and the last fluoroscopy frames are not the same image.
  EXPECT_FALSE(frames.front().png == frames[frames.size() - 2].png);
}

TEST(KeyFrames, AReplayThatIsNotTheRecordingIsRefused) {
  const ScenarioModel& sm = small_scenario_model();
  std::vector<Sample> samples = scripted_session();
  const std::vector<KeyMoment> moments = key_moments(samples, session_metric_params(sm, 0));
  ASSERT_GE(moments.size(), 2u);
  const std::int64_t bad = moments[1].sample;
  samples[static_cast<std::size_t>(bad)].contact_force += 1e-6;  // not what the inputs give
  try {
    (void)render_key_frames(sm, samples, 0, true, moments, small_frames());
    ADD_FAILURE() << "a tampered recording was rendered";
  } catch (const render::RenderError& e) {
    GTEST_SKIP() << "no EGL: " << e.what();
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("sample " + std::to_string(bad)), std::string::npos) << what;
    EXPECT_NE(what.find("contact_force"), std::string::npos) << what;
  }
  // A moment past the recording names it, before anything is rendered.
  std::vector<KeyMoment> past = moments;
  past.back().sample = static_cast<std::int64_t>(samples.size());
  EXPECT_THROW((void)render_key_frames(sm, scripted_session(), 0, true, past, small_frames()), InputError);
}

}  // namespace
