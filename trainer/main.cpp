// The `endotrainer` command.
//
//   endotrainer bake --phantom renal|arch [options]      generate and bake a phantom
//   endotrainer bake --volume FILE --seed-mm X,Y,Z … --entry-mm X,Y,Z [options]
//   endotrainer bake --surface FILE --units mm --entry-mm X,Y,Z [options]
//   endotrainer run SCENARIO --autopilot | --script FILE | --udp PORT [options]
//   endotrainer replay DB [--session ID]
//   endotrainer score DB [--session ID]
//   endotrainer report DB [--session ID] [--out DIR]
//
// Exit codes: 0 success, 1 bad input (the message names the file/field), 2 usage,
// 3 completed but not passed, 4 interrupted or incomplete, 5 replay mismatch,
// 70 internal error.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <thread>

#include "engine/anatomy/bake.h"
#include "engine/error.h"
#include "engine/file_util.h"
#include "haptics/scripted_device.h"
#include "haptics/udp_device.h"
#include "trainer/autopilot.h"
#include "trainer/key_frames.h"
#include "trainer/live_view.h"
#include "trainer/library.h"
#include "trainer/recorder.h"
#include "trainer/report.h"
#include "trainer/scenario.h"
#include "trainer/scenario_model.h"
#include "trainer/session.h"
#include "trainer/snapshot.h"
#include "trainer/visual.h"

namespace {

using endo::InputError;
using namespace endo::anatomy;

constexpr const char* kBakeHelp = R"(usage: endotrainer bake SOURCE [options]

Bake the anatomy part of a Model: segmentation, surface, topology, tetrahedral
wall, centerline and grading; write inspection files that 3D Slicer and
ParaView open, and a summary.

SOURCE (one of):
  --scenario FILE             a scenario's anatomy and bake parameters (scenarios/*.yaml)
  --phantom renal|arch        the project's synthetic CTA phantom
  --volume FILE               a CT volume (.nrrd .nhdr .mha .mhd), with --seed-mm and --entry-mm
  --surface FILE              a lumen surface (.stl .obj .ply), with --units and --entry-mm

options:
  --seed-mm X,Y,Z             segmentation seed (LPS, mm); repeatable
  --window-hu LO,HI           segmentation intensity window (default 195,650)
  --entry-mm X,Y,Z            entry site (LPS, mm)
  --units mm|cm|m             unit of a surface file (default mm)
  --size NX,NY,NZ             phantom grid (default 512,512,400)
  --spacing-mm X,Y,Z          phantom spacing (default 0.683,0.683,0.7)
  --noise-hu SIGMA            phantom noise (default 15)
  --random-seed N             phantom noise seed (default 1)
  --smooth N                  Taubin iterations (default 10)
  --decimate N                decimate the lumen to N facets (default: off)
  --wall-fraction F           wall thickness / local radius (default 0.1)
  --wall-layers N             tetrahedral layers (default 1)
  --grading-mm WS,WD          seed 0 eq. 4 weights w_s, w_d in mm (default 1,1)
  --allow-self-intersections  accept a surface that touches itself (reported, not refused)
  --out DIR                   where inspection files and summary go (default out/bake)
  --cache DIR                 bake cache (default out/cache); --no-cache disables it
  --help                      this text
)";

constexpr const char* kHelp = R"(usage: endotrainer COMMAND [options]

commands:
  run         run a training session (autopilot, script or live UDP device), record, score and report it
  replay      re-run a recorded session from its inputs and check it bit for bit
  score       recompute, store and print the score of a recorded session
  report      write the JSON + HTML report of a recorded session
  bake        bake a vessel Model from a scenario, a phantom, a CT volume or a surface mesh
  library     generate the inputs the scenario library refers to (CT volumes under out/phantoms/)
  validate    check scenario files: every error with file:line:column, field, found, expected

Run 'endotrainer COMMAND --help' for a command's options.

exit codes: 0 success, 1 bad input (the message names the file, field or line),
2 usage, 3 completed but not passed, 4 interrupted or incomplete, 5 replay
mismatch, 70 internal error.
)";

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

enum ExitCode { kOk = 0, kBadInput = 1, kUsage = 2, kNotPassed = 3, kIncomplete = 4, kMismatch = 5, kInternal = 70 };

// ---------------------------------------------------------------------------
// Progress on stderr: a bar redrawn in place when stderr is a terminal, a
// plain line every few seconds otherwise (logs, CI).

bool stderr_is_tty() { return isatty(STDERR_FILENO) != 0; }

std::string bar(double fraction, int width = 28) {
  fraction = std::clamp(fraction, 0.0, 1.0);
  const int full = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(static_cast<std::size_t>(full), '#') + std::string(static_cast<std::size_t>(width - full), '.') + "]";
}

// The bake's stages: "[3/9] ######..... wall 2.41 s <detail>".
// The start of a session (build_scenario_model): a contact cache warning, and
// where the time went.
void print_model_start(const endo::trainer::ScenarioModel& sm) {
  if (!sm.model_cache.warning.empty()) std::fprintf(stderr, "warning: %s\n", sm.model_cache.warning.c_str());
  double total = 0.0, cpu = 0.0;
  std::string parts;
  for (const endo::ModelPhase& p : sm.phases) {
    total += p.seconds;
    cpu += p.cpu_seconds;
    char buf[128];
    std::snprintf(buf, sizeof buf, "%s%s %.2f s", parts.empty() ? "" : ", ", p.name.c_str(), p.seconds);
    parts += buf;
  }
  std::fprintf(stderr, "model start: %.2f s, %.2f s CPU (%s)\n", total, cpu, parts.c_str());
}

std::function<void(const BakeStage&, int, int, bool)> bake_progress_printer() {
  const bool tty = stderr_is_tty();
  return [tty](const BakeStage& stage, int index, int count, bool done) {
    const double f = static_cast<double>(index + (done ? 1 : 0)) / std::max(count, 1);
    if (!done) {
      if (tty) std::fprintf(stderr, "\rbake %s [%d/%d] %-16s ...", bar(f, 20).c_str(), index + 1, count, stage.name.c_str());
      else std::fprintf(stderr, "bake [%d/%d] %-16s\n", index + 1, count, stage.name.c_str());
    } else {
      if (tty) std::fprintf(stderr, "\r\033[Kbake %s [%d/%d] %-16s", bar(f, 20).c_str(), index + 1, count, stage.name.c_str());
      else std::fprintf(stderr, "bake [%d/%d] %-16s done", index + 1, count, stage.name.c_str());
      std::fprintf(stderr, " %7.2f s  %s\n", stage.seconds, stage.detail.c_str());
    }
  };
}

