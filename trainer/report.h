// Session reports (issue 6 item 7): a versioned JSON document for archiving
// and tools (CI, the instructor's spreadsheets), and one self-contained HTML
// page for the trainee and the instructor — header with PASS/FAIL and the
// overall score, the score breakdown, inline SVG plots (force over time, grade
// timeline, insertion depth, the tip path over the vessel in the AP and the
// lateral projection), the event list and key frames (PNG, base64 inline).
//
// JSON (`"endotrainer_report": 1`). Units are SI and named in the keys
// (`_s`, `_m`, `_n`, `_m3`); a metric carries its unit next to its value.
// Numbers are the shortest text that reads back to the same double
// (std::to_chars); NaN and ±Inf are written as null. 64-bit identifiers that
// a double cannot hold (the scenario digest, the seed) are strings.
// The time series is downsampled to kReportSeriesRate: the samples are cut
// into bins of 1/kReportSeriesRate from the first sample; per bin the report
// gives the first sample's time, insertion, rotation, tip position and target
// distance, the largest feedback and contact force in the bin and the worst
// grade in the bin (so a 1 ms force spike or a brief dangerous excursion is
// not lost). Every value is one of the samples' own values.
//
// HTML. No external resource (no script, font, stylesheet or image from
// elsewhere), no JavaScript; every text that comes from a file or a user
// (scenario title, captions, ids) is HTML-escaped. The plots are decimated to
// their pixel grid so the page size does not grow with the session length:
//   force, insertion : per pixel column, the first, smallest, largest and last
//                      sample (the M4 aggregation of Jugel et al. 2014, "M4: a
//                      visualization-oriented time series data aggregation",
//                      PVLDB 7(10)) — the drawn polyline is the one the full
//                      stream would rasterise to;
//   grade timeline   : one rectangle per run of equal grade over the full
//                      stream (exact boundaries) while there are at most
//                      kMaxGradeRuns runs, else the worst grade per pixel column;
//   tip path         : points at least 0.75 px apart, each with the worst grade
//                      since the previous kept point.
// The event table lists the first kMaxHtmlEvents events (the JSON has all).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "engine/anatomy/centerline_graph.h"
#include "engine/anatomy/mesh.h"
#include "trainer/metrics.h"
#include "trainer/recorder.h"
#include "trainer/scenario.h"
#include "trainer/scoring.h"

namespace endo::trainer {

constexpr int kReportFormatVersion = 1;
constexpr double kReportSeriesRate = 20.0;     // Hz, JSON time series
constexpr std::size_t kMaxGradeRuns = 2000;    // HTML grade band: exact runs up to this many
constexpr std::size_t kMaxHtmlEvents = 500;    // HTML event table rows

struct KeyFrame {
  double time_s = 0;
  std::string caption;
  std::vector<unsigned char> png;  // an encoded PNG (e.g. render::encode_png)
};

struct ReportInput {
  const Scenario* scenario = nullptr;               // may be null (no limits, targets, rubric title)
  SessionInfo session;
  std::vector<Sample> samples;                      // the full stream, time order
  std::vector<Event> events;
  Metrics metrics;
  Score score;
  const anatomy::CenterlineGraph* centerline = nullptr;  // drawn under the tip path (optional)
  const anatomy::TriangleMesh* lumen = nullptr;          // its silhouette is drawn (optional)
  std::vector<KeyFrame> key_frames;
  std::string note;  // e.g. why the record ends early; JSON session.note, a line under the HTML header
};

// Writes <dir>/report.json and <dir>/report.html atomically as a pair
// (write_files_atomic); the folder (and its parents) is created. Both texts are
// produced before anything is written; when either file cannot be written (a
// full disk, a file size limit, a folder in the way) neither new file appears
// and a previous report's pair stays as it was. A reader can still see a
// report.json and a report.html of different sessions during the two renames
// (microseconds), and a process killed between them leaves such a pair (with
// the .old/.tmp files beside it); and should putting the old report.json back
// fail too, the new one stays with the old HTML and the old JSON is kept as
// report.json.old.<pid>, named in the error (write_files_atomic). Returns
// {json path, html path}. Throws endo::InputError naming the folder or the
// file that failed.
std::vector<std::string> write_report(const ReportInput& input, const std::string& dir);

std::string report_json(const ReportInput& input);  // the JSON text
std::string report_html(const ReportInput& input);  // the HTML text

// Helpers exposed for tests.
// JSON string literal (with the quotes): escapes " \ and control characters
// (\b \f \n \r \t, others \u00XX), writes "</" as "<\/"; valid UTF-8 passes
// through, each byte of an invalid sequence becomes \ufffd.
std::string json_quote(const std::string& text);
// Shortest round-trip decimal of a finite double, "null" otherwise.
std::string json_number(double value);
// Escapes & < > " ' for HTML text and attribute values.
std::string html_escape(const std::string& text);
// RFC 4648 base64 (standard alphabet, padded).
std::string base64_encode(const unsigned char* data, std::size_t size);

}  // namespace endo::trainer
