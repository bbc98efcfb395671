// Surface import through assimp: STL (ASCII and binary), OBJ, PLY and the other
// formats assimp reads.
//
// The file's polygons are triangulated; vertices are NOT joined (repair_surface
// welds them with a tolerance relative to the mesh's scale) and no normals are
// read (orientation comes from the winding and is checked by repair). Node
// transforms of the file's scene graph are applied. Coordinates are scaled to
// metres by the caller's unit, once, here at the file edge.
#pragma once

#include <string>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

// metres_per_unit: 1e-3 for a file in millimetres, 1 for metres.
// Throws InputError (where = path) for a missing or unreadable file, a format
// assimp cannot read (with assimp's message), a file without triangles, or a
// metres_per_unit that is not a finite positive number.
TriangleMesh import_surface(const std::string& path, double metres_per_unit);

}  // namespace endo::anatomy