// A session's progress: simulated seconds of the limit and × real time.
// horizon_s: the expected length (a script's duration, else the time limit).
class SessionProgressPrinter {
 public:
  explicit SessionProgressPrinter(double horizon_s) : tty_(stderr_is_tty()), horizon_s_(horizon_s) {}
  void operator()(const endo::trainer::SessionProgress& p) {
    const double speed = p.wall_s > 0.0 ? p.sim_time_s / p.wall_s : 0.0;
    const double horizon = std::min(horizon_s_ > 0.0 ? horizon_s_ : p.max_time_s, p.max_time_s);
    if (tty_) {
      std::fprintf(stderr, "\r\033[Ksession %s %7.1f / %.1f s simulated  %5.1fx real time",
                   bar(horizon > 0 ? p.sim_time_s / horizon : 0.0).c_str(), p.sim_time_s, horizon, speed);
      drawn_ = true;
    } else if (p.wall_s >= next_line_s_) {
      std::fprintf(stderr, "session: %.1f / %.1f s simulated, %.1fx real time, %lld batches committed\n", p.sim_time_s,
                   horizon, speed, static_cast<long long>(p.committed_batches));
      next_line_s_ = p.wall_s + 5.0;
    }
  }
  void done() {
    if (drawn_) std::fputc('\n', stderr);
    drawn_ = false;
  }

 private:
  bool tty_;
  double horizon_s_;
  bool drawn_ = false;
  double next_line_s_ = 0.0;
};

// SIGINT / SIGTERM end a session cleanly (status incomplete); a second one
// kills the process (SA_RESETHAND).
std::atomic<int> g_stop_signal{0};
extern "C" void on_stop_signal(int signal) { g_stop_signal.store(signal); }
void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESETHAND;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

std::vector<double> parse_numbers(const std::string& option, const std::string& text, size_t count) {
  std::vector<double> values;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(v))
      throw UsageError(option + ": '" + text + "' is not a list of " + std::to_string(count) + " numbers");
    values.push_back(v);
  }
  if (values.size() != count)
    throw UsageError(option + ": '" + text + "' has " + std::to_string(values.size()) + " numbers, expected " +
                     std::to_string(count));
  return values;
}

Eigen::Vector3d parse_point_mm(const std::string& option, const std::string& text) {
  const auto v = parse_numbers(option, text, 3);
  return Eigen::Vector3d(v[0], v[1], v[2]) * 1e-3;
}

int parse_int(const std::string& option, const std::string& text, int lo) {
  const auto v = parse_numbers(option, text, 1)[0];
  if (v != std::floor(v) || v < lo || v > static_cast<double>(std::numeric_limits<int>::max()))
    throw UsageError(option + ": expected an integer from " + std::to_string(lo) + " to " +
                     std::to_string(std::numeric_limits<int>::max()));
  return static_cast<int>(v);
}

std::string mm(const Eigen::Vector3d& p) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.2f, %.2f, %.2f)", p.x() * 1e3, p.y() * 1e3, p.z() * 1e3);
  return buf;
}

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\', out += c;
    else if (c == '\n') out += "\\n";
    else if (static_cast<unsigned char>(c) < 0x20) out += ' ';
    else out += c;
  }
  return out;
}

constexpr const char* kValidateHelp = R"(usage: endotrainer validate FILE [FILE ...]

Check scenario files against the format of scenarios/README.md. Prints every
problem as file:line:column: field: found; expected ...  Writes nothing.
Exit code 0 when every file is valid, 1 otherwise.
)";

int validate_command(const std::vector<std::string>& args) {
  if (args.empty()) throw UsageError("validate: no file given (see endotrainer validate --help)");
  int bad = 0;
  for (const std::string& path : args) {
    if (path == "--help" || path == "-h") {
      std::fputs(kValidateHelp, stdout);
      return 0;
    }
    const auto diagnostics = endo::trainer::validate_scenario_file(path);
    for (const auto& d : diagnostics) std::fprintf(stderr, "%s\n", d.message().c_str());
    std::printf("%s: %s\n", path.c_str(),
                diagnostics.empty() ? "valid" : (std::to_string(diagnostics.size()) + " problem(s)").c_str());
    if (!diagnostics.empty()) ++bad;
  }
  return bad == 0 ? 0 : 1;
}

