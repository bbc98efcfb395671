// Inspection exports (see export.h).
//
// Format references: the binary STL layout (3D Systems, 1989); Wavefront OBJ;
// "VTK File Formats" (Kitware, legacy format version 3.0: binary sections are
// big-endian); 3D Slicer markups JSON schema v1.0.3.

#include "engine/anatomy/export.h"

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>

#include "engine/error.h"
#include "engine/file_util.h"

namespace endo::anatomy {

namespace {

std::string num(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

void check_scale(const std::string& path, double scale) {
  if (!std::isfinite(scale) || scale <= 0.0) {
    throw InputError(path + ": scale_to_file", "scale " + num(scale), "a finite scale > 0 (1000 for mm)");
  }
}

void check_points(const std::string& path, const std::vector<Vec3>& points, const char* what) {
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) {
      throw InputError(path + ": " + what + " " + std::to_string(i), "a non-finite coordinate", "finite coordinates");
    }
  }
}

template <std::size_t N>
void check_cells(const std::string& path, const std::vector<std::array<int, N>>& cells, std::size_t n_points,
                 const char* what) {
  for (std::size_t c = 0; c < cells.size(); ++c) {
    for (int v : cells[c]) {
      if (v < 0 || static_cast<std::size_t>(v) >= n_points) {
        throw InputError(path + ": " + what + " " + std::to_string(c), "vertex index " + std::to_string(v),
                         "an index in [0, " + std::to_string(n_points) + ")");
      }
    }
  }
}

void check_arrays(const std::string& path, const NamedArrays& arrays, std::size_t expected, const char* kind) {
  for (std::size_t a = 0; a < arrays.size(); ++a) {
    const auto& [name, values] = arrays[a];
    const std::string where = path + ": " + kind + " array '" + name + "'";
    if (name.empty() || std::any_of(name.begin(), name.end(), [](char c) {
          return std::isspace(static_cast<unsigned char>(c)) || !std::isprint(static_cast<unsigned char>(c));
        })) {
      throw InputError(where, "an empty name or one with whitespace", "a name like radius_mm");
    }
    for (std::size_t b = 0; b < a; ++b) {
      if (arrays[b].first == name) throw InputError(where, "the name is used twice", "distinct array names");
    }
    if (values.size() != expected) {
      throw InputError(where, std::to_string(values.size()) + " values", std::to_string(expected) + " (one per " +
                                                                            (std::string(kind) == "point" ? "point" : "cell") + ")");
    }
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (!std::isfinite(values[i])) {
        throw InputError(where, "non-finite value at index " + std::to_string(i), "finite values");
      }
    }
  }
}

// ---- VTK legacy writing helpers (binary sections are big-endian).

template <class T>
void append_be(std::string& out, T v) {
  unsigned char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if constexpr (std::endian::native == std::endian::little) std::reverse(b, b + sizeof(T));
  out.append(reinterpret_cast<const char*>(b), sizeof(T));
}

class VtkWriter {
 public:
  explicit VtkWriter(VtkEncoding enc) : binary_(enc == VtkEncoding::binary) {}

  void line(const std::string& s) { out_ += s + "\n"; }

  // Values per text line in ASCII (for readability); the binary section ends with "\n".
  void doubles(const std::vector<double>& v, std::size_t per_line) {
    if (binary_) {
      for (double x : v) append_be(out_, x);
      out_ += "\n";
      return;
    }
    for (std::size_t i = 0; i < v.size(); ++i) {
      out_ += num(v[i]);
      out_ += ((i + 1) % per_line == 0 || i + 1 == v.size()) ? "\n" : " ";
    }
  }
  // Integer rows: each row written on its own line in ASCII.
  void int_rows(const std::vector<std::vector<std::int32_t>>& rows) {
    for (const auto& r : rows) {
      if (binary_) {
        for (std::int32_t x : r) append_be(out_, x);
      } else {
        for (std::size_t i = 0; i < r.size(); ++i) {
          out_ += std::to_string(r[i]);
          out_ += (i + 1 == r.size()) ? "\n" : " ";
        }
      }
    }
    if (binary_) out_ += "\n";
  }
  void scalars(const NamedArrays& arrays) {
    for (const auto& [name, values] : arrays) {
      line("SCALARS " + name + " double 1");
      line("LOOKUP_TABLE default");
      doubles(values, 9);
    }
  }
  bool binary() const { return binary_; }
  const std::string& str() const { return out_; }

 private:
  bool binary_;
  std::string out_;
};

void vtk_preamble(VtkWriter& w, const char* title, const char* dataset) {
  w.line("# vtk DataFile Version 3.0");
  w.line(std::string("endotrainer ") + title + " SPACE=LPS");  // Slicer reads the coordinate system from here
  w.line(w.binary() ? "BINARY" : "ASCII");
  w.line(std::string("DATASET ") + dataset);
}

