// The `endotrainer` command.
//
//   endotrainer bake --phantom renal|arch [options]      generate and bake a phantom
//   endotrainer bake --volume FILE --seed-mm X,Y,Z … --entry-mm X,Y,Z [options]
//   endotrainer bake --surface FILE --units mm --entry-mm X,Y,Z [options]
//
// Exit codes: 0 success, 1 bad input (the message names the file/field), 2 usage.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "engine/anatomy/bake.h"
#include "engine/error.h"
#include "engine/file_util.h"
#include "trainer/library.h"
#include "trainer/scenario.h"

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
  bake        bake a vessel Model from a scenario, a phantom, a CT volume or a surface mesh
  library     generate the inputs the scenario library refers to (CT volumes under out/phantoms/)
  validate    check scenario files: every error with file:line:column, field, found, expected

Run 'endotrainer COMMAND --help' for a command's options.
)";

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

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
  if (v != std::floor(v) || v < lo) throw UsageError(option + ": expected an integer ≥ " + std::to_string(lo));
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
  const bool tty = isatty(STDERR_FILENO) != 0;
  options.progress = [tty](const BakeStage& stage, int index, int count, bool done) {
    if (!done) {
      std::fprintf(stderr, tty ? "[%d/%d] %-16s ..." : "[%d/%d] %-16s\n", index + 1, count, stage.name.c_str());
    } else {
      if (tty) std::fprintf(stderr, "\r[%d/%d] %-16s", index + 1, count, stage.name.c_str());
      else std::fprintf(stderr, "      %-16s", "");
      std::fprintf(stderr, " %7.2f s  %s\n", stage.seconds, stage.detail.c_str());
    }
  };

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

}  // namespace

int main(int argc, char** argv) {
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
    return 2;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "endotrainer: %s\n", e.what());
    return 2;
  } catch (const InputError& e) {
    std::fprintf(stderr, "endotrainer: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "endotrainer: internal error: %s\n", e.what());
    return 3;
  }
}