int bake_command(const std::vector<std::string>& args) {
  AnatomySource source;
  BakeParams params;
  params.grading = {1e-3, 1e-3};
  std::string out_dir = "out/bake";
  std::string cache_dir = "out/cache";
  bool have_source = false;
  double units = 1e-3;

  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      return args[++i];
    };
    if (a == "--help" || a == "-h") {
      std::fputs(kBakeHelp, stdout);
      return 0;
    } else if (a == "--scenario") {
      const endo::trainer::Scenario scenario = endo::trainer::load_scenario(value());
      source = scenario.anatomy;
      params = scenario.bake;
      units = source.surface_metres_per_unit;
      have_source = true;
    } else if (a == "--phantom") {
      const std::string& k = value();
      if (k == "renal") source.phantom.kind = PhantomKind::Renal;
      else if (k == "arch") source.phantom.kind = PhantomKind::AorticArch;
      else throw UsageError("--phantom: '" + k + "' is not a phantom; expected renal or arch");
      source.kind = AnatomySourceKind::Phantom;
      have_source = true;
    } else if (a == "--volume") {
      source.kind = AnatomySourceKind::Volume;
      source.path = value();
      have_source = true;
    } else if (a == "--surface") {
      source.kind = AnatomySourceKind::Surface;
      source.path = value();
      have_source = true;
    } else if (a == "--seed-mm") {
      source.seeds.push_back(parse_point_mm(a, value()));
    } else if (a == "--window-hu") {
      const auto w = parse_numbers(a, value(), 2);
      source.window_lower_hu = w[0];
      source.window_upper_hu = w[1];
    } else if (a == "--entry-mm") {
      source.entry_point = parse_point_mm(a, value());
    } else if (a == "--units") {
      const std::string& u = value();
      if (u == "mm") units = 1e-3;
      else if (u == "cm") units = 1e-2;
      else if (u == "m") units = 1.0;
      else throw UsageError("--units: '" + u + "'; expected mm, cm or m");
    } else if (a == "--size") {
      const auto s = parse_numbers(a, value(), 3);
      for (int k = 0; k < 3; ++k) source.phantom.size[static_cast<size_t>(k)] = static_cast<int>(s[static_cast<size_t>(k)]);
    } else if (a == "--spacing-mm") {
      source.phantom.spacing = parse_point_mm(a, value());
    } else if (a == "--noise-hu") {
      source.phantom.noise_sigma_hu = parse_numbers(a, value(), 1)[0];
    } else if (a == "--random-seed") {
      source.phantom.seed = static_cast<std::uint64_t>(parse_int(a, value(), 0));
    } else if (a == "--smooth") {
      params.smoothing_iterations = parse_int(a, value(), 0);
    } else if (a == "--decimate") {
      params.decimate_to_facets = parse_int(a, value(), 4);
    } else if (a == "--wall-fraction") {
      params.wall_thickness_fraction = parse_numbers(a, value(), 1)[0];
    } else if (a == "--wall-layers") {
      params.wall.layers = parse_int(a, value(), 1);
    } else if (a == "--grading-mm") {
      const auto w = parse_numbers(a, value(), 2);
      params.grading = {w[0] * 1e-3, w[1] * 1e-3};
    } else if (a == "--allow-self-intersections") {
      params.repair.allow_self_intersections = true;
    } else if (a == "--out") {
      out_dir = value();
    } else if (a == "--cache") {
      cache_dir = value();
    } else if (a == "--no-cache") {
      cache_dir.clear();
    } else {
      throw UsageError("unknown option '" + a + "' (see endotrainer bake --help)");
    }
  }
  if (!have_source) throw UsageError("no source: give --phantom, --volume or --surface (see endotrainer bake --help)");
  source.surface_metres_per_unit = units;

  BakeOptions options;
  options.cache_dir = cache_dir;
  options.progress = bake_progress_printer();

  const auto t0 = std::chrono::steady_clock::now();
  BakeResult result = bake_anatomy(source, params, options);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::vector<std::string> files = write_inspection_files(result, out_dir);
  const AnatomyModel& m = *result.model;

  std::ostringstream summary;
  summary << "endotrainer bake: " << m.source_name << (result.from_cache ? " (from cache)" : "") << '\n';
  summary << m.report;
  char line[256];
  std::snprintf(line, sizeof line, "lumen: %zu facets, %zu vertices, area %.1f cm^2, volume %.2f ml\n",
                m.lumen.facets.size(), m.lumen.vertices.size(), surface_area(m.lumen) * 1e4,
                enclosed_volume(m.lumen) * 1e6);
  summary << line;
  std::snprintf(line, sizeof line, "wall: %zu tets, %zu springs, %d layer(s)\n", m.wall.tets.size(),
                m.wall.springs.size(), m.wall.layers);
  summary << line;
  summary << "entry: " << mm(m.entry_point) << " mm\n";
  summary << "centerline branches:\n";
  for (size_t b = 0; b < m.centerline.branches.size(); ++b) {
    const auto& br = m.centerline.branches[b];
    if (br.points.empty()) continue;
    double rmin = 1e9, rmax = 0, kmax = 0;
    for (const auto& p : br.points) {
      rmin = std::min(rmin, p.radius);
      rmax = std::max(rmax, p.radius);
      kmax = std::max(kmax, p.curvature);
    }
    std::snprintf(line, sizeof line,
                  "  %2zu %-22s parent %2d  length %6.1f mm  radius %5.2f-%5.2f mm  max curvature %.3f /mm\n", b,
                  br.name.empty() ? "-" : br.name.c_str(), br.parent, br.points.back().arclength * 1e3, rmin * 1e3,
                  rmax * 1e3, kmax * 1e-3);
    summary << line;
  }
  for (const auto& [name, p] : m.targets) summary << "target " << name << ": " << mm(p) << " mm\n";
  std::snprintf(line, sizeof line, "total %.2f s%s\n", seconds, result.from_cache ? " (loaded from cache)" : "");
  summary << line;
  if (!result.cache_path.empty()) summary << "cache: " << result.cache_path << '\n';
  summary << "files:\n";
  for (const auto& f : files) summary << "  " << f << '\n';

  std::ostringstream json;
  json << "{\n  \"source\": \"" << json_escape(m.source_name) << "\",\n  \"from_cache\": "
       << (result.from_cache ? "true" : "false") << ",\n  \"seconds\": " << seconds << ",\n  \"lumen_facets\": "
       << m.lumen.facets.size() << ",\n  \"lumen_vertices\": " << m.lumen.vertices.size()
       << ",\n  \"wall_tets\": " << m.wall.tets.size() << ",\n  \"wall_springs\": " << m.wall.springs.size()
       << ",\n  \"centerline_branches\": " << m.centerline.branches.size() << ",\n  \"stages\": [";
  for (size_t s = 0; s < result.stages.size(); ++s)
    json << (s ? ", " : "") << "{\"name\": \"" << json_escape(result.stages[s].name)
         << "\", \"seconds\": " << result.stages[s].seconds << ", \"detail\": \"" << json_escape(result.stages[s].detail)
         << "\"}";
  json << "]\n}\n";

  const std::string summary_path = (std::filesystem::path(out_dir) / "summary.txt").string();
  endo::write_file_atomic(summary_path, summary.str());
  endo::write_file_atomic((std::filesystem::path(out_dir) / "summary.json").string(), json.str());
  std::fputs(summary.str().c_str(), stdout);
  std::printf("summary: %s\n", summary_path.c_str());
  return 0;
}


// ---------------------------------------------------------------------------
// run, replay, score

using endo::trainer::SessionDatabase;
using endo::trainer::SessionInfo;

constexpr const char* kRunHelp = R"(usage: endotrainer run SCENARIO INPUT [options]

Run one training session on a scenario: bake (or load from the cache) its
anatomy, build the guidewire Model, step it at 1 kHz from the input, record
every step to the session database, print the metrics and the score against
the scenario's rubric, and write the session report (JSON + HTML).

INPUT (one of):
  --autopilot            the autopilot (trainer/autopilot.h): advances along the centerline
                         path to the active target, turns the tip into each branch, holds
  --script FILE          a coaxial device script (t_s insertion_mm rotation_deg [buttons];
                         buttons bit 0 = fluoroscopy pedal, bit 1 = contrast injector)
  --udp PORT             a live device over UDP (docs/udp-device-protocol.md), force
                         feedback through force safety; real time only