void vtk_points(VtkWriter& w, const std::vector<Vec3>& points, double scale) {
  w.line("POINTS " + std::to_string(points.size()) + " double");
  std::vector<double> flat;
  flat.reserve(points.size() * 3);
  for (const Vec3& p : points) {
    for (int d = 0; d < 3; ++d) flat.push_back(p[d] * scale);
  }
  w.doubles(flat, 3);
}

void check_int32_count(const std::string& path, std::size_t n, const char* what) {
  if (n > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max())) {
    throw InputError(path + ": " + what, std::to_string(n) + " entries", "fewer than 2^31 (VTK legacy int32 cells)");
  }
}

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (u < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\u%04x", u);
      out += buf;
    } else {
      out += c;
    }
  }
  return out;
}

}  // namespace

void write_stl(const TriangleMesh& mesh, const std::string& path, double scale_to_file) {
  check_scale(path, scale_to_file);
  check_points(path, mesh.vertices, "vertex");
  check_cells(path, mesh.facets, mesh.vertices.size(), "facet");
  if (mesh.facets.size() > std::numeric_limits<std::uint32_t>::max()) {
    throw InputError(path + ": facets", std::to_string(mesh.facets.size()) + " facets", "fewer than 2^32 (binary STL)");
  }
  std::string out;
  out.reserve(84 + 50 * mesh.facets.size());
  // The header must not begin with "solid" (readers would take the file for ASCII STL).
  std::string header = "endotrainer binary STL; units: ";
  header += scale_to_file == 1000.0 ? std::string("mm") : (scale_to_file == 1.0 ? std::string("m") : "m x " + num(scale_to_file));
  header += "; SPACE=LPS";
  header.resize(80, ' ');
  out += header;
  const auto append_le = [&out](auto v) {
    unsigned char b[sizeof(v)];
    std::memcpy(b, &v, sizeof(v));
    if constexpr (std::endian::native == std::endian::big) std::reverse(b, b + sizeof(v));
    out.append(reinterpret_cast<const char*>(b), sizeof(v));
  };
  append_le(static_cast<std::uint32_t>(mesh.facets.size()));
  for (std::size_t f = 0; f < mesh.facets.size(); ++f) {
    const Vec3 n = facet_normal(mesh, static_cast<int>(f));  // unit, or zero when degenerate
    for (int d = 0; d < 3; ++d) append_le(static_cast<float>(n[d]));
    for (int v : mesh.facets[f]) {
      const Vec3& p = mesh.vertices[static_cast<std::size_t>(v)];
      for (int d = 0; d < 3; ++d) append_le(static_cast<float>(p[d] * scale_to_file));
    }
    append_le(std::uint16_t{0});
  }
  write_file_atomic(path, out);
}

void write_obj(const TriangleMesh& mesh, const std::string& path, double scale_to_file) {
  check_scale(path, scale_to_file);
  check_points(path, mesh.vertices, "vertex");
  check_cells(path, mesh.facets, mesh.vertices.size(), "facet");
  std::string out = "# endotrainer OBJ; units: ";
  out += scale_to_file == 1000.0 ? std::string("mm") : "m x " + num(scale_to_file);
  out += "; SPACE=LPS\n";
  for (const Vec3& p : mesh.vertices) {
    out += "v " + num(p[0] * scale_to_file) + " " + num(p[1] * scale_to_file) + " " + num(p[2] * scale_to_file) + "\n";
  }
  for (const Facet& f : mesh.facets) {
    out += "f " + std::to_string(f[0] + 1) + " " + std::to_string(f[1] + 1) + " " + std::to_string(f[2] + 1) + "\n";
  }
  write_file_atomic(path, out);
}

void write_vtk_unstructured(const std::string& path, const std::vector<Vec3>& points,
                            const std::vector<std::array<int, 4>>& tets, const NamedArrays& point_scalars,
                            const NamedArrays& cell_scalars, VtkEncoding encoding, double scale_to_file) {
  check_scale(path, scale_to_file);
  check_points(path, points, "point");
  check_cells(path, tets, points.size(), "tetrahedron");
  check_arrays(path, point_scalars, points.size(), "point");
  check_arrays(path, cell_scalars, tets.size(), "cell");
  check_int32_count(path, tets.size() * 5, "tetrahedra");
  VtkWriter w(encoding);
  vtk_preamble(w, "wall tetrahedra", "UNSTRUCTURED_GRID");
  vtk_points(w, points, scale_to_file);
  w.line("CELLS " + std::to_string(tets.size()) + " " + std::to_string(tets.size() * 5));
  std::vector<std::vector<std::int32_t>> rows;
  rows.reserve(tets.size());
  for (const auto& t : tets) rows.push_back({4, t[0], t[1], t[2], t[3]});
  w.int_rows(rows);
  w.line("CELL_TYPES " + std::to_string(tets.size()));
  // VTK_TETRA = 10.
  std::vector<std::vector<std::int32_t>> types(tets.size(), std::vector<std::int32_t>{10});
  w.int_rows(types);
  if (!point_scalars.empty()) {
    w.line("POINT_DATA " + std::to_string(points.size()));
    w.scalars(point_scalars);
  }
  if (!cell_scalars.empty()) {
    w.line("CELL_DATA " + std::to_string(tets.size()));
    w.scalars(cell_scalars);
  }
  write_file_atomic(path, w.str());
}

