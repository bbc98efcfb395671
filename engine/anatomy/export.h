// Inspection exports that 3D Slicer and ParaView open: meshes (STL, OBJ),
// tetrahedral wall grids and centerlines (VTK legacy), Slicer markups curves.
//
// The engine is in metres; files are written in millimetres by default
// (scale_to_file = 1000 multiplies every coordinate). Coordinates are LPS,
// which Slicer (≥ 4.11) assumes for mesh files; the headers say "SPACE=LPS".
// Scalar arrays are written as given: put the unit in the array name
// (radius_mm, curvature_per_mm, ...) or use write_vtk_centerline, which
// converts the CenterlinePoint fields itself.
//
// Every writer validates its input first (finite coordinates, indices in range,
// array lengths, array names without whitespace) and throws endo::InputError
// naming the file and the offending item; files go through
// endo::write_file_atomic, so nothing half-written is left.
#pragma once

#include <array>
#include <string>
#include <utility>
#include <vector>

#include "engine/anatomy/centerline_graph.h"
#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

// Named per-point or per-cell scalar array.
using NamedArray = std::pair<std::string, std::vector<double>>;
using NamedArrays = std::vector<NamedArray>;

enum class VtkEncoding { ascii, binary };  // binary: big-endian, as the VTK legacy format requires

// Binary STL: 80-byte header, uint32 facet count, 50 bytes per facet
// (float32 normal, three float32 vertices, uint16 0), little-endian.
// File size = 84 + 50·F.
void write_stl(const TriangleMesh& mesh, const std::string& path, double scale_to_file = 1000.0);

// Wavefront OBJ: "v x y z" and 1-based "f a b c" lines.
void write_obj(const TriangleMesh& mesh, const std::string& path, double scale_to_file = 1000.0);

// VTK legacy (version 3.0) UNSTRUCTURED_GRID of linear tetrahedra (cell type 10),
// points as double, with SCALARS arrays under POINT_DATA and CELL_DATA.
void write_vtk_unstructured(const std::string& path, const std::vector<Vec3>& points,
                            const std::vector<std::array<int, 4>>& tets, const NamedArrays& point_scalars = {},
                            const NamedArrays& cell_scalars = {}, VtkEncoding encoding = VtkEncoding::binary,
                            double scale_to_file = 1000.0);

// VTK legacy POLYDATA with one LINES cell per polyline. point_arrays hold one
// value per polyline point, flattened in the same order (polyline 0 first);
// cell_arrays one value per polyline.
void write_vtk_polylines(const std::string& path, const std::vector<std::vector<Vec3>>& polylines,
                         const NamedArrays& point_arrays = {}, const NamedArrays& cell_arrays = {},
                         VtkEncoding encoding = VtkEncoding::binary, double scale_to_file = 1000.0);

// The centerline graph as VTK polylines, one per branch, in mm, with point
// arrays radius_mm, curvature_per_mm, torsion_per_mm, arclength_mm (converted
// from the engine's m and 1/m), plus the caller's extra point arrays (e.g. a
// grade, flattened branch by branch) and the cell array "branch_index".
void write_vtk_centerline(const std::string& path, const CenterlineGraph& graph,
                          const NamedArrays& extra_point_arrays = {}, VtkEncoding encoding = VtkEncoding::binary);

// 3D Slicer markups curve (.mrk.json, schema v1.0.3): one open curve whose
// control points are the polyline's points, LPS, mm. Labels are "<name>-<n>".
void write_markups_curve(const std::string& path, const std::vector<Vec3>& points, const std::string& name);

}  // namespace endo::anatomy