options:
  --realtime             step on the 1 kHz real-time loop (default for --udp)
  --fast                 step as fast as possible, headless (default for --autopilot, --script)
  --db FILE              session database (default out/sessions.sqlite; its folder is created)
  --out DIR              where the report goes (report.json, report.html; default out/report)
  --trainee NAME         record the session under this trainee
  --max-time-s S         stop after S simulated seconds (default: the scenario's limits.time_s)
  --target N             the active target, 0-based (default 0)
  --bind ADDR            --udp: address to listen on (default 127.0.0.1)
  --render               run the visual thread during the session (EGL headless, 30 Hz):
                         the 3D view every tick, the synthetic fluoroscopy pulsed at the
                         scenario's imaging.fluoroscopy_frame_rate_fps while the pedal is
                         pressed (the last image held between pulses and after)
  --frames DIR           --render: also write every rendered frame as PNG into DIR
  --serve PORT           --render: show both views live over HTTP on PORT (0: any free
                         port; the URL is printed): http://ADDR:PORT/ is a page with the
                         two views and the live numbers; /fluoro.mjpg, /view3d.mjpg
                         are MJPEG streams, /fluoro.jpg, /view3d.jpg the latest frames
  --serve-bind ADDR      --serve: address to listen on (default 127.0.0.1; 0.0.0.0 for
                         every interface: anyone who can reach it sees the session)
  --no-render            no visual thread (the default)
  --no-key-frames        no key frames in the report (by default the session is replayed
                         after it ends and both views are rendered at its key moments:
                         first wall contact, dangerous grade, force limit, suspected
                         perforation, target reached, peak contact force, the end)
  --cache DIR            bake and contact cache: anatomy-*.bin, contact-*.bin (default
                         out/cache); --no-cache disables it
  --help                 this text

The session ends when the autopilot has held the target (or given up), when the
script has run out, at the time limit, when a live device's tip has stayed at
the target for 1 s, or on SIGINT/SIGTERM (Ctrl-C):
the session is then finished cleanly and recorded as incomplete.

exit codes: 0 completed and passed, 1 bad input, 2 usage, 3 completed but not
passed, 4 interrupted, incomplete or failed (e.g. the recorder fell behind).
)";

constexpr const char* kReplayHelp = R"(usage: endotrainer replay DB [--session ID] [options]

Re-run a recorded session from its recorded inputs (insertion, rotation,
fluoroscopy, contrast of every step) on the same scenario, and check that
every recorded sample equals the replayed one bit for bit (all fields), that
the final state digest matches and that the stored metrics are reproduced
exactly. The scenario file must be the one the session ran (its FNV-1a digest
is stored). Sessions from a live device record the force after force safety,
which depends on wall-clock timing: that one field is not compared for them.

options:
  --session ID           the session (default: the last one in DB)
  --scenario FILE        the scenario file (default: the path stored with the session)
  --cache DIR            bake and contact cache: anatomy-*.bin, contact-*.bin (default
                         out/cache); --no-cache disables it
  --help                 this text

exit codes: 0 identical, 1 bad input (no such session, changed scenario), 2 usage,
5 mismatch.
)";

constexpr const char* kReportHelp = R"(usage: endotrainer report DB [--session ID] [options]

Write the report of a recorded session: DIR/report.json (versioned, SI units)
and DIR/report.html (one self-contained page: score breakdown, force, grade
and insertion plots, the tip path over the vessel, events). The metrics and
the score are recomputed from the recorded samples; the events are the stored
ones (derived again from the samples when none were stored, e.g. for a session
whose process was killed). The scenario's Model is loaded from the bake and
contact caches (built when absent) for the vessel drawn under the tip path and
for the key frames: the session is replayed from its recorded inputs and the
fluoroscopy and the 3D view are rendered at its key moments (first wall
contact, dangerous grade, force limit, suspected perforation, target reached,
peak contact force, the end), each replayed sample checked bit for bit against
the recorded one. Without EGL the report has no key frames.

options:
  --session ID           the session (default: the last one in DB)
  --out DIR              where the report goes (default out/report)
  --scenario FILE        the scenario file (default: the path stored with the session);
                         it must be the file the session ran (same digest)
  --cache DIR            bake cache (default out/cache); --no-cache disables it
  --no-key-frames        no key frames (no replay, no rendering)
  --help                 this text

exit codes: 0 written, 1 bad input, 2 usage.
)";

constexpr const char* kScoreHelp = R"(usage: endotrainer score DB [--session ID] [options]

Recompute the metrics of a recorded session from its samples, score them
against the scenario's rubric, store both with the session (replacing what was
stored) and print the score table. Works on incomplete sessions too (e.g. one
whose process was killed: its committed samples are scored).

options:
  --session ID           the session (default: the last one in DB)
  --scenario FILE        the scenario file (default: the path stored with the session);
                         it must be the file the session ran (same digest)
  --help                 this text

exit codes: 0 passed, 1 bad input, 2 usage, 3 not passed.
)";

std::int64_t parse_session_id(const std::string& option, const std::string& text) {
  return parse_int(option, text, 1);
}

SessionInfo pick_session(SessionDatabase& db, std::int64_t id) {
  if (id > 0) return db.session(id);
  const auto all = db.sessions();
  if (all.empty()) throw InputError(db.path(), "no recorded session", "a database with at least one session");
  return all.back();
}

endo::trainer::Scenario scenario_of(const SessionInfo& info, const std::string& override_path) {
  const std::string path = override_path.empty() ? info.scenario_path : override_path;
  if (path.empty())
    throw InputError("session " + std::to_string(info.id), "no scenario path stored (a schema-1 recording)",
                     "--scenario FILE naming the scenario it ran");
  endo::trainer::Scenario scenario = endo::trainer::load_scenario(path);
  endo::trainer::check_replay_scenario(scenario, info);
  return scenario;
}

std::string value_text(double si, double to_si) {
  if (std::isnan(si)) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", si / to_si);
  return buf;
}

void print_score(const endo::trainer::Score& score) {
  using namespace endo::trainer;
  std::printf("%-26s %10s %10s %-6s %6s %-10s %-4s %-4s %6s\n", "metric", "value", "threshold", "better", "weight",
              "group", "req", "pass", "score");
  for (const ItemScore& it : score.items) {
    const MetricInfo* mi = find_metric(it.metric);
    const double to_si = mi ? mi->to_si : 1.0;
    std::printf("%-26s %10s %10s %-6s %6.3g %-10s %-4s %-4s %6.1f\n", it.metric.c_str(), value_text(it.value, to_si).c_str(),
                value_text(it.threshold, to_si).c_str(), direction_name(it.direction), it.weight,
                metric_group_name(it.group), it.required ? "yes" : "no", it.passed ? "yes" : "NO", it.score);
  }
  std::printf("efficiency %.1f  safety %.1f  overall %.1f  %s\n", score.efficiency, score.safety, score.overall,
              score.passed ? "PASSED" : "NOT PASSED");
}

void print_metrics(const endo::trainer::Metrics& m) {
  for (const auto& mi : endo::trainer::metric_catalogue())
    std::printf("  %-26s %s\n", mi.name, value_text(m.*(mi.member), mi.to_si).c_str());
}