void write_vtk_polylines(const std::string& path, const std::vector<std::vector<Vec3>>& polylines,
                         const NamedArrays& point_arrays, const NamedArrays& cell_arrays, VtkEncoding encoding,
                         double scale_to_file) {
  check_scale(path, scale_to_file);
  std::vector<Vec3> points;
  for (const auto& pl : polylines) points.insert(points.end(), pl.begin(), pl.end());
  check_points(path, points, "polyline point");
  check_arrays(path, point_arrays, points.size(), "point");
  check_arrays(path, cell_arrays, polylines.size(), "cell");
  check_int32_count(path, points.size() + polylines.size(), "polyline points");
  VtkWriter w(encoding);
  vtk_preamble(w, "centerline", "POLYDATA");
  vtk_points(w, points, scale_to_file);
  w.line("LINES " + std::to_string(polylines.size()) + " " + std::to_string(points.size() + polylines.size()));
  std::vector<std::vector<std::int32_t>> rows;
  rows.reserve(polylines.size());
  std::int32_t next = 0;
  for (const auto& pl : polylines) {
    std::vector<std::int32_t> r;
    r.reserve(pl.size() + 1);
    r.push_back(static_cast<std::int32_t>(pl.size()));
    for (std::size_t i = 0; i < pl.size(); ++i) r.push_back(next++);
    rows.push_back(std::move(r));
  }
  w.int_rows(rows);
  if (!point_arrays.empty()) {
    w.line("POINT_DATA " + std::to_string(points.size()));
    w.scalars(point_arrays);
  }
  if (!cell_arrays.empty()) {
    w.line("CELL_DATA " + std::to_string(polylines.size()));
    w.scalars(cell_arrays);
  }
  write_file_atomic(path, w.str());
}

void write_vtk_centerline(const std::string& path, const CenterlineGraph& graph,
                          const NamedArrays& extra_point_arrays, VtkEncoding encoding) {
  constexpr double kMm = 1000.0;  // m → mm; 1/m → 1/mm divides by the same factor
  std::vector<std::vector<Vec3>> polylines;
  NamedArrays arrays = {{"radius_mm", {}}, {"curvature_per_mm", {}}, {"torsion_per_mm", {}}, {"arclength_mm", {}}};
  NamedArrays cells = {{"branch_index", {}}};
  for (std::size_t b = 0; b < graph.branches.size(); ++b) {
    const auto& br = graph.branches[b];
    std::vector<Vec3> pl;
    pl.reserve(br.points.size());
    for (const auto& p : br.points) {
      pl.push_back(p.position);
      arrays[0].second.push_back(p.radius * kMm);
      arrays[1].second.push_back(p.curvature / kMm);
      arrays[2].second.push_back(p.torsion / kMm);
      arrays[3].second.push_back(p.arclength * kMm);
    }
    polylines.push_back(std::move(pl));
    cells[0].second.push_back(static_cast<double>(b));
  }
  arrays.insert(arrays.end(), extra_point_arrays.begin(), extra_point_arrays.end());
  write_vtk_polylines(path, polylines, arrays, cells, encoding, kMm);
}

void write_markups_curve(const std::string& path, const std::vector<Vec3>& points, const std::string& name) {
  check_points(path, points, "control point");
  constexpr double kMm = 1000.0;
  const std::string label = json_escape(name.empty() ? std::string("C") : name);
  std::string out;
  out += "{\n";
  out += "  \"@schema\": \"https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/"
         "Schema/markups-schema-v1.0.3.json#\",\n";
  out += "  \"markups\": [\n";
  out += "    {\n";
  out += "      \"type\": \"Curve\",\n";
  out += "      \"coordinateSystem\": \"LPS\",\n";
  out += "      \"coordinateUnits\": \"mm\",\n";
  out += "      \"locked\": true,\n";
  out += "      \"labelFormat\": \"" + label + "-%d\",\n";
  out += "      \"controlPoints\": [\n";
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Vec3 p = points[i] * kMm;
    out += "        {\"id\": \"" + std::to_string(i + 1) + "\", \"label\": \"" + label + "-" + std::to_string(i + 1) +
           "\", \"position\": [" + num(p[0]) + ", " + num(p[1]) + ", " + num(p[2]) +
           "], \"positionStatus\": \"defined\"}";
    out += (i + 1 == points.size()) ? "\n" : ",\n";
  }
  out += "      ],\n";
  out += "      \"measurements\": []\n";
  out += "    }\n";
  out += "  ]\n";
  out += "}\n";
  write_file_atomic(path, out);
}

}  // namespace endo::anatomy