// <out>/run_timing.json: how the run kept time (real-time factor, the 1 kHz
// loop's overruns and late steps in realtime mode, the visual thread's frames
// and fps with --render). Written atomically next to the report.
std::string write_run_timing(const std::string& out_dir, const endo::trainer::SessionResult& r,
                             endo::trainer::SessionMode mode, const endo::trainer::VisualStats* visual) {
  char buf[1024];
  const double factor = r.wall_s > 0 ? r.sim_time_s / r.wall_s : 0.0;
  std::snprintf(buf, sizeof buf,
                "{\n  \"mode\": \"%s\",\n  \"steps\": %lld,\n  \"sim_time_s\": %.6f,\n  \"wall_s\": %.6f,\n"
                "  \"real_time_factor\": %.4f,\n  \"haptic_loop\": {\"overruns\": %llu, \"late_steps\": %llu, "
                "\"skipped_periods\": %llu, \"period_error_us_p99\": %.1f, \"period_error_us_max\": %.1f, "
                "\"step_us_p50\": %.1f, \"step_us_p99\": %.1f},\n",
                endo::trainer::session_mode_name(mode), static_cast<long long>(r.steps), r.sim_time_s, r.wall_s, factor,
                static_cast<unsigned long long>(r.loop.overruns), static_cast<unsigned long long>(r.loop.late),
                static_cast<unsigned long long>(r.loop.skipped_periods), 1e-3 * r.loop.period_error.p99_ns,
                1e-3 * r.loop.period_error.max_ns, 1e-3 * r.loop.compute.p50_ns, 1e-3 * r.loop.compute.p99_ns);
  const std::string text =
      buf + std::string("  \"render\": ") + (visual ? endo::trainer::visual_stats_json(*visual) : "null") + "\n}\n";
  const std::string path = (std::filesystem::path(out_dir) / "run_timing.json").string();
  endo::write_file_atomic(path, text);
  return path;
}

// Progress of a replay (called every 1000 steps with done and total): a bar on
// a terminal, else a line every 5 s.
std::function<void(std::int64_t, std::int64_t)> replay_progress_printer(const std::string& label) {
  return [label, t0 = std::chrono::steady_clock::now(), tty = stderr_is_tty(), next_line = 5.0](
             std::int64_t done, std::int64_t total) mutable {
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double f = total > 0 ? static_cast<double>(done) / static_cast<double>(total) : 1.0;
    if (tty) {
      std::fprintf(stderr, "\r\033[K%s %s %lld / %lld steps", label.c_str(), bar(f).c_str(), static_cast<long long>(done),
                   static_cast<long long>(total));
      if (done + 1000 > total) std::fputc('\n', stderr);
    } else if (elapsed >= next_line) {
      std::fprintf(stderr, "%s: %lld / %lld steps\n", label.c_str(), static_cast<long long>(done), static_cast<long long>(total));
      next_line = elapsed + 5.0;
    }
  };
}

// The report's key frames (trainer/key_frames.h): the session replayed from
// its recorded inputs on sm and both views rendered at its key moments. No EGL
// or a replay that is not the session's: no key frames, and a line saying why.
std::vector<endo::trainer::KeyFrame> session_key_frames(const endo::trainer::ScenarioModel& sm,
                                                        const std::vector<endo::trainer::Sample>& samples,
                                                        std::size_t target, bool device_session) {
  using namespace endo::trainer;
  const std::vector<KeyMoment> moments = key_moments(samples, session_metric_params(sm, target));
  if (moments.empty()) return {};
  KeyFrameOptions ko;
  ko.progress = replay_progress_printer("key frames: replay");
  if (sm.scenario.anatomy.kind != endo::anatomy::AnatomySourceKind::Surface)
    ko.background_ct = [&sm] { return scenario_background_ct(sm.scenario.anatomy, 40.0); };
  const auto t0 = std::chrono::steady_clock::now();
  try {
    std::vector<KeyFrame> frames = render_key_frames(sm, samples, target, !device_session, moments, ko);
    std::fprintf(stderr, "key frames: %zu moments, %zu frames (replayed to %.3f s) in %.2f s\n", moments.size(),
                 frames.size(), moments.back().time_s,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    return frames;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "key frames: none (%s)\n", e.what());
    return {};
  }
}

int run_command(const std::vector<std::string>& args) {
  using namespace endo::trainer;
  std::string scenario_path, script_path, db_path = "out/sessions.sqlite", trainee, cache_dir = "out/cache";
  std::string bind = "127.0.0.1", out_dir = "out/report";
  int udp_port = -1;
  bool autopilot = false;
  std::optional<bool> realtime;
  double max_time = 0.0;
  int target = 0;
  bool with_render = false;
  bool with_key_frames = true;
  std::string frames_dir;
  int serve_port = -1;
  std::optional<std::string> serve_bind;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      return args[++i];
    };
    if (a == "--help" || a == "-h") {
      std::fputs(kRunHelp, stdout);
      return kOk;
    } else if (a == "--autopilot") {
      autopilot = true;
    } else if (a == "--script") {
      script_path = value();
    } else if (a == "--udp") {
      udp_port = parse_int(a, value(), 1);
      if (udp_port > 65535) throw UsageError("--udp: a port from 1 to 65535");
    } else if (a == "--bind") {
      bind = value();
    } else if (a == "--realtime") {
      realtime = true;
    } else if (a == "--fast") {
      realtime = false;
    } else if (a == "--db") {
      db_path = value();
    } else if (a == "--trainee") {
      trainee = value();
    } else if (a == "--out") {
      out_dir = value();
    } else if (a == "--max-time-s") {
      max_time = parse_numbers(a, value(), 1)[0];
      if (!(max_time > 0.0)) throw UsageError("--max-time-s: expected a time > 0");
    } else if (a == "--target") {
      target = parse_int(a, value(), 0);
    } else if (a == "--render") {
      with_render = true;
    } else if (a == "--frames") {
      frames_dir = value();
    } else if (a == "--serve") {
      try {
        serve_port = parse_live_view_port(a, value());
      } catch (const InputError& e) {
        throw UsageError(e.what());
      }
    } else if (a == "--serve-bind") {
      serve_bind = value();
      try {
        check_live_view_address(a, *serve_bind);
      } catch (const InputError& e) {
        throw UsageError(e.what());
      }
    } else if (a == "--no-render") {
      with_render = false;
    } else if (a == "--no-key-frames") {
      with_key_frames = false;
    } else if (a == "--cache") {
      cache_dir = value();
    } else if (a == "--no-cache") {
      cache_dir.clear();
    } else if (!a.empty() && a[0] == '-') {
      throw UsageError("unknown option '" + a + "' (see endotrainer run --help)");
    } else if (scenario_path.empty()) {
      scenario_path = a;
    } else {
      throw UsageError("run: more than one scenario ('" + scenario_path + "', '" + a + "')");
    }
  }
  if (scenario_path.empty()) throw UsageError("run: no scenario file (see endotrainer run --help)");
  if (static_cast<int>(autopilot) + static_cast<int>(!script_path.empty()) + static_cast<int>(udp_port >= 0) != 1)
    throw UsageError("run: give exactly one input: --autopilot, --script FILE or --udp PORT");
  if (udp_port >= 0 && realtime == false) throw UsageError("run: --udp is a live device: it runs in real time (drop --fast)");
  if (!frames_dir.empty() && !with_render) throw UsageError("run: --frames needs --render");
  if (serve_port >= 0 && !with_render) throw UsageError("run: --serve needs --render (it shows the rendered views)");
  if (serve_bind && serve_port < 0) throw UsageError("run: --serve-bind needs --serve PORT");
  const bool rt = realtime.value_or(udp_port >= 0);

  const Scenario scenario = load_scenario(scenario_path);
  // Inputs are checked before the bake (which can take a while).
  std::unique_ptr<ScriptController> script;
  if (!script_path.empty()) script = std::make_unique<ScriptController>(endo::haptics::load_script(script_path, endo::haptics::DeviceKind::Coaxial2Dof));
  if (!scenario.targets.empty() && static_cast<std::size_t>(target) >= scenario.targets.size())
    throw UsageError("--target: " + std::to_string(target) + " but the scenario has " + std::to_string(scenario.targets.size()) + " target(s)");
  const std::filesystem::path db_dir = std::filesystem::path(db_path).parent_path();
  if (!db_dir.empty()) std::filesystem::create_directories(db_dir);
  SessionDatabase db(db_path);

  ScenarioModelOptions mo;
  mo.cache_dir = cache_dir;
  mo.bake_progress = bake_progress_printer();
  std::fprintf(stderr, "run: %s (%s)\n", scenario.id.c_str(), scenario.path.c_str());
  const ScenarioModel sm = build_scenario_model(scenario, mo);
  std::fprintf(stderr, "model: %d rod nodes, working length %.0f mm, %zu lumen facets, %zu wall tets%s\n",
               sm.model->params.rod_nodes, sm.working_length * 1e3, sm.bake.model->lumen.facets.size(),
               sm.bake.model->wall.tets.size(),
               sm.bake.from_cache ? (sm.model_cache.from_cache ? " (anatomy and contact from cache)" : " (anatomy from cache)")
                                  : "");
  print_model_start(sm);

  std::unique_ptr<Autopilot> pilot;
  if (autopilot) pilot = std::make_unique<Autopilot>(*sm.model, sm.scenario, static_cast<std::size_t>(target));
  std::unique_ptr<endo::haptics::UdpDevice> udp;
  SessionConfig cfg;
  cfg.mode = rt ? SessionMode::Realtime : SessionMode::Fast;
  cfg.db = &db;
  if (!trainee.empty()) cfg.trainee_id = db.trainee(trainee);
  cfg.max_time_s = max_time;
  cfg.target_index = static_cast<std::size_t>(target);
  cfg.stop_signal = &g_stop_signal;
  cfg.keep_samples = false;  // the database holds the stream; the report reads it from there
  if (pilot) {
    cfg.controller = pilot.get();
    cfg.input_detail = "autopilot";
  } else if (script) {
    cfg.controller = script.get();
    cfg.input_detail = script_path;
  } else {
    endo::haptics::UdpDeviceConfig uc;
    uc.bind_address = bind;
    uc.port = static_cast<std::uint16_t>(udp_port);
    udp = std::make_unique<endo::haptics::UdpDevice>(endo::haptics::coaxial_device_spec(), uc);
    cfg.device = udp.get();
    cfg.input_detail = "udp " + bind + ":" + std::to_string(udp_port);
  }
  // The visual thread (optional): it renders the latest published snapshot
  // at its own rate; no EGL means no video, not a failed session.
  std::unique_ptr<VisualThread> visual;
  std::unique_ptr<VisualPublisher> publisher;
  std::unique_ptr<VisualFrameSource> live_source;  // --serve: the live view of the visual thread's frames
  std::unique_ptr<LiveViewServer> live_view;
  if (with_render) {
    if (!frames_dir.empty()) std::filesystem::create_directories(frames_dir);
    endo::render::RenderSnapshot prototype;
    prepare_render_snapshot(*sm.model, prototype);
    VisualParams vp;
    vp.width = 640;
    vp.height = 480;
    // Pulsed fluoroscopy at the scenario's rate, the last image held between pulses.
    vp.fluoro_pulse_hz = scenario.imaging.fluoroscopy_frame_rate;
    vp.cpu = 0;  // off the haptic loop's CPU (LoopConfig::cpu = 1)
    vp.png_dir = frames_dir;
    // The fluoroscopy's CT background, built on the visual thread's worker
    // (the bake cache keeps no volume): the frames show it once it is ready.
    // A Surface source has no CT: no worker, and run_timing.json says not loaded.
    if (scenario.anatomy.kind != endo::anatomy::AnatomySourceKind::Surface)
      vp.background_ct = [source = scenario.anatomy](const std::atomic<bool>& cancelled) {
        return scenario_background_ct(source, 40.0, &cancelled);
      };
    const auto scene_t0 = std::chrono::steady_clock::now();
    auto scene = std::make_shared<const endo::render::Scene>(make_model_scene(*sm.model));
    std::fprintf(stderr, "render: scene built in %.2f s (3D levels of detail: %zu and %zu facets)\n",
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - scene_t0).count(),
                 scene->lumen_lod.facets.size(), scene->lumen_lod_far.facets.size());
    visual = std::make_unique<VisualThread>(std::move(scene), prototype, vp);
    if (visual->start()) {
      publisher = std::make_unique<VisualPublisher>(*visual, sm, static_cast<std::size_t>(target));
      cfg.publisher = publisher.get();
      std::fprintf(stderr, "render: visual thread on %s\n", visual->gl_renderer().c_str());
      if (serve_port >= 0) {
        live_source = std::make_unique<VisualFrameSource>(*visual);
        LiveViewParams lp;
        lp.bind_address = serve_bind.value_or("127.0.0.1");
        lp.port = serve_port;
        live_view = std::make_unique<LiveViewServer>(*live_source, lp);
        live_view->start();
        std::fprintf(stderr, "live view: %s (MJPEG: %sfluoro.mjpg, %sview3d.mjpg)\n", live_view->url().c_str(),
                     live_view->url().c_str(), live_view->url().c_str());
      }
    } else {
      std::fprintf(stderr, "render: no visual thread (%s); the session runs without video%s\n", visual->error().c_str(),
                   serve_port >= 0 ? " and without the live view" : "");
      visual.reset();
    }
  }
  SessionProgressPrinter printer(script ? script->duration_s() : 0.0);
  cfg.on_progress = [&printer](const SessionProgress& p) { printer(p); };
  install_stop_handlers();
  std::fprintf(stderr, "session: %s, %s, recording to %s\n", session_mode_name(cfg.mode), cfg.input_detail.c_str(), db_path.c_str());
  const SessionResult r = run_session(sm, cfg);
  printer.done();
  std::optional<VisualStats> visual_stats;
  if (visual) {
    // Let the visual thread draw the last published state before stopping it.
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (live_view) {
      live_view->stop();  // ends its streams and closes their connections
      std::fprintf(stderr, "live view: %s\n", live_view_stats_text(live_view->stats()).c_str());
    }
    live_view.reset();
    live_source.reset();
    visual->stop();
    visual_stats = visual->stats();
    std::fprintf(stderr, "render: %s\n", visual_stats_text(*visual_stats).c_str());
    publisher.reset();
    visual.reset();  // its GL context and CT before the key frames' own
  }

  std::string how = r.message;
  if (pilot && r.reason == StopReason::ControllerFinished)
    how += pilot->reached() ? ": the autopilot reached and held the target" : ": the autopilot gave up";
  std::printf("session %lld: %s (%s)\n", static_cast<long long>(r.session_id), session_status_name(r.status), how.c_str());
  std::printf("  %lld steps, %.3f s simulated in %.2f s (%.1fx real time), final state digest %016llx\n",
              static_cast<long long>(r.steps), r.sim_time_s, r.wall_s, r.wall_s > 0 ? r.sim_time_s / r.wall_s : 0.0,
              static_cast<unsigned long long>(r.final_digest));
  if (cfg.mode == SessionMode::Realtime)
    std::printf("  loop: %llu overruns, %llu late steps, period error p99 %.0f us, max %.0f us%s%s\n",
                static_cast<unsigned long long>(r.loop.overruns), static_cast<unsigned long long>(r.loop.late),
                static_cast<double>(r.loop.period_error.p99_ns) * 1e-3, static_cast<double>(r.loop.period_error.max_ns) * 1e-3, r.loop_warnings.empty() ? "" : "; ", r.loop_warnings.c_str());
  if (r.faults.total() > 0) std::printf("  engine faults recovered: %lld\n", static_cast<long long>(r.faults.total()));
  std::printf("metrics:\n");
  print_metrics(r.metrics);
  std::printf("events: %zu\n", r.events.size());
  print_score(r.score);
  std::printf("database: %s (session %lld; endotrainer replay %s --session %lld)\n", db_path.c_str(),
              static_cast<long long>(r.session_id), db_path.c_str(), static_cast<long long>(r.session_id));

  // After a recorder error the database holds only the committed batches: the
  // report is that stored stream's (session_report_input), and when it cannot
  // be read or written either (the disk that failed the recorder), the
  // summary above and the exit code still stand.
  try {
    ReportInput report = session_report_input(db, sm, r, cfg.target_index);
    report.centerline = &sm.bake.model->centerline;
    report.lumen = &sm.bake.model->lumen;
    if (with_key_frames) report.key_frames = session_key_frames(sm, report.samples, cfg.target_index, udp != nullptr);
    if (!report.note.empty()) std::printf("report: %s\n", report.note.c_str());
    std::vector<std::string> files = write_report(report, out_dir);
    files.push_back(write_run_timing(out_dir, r, cfg.mode, visual_stats ? &*visual_stats : nullptr));
    std::printf("report: %s\n", files.size() > 1 ? files[1].c_str() : out_dir.c_str());
    for (const std::string& f : files) std::printf("  %s\n", f.c_str());
  } catch (const std::exception& e) {
    if (r.status == SessionStatus::Complete) throw;
    std::printf("report: none written (%s)\n", e.what());
  }
  if (r.status != SessionStatus::Complete) return kIncomplete;
  return r.score.passed ? kOk : kNotPassed;
}

// The arguments `replay`, `score` and `report` share: DATABASE [--session ID]
// [--scenario FILE], and for the commands that rebuild the Model (`cache`) or
// write files (`out`) --cache/--no-cache and --out. nullopt: --help was printed.
struct RecordedSessionArgs {
  std::string db_path, scenario_override, cache_dir = "out/cache", out_dir = "out/report";
  std::int64_t id = 0;
  bool key_frames = true;  // `report` (out): --no-key-frames
};

std::optional<RecordedSessionArgs> parse_recorded_session_args(const std::vector<std::string>& args,
                                                               const std::string& command, const char* help,
                                                               bool cache, bool out) {
  RecordedSessionArgs r;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      return args[++i];
    };
    if (a == "--help" || a == "-h") {
      std::fputs(help, stdout);
      return std::nullopt;
    } else if (a == "--session") {
      r.id = parse_session_id(a, value());
    } else if (a == "--scenario") {
      r.scenario_override = value();
    } else if (out && a == "--out") {
      r.out_dir = value();
    } else if (out && a == "--no-key-frames") {
      r.key_frames = false;
    } else if (cache && a == "--cache") {
      r.cache_dir = value();
    } else if (cache && a == "--no-cache") {
      r.cache_dir.clear();
    } else if (!a.empty() && a[0] == '-') {
      throw UsageError("unknown option '" + a + "' (see endotrainer " + command + " --help)");
    } else if (r.db_path.empty()) {
      r.db_path = a;
    } else {
      throw UsageError(command + ": more than one database");
    }
  }
  if (r.db_path.empty()) throw UsageError(command + ": no database (see endotrainer " + command + " --help)");
  if (!std::filesystem::exists(r.db_path)) throw InputError(r.db_path, "no such file", "a session database");
  return r;
}

int replay_command(const std::vector<std::string>& args) {
  using namespace endo::trainer;
  const auto parsed = parse_recorded_session_args(args, "replay", kReplayHelp, true, false);
  if (!parsed) return kOk;
  const std::string& db_path = parsed->db_path;
  const std::string& scenario_override = parsed->scenario_override;
  const std::string& cache_dir = parsed->cache_dir;
  const std::int64_t id = parsed->id;
  SessionDatabase db(db_path);
  const SessionInfo info = pick_session(db, id);
  const Scenario scenario = scenario_of(info, scenario_override);
  const std::vector<Sample> recorded = db.load_samples(info.id);
  const auto stored_metrics = db.load_metrics(info.id);
  ScenarioModelOptions mo;
  mo.cache_dir = cache_dir;
  mo.bake_progress = bake_progress_printer();
  const ScenarioModel sm = build_scenario_model(scenario, mo);
  print_model_start(sm);
  std::fprintf(stderr, "replay: session %lld, %zu samples (%s, %s)\n", static_cast<long long>(info.id), recorded.size(),
               info.input_source.c_str(), session_status_name(info.status));
  const auto t0 = std::chrono::steady_clock::now();
  const ReplayCheck c = replay_recorded(sm, info, recorded, stored_metrics, replay_progress_printer("replay"));
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  std::printf("replay of session %lld (%s, %s): %lld recorded, %lld replayed samples in %.2f s\n",
              static_cast<long long>(info.id), info.scenario_id.c_str(), session_status_name(info.status),
              static_cast<long long>(c.recorded_samples), static_cast<long long>(c.replayed_samples), wall);
  if (c.first_mismatch < 0 && c.recorded_samples == c.replayed_samples)
    std::printf("  samples: identical, bit for bit%s\n", c.feedback_force_compared ? "" : " (feedback force not compared: a live device's)");
  else if (c.first_mismatch >= 0)
    std::printf("  samples: %lld differ; first at step %lld: %s\n", static_cast<long long>(c.mismatched_samples),
                static_cast<long long>(c.first_mismatch), c.mismatch_detail.c_str());
  else
    std::printf("  samples: the counts differ\n");
  if (c.digest_checked)
    std::printf("  final state digest: recorded %016llx, replayed %016llx: %s\n",
                static_cast<unsigned long long>(c.recorded_digest), static_cast<unsigned long long>(c.replayed_digest),
                c.digest_match ? "identical" : "DIFFERENT");
  else
    std::printf("  final state digest: none recorded (the session did not finish); replayed %016llx\n",
                static_cast<unsigned long long>(c.replayed_digest));
  if (c.metrics_checked)
    std::printf("  metrics: %s%s\n", c.metrics_match ? "identical" : "DIFFERENT: ", c.metrics_detail.c_str());
  else
    std::printf("  metrics: none stored\n");
  std::printf("%s\n", c.ok() ? "replay: identical" : "replay: MISMATCH");
  return c.ok() ? kOk : kMismatch;
}

int score_command(const std::vector<std::string>& args) {
  using namespace endo::trainer;
  const auto parsed = parse_recorded_session_args(args, "score", kScoreHelp, false, false);
  if (!parsed) return kOk;
  const std::string& db_path = parsed->db_path;
  const std::string& scenario_override = parsed->scenario_override;
  const std::int64_t id = parsed->id;
  SessionDatabase db(db_path);
  const SessionInfo info = pick_session(db, id);
  const Scenario scenario = scenario_of(info, scenario_override);
  const std::vector<Sample> samples = db.load_samples(info.id);
  MetricParams mp = metric_params(scenario, static_cast<std::size_t>(std::max<std::int64_t>(0, info.target_index)));
  mp.sample_period = info.sample_period;
  const Metrics metrics = compute_metrics(samples, mp);
  const Score score = score_session(metrics, scenario.rubric);
  db.store_metrics(info.id, metrics);
  db.store_score(info.id, score);
  std::printf("session %lld: %s, %s, %s, %zu samples (%.3f s)\n", static_cast<long long>(info.id), info.scenario_id.c_str(),
              info.input_source.c_str(), session_status_name(info.status), samples.size(),
              static_cast<double>(samples.size()) * info.sample_period);
  print_score(score);
  return score.passed ? kOk : kNotPassed;
}


int report_command(const std::vector<std::string>& args) {
  using namespace endo::trainer;
  const auto parsed = parse_recorded_session_args(args, "report", kReportHelp, true, true);
  if (!parsed) return kOk;
  const std::string& db_path = parsed->db_path;
  const std::string& scenario_override = parsed->scenario_override;
  const std::string& cache_dir = parsed->cache_dir;
  const std::string& out_dir = parsed->out_dir;
  const std::int64_t id = parsed->id;
  SessionDatabase db(db_path);
  const SessionInfo info = pick_session(db, id);
  const Scenario scenario = scenario_of(info, scenario_override);
  ReportInput report;
  report.scenario = &scenario;
  report.session = info;
  report.samples = db.load_samples(info.id);
  MetricParams mp = metric_params(scenario, static_cast<std::size_t>(std::max<std::int64_t>(0, info.target_index)));
  mp.sample_period = info.sample_period;
  report.events = db.load_events(info.id);
  if (report.events.empty()) report.events = detect_events(report.samples, mp);
  report.metrics = compute_metrics(report.samples, mp);
  report.score = score_session(report.metrics, scenario.rubric);
  ScenarioModelOptions mo;
  mo.cache_dir = cache_dir;
  mo.bake_progress = bake_progress_printer();
  const ScenarioModel sm = build_scenario_model(scenario, mo);
  report.centerline = &sm.bake.model->centerline;
  report.lumen = &sm.bake.model->lumen;
  if (parsed->key_frames)
    report.key_frames = session_key_frames(sm, report.samples, static_cast<std::size_t>(std::max<std::int64_t>(0, info.target_index)),
                                           info.input_source == "device");
  const std::vector<std::string> files = write_report(report, out_dir);
  std::printf("report of session %lld (%s, %s, %zu samples):\n", static_cast<long long>(info.id), info.scenario_id.c_str(),
              session_status_name(info.status), report.samples.size());
  for (const std::string& f : files) std::printf("  %s\n", f.c_str());
  return kOk;
}

}  // namespace

int main(int argc, char** argv) {
  // Mesa's llvmpipe reads LP_NUM_THREADS when it loads: one rasteriser thread
  // keeps the haptic core free (render.h). Set here, before any thread exists
  // (setenv is not thread-safe); the user's own setting wins.
  endo::render::set_llvmpipe_threads_env(1);
  std::vector<std::string> args(argv + 1, argv + argc);
  try {
    if (args.empty()) {
      std::fputs(kHelp, stderr);
      return 2;
    }
    if (args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
      std::fputs(kHelp, stdout);
      return 0;
    }
    const std::string command = args[0];
    args.erase(args.begin());
    if (command == "run") return run_command(args);
    if (command == "replay") return replay_command(args);
    if (command == "score") return score_command(args);
    if (command == "report") return report_command(args);
    if (command == "bake") return bake_command(args);
    if (command == "validate") return validate_command(args);
    if (command == "library") {
      if (!args.empty() && (args[0] == "--help" || args[0] == "-h")) {
        std::puts("usage: endotrainer library [ROOT]\n\nWrite the generated volumes the scenario library refers to\n"
                  "under ROOT (default: the current folder), skipping those that exist.");
        return 0;
      }
      if (args.size() > 1) throw UsageError("library: at most one ROOT folder");
      const auto written = endo::trainer::generate_library_volumes(args.empty() ? "." : args[0]);
      for (const auto& f : written) std::printf("wrote %s\n", f.c_str());
      if (written.empty()) std::puts("library: every volume is present");
      return 0;
    }
    std::fprintf(stderr, "endotrainer: unknown command '%s'\n\n%s", command.c_str(), kHelp);
    return kUsage;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "endotrainer: %s\n", e.what());
    return kUsage;
  } catch (const InputError& e) {
    std::fprintf(stderr, "endotrainer: error: %s\n", e.what());
    return kBadInput;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "endotrainer: internal error: %s\n", e.what());
    return kInternal;
  }
}
