#include "engine/anatomy/mesh_import.h"

#include <cmath>
#include <filesystem>
#include <system_error>

#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

// Appends the triangles of every mesh under `node`, in the scene's frame.
void collect(const aiScene& scene, const aiNode& node, const aiMatrix4x4& parent, double scale, TriangleMesh& out) {
  const aiMatrix4x4 frame = parent * node.mTransformation;
  for (unsigned m = 0; m < node.mNumMeshes; ++m) {
    const aiMesh& mesh = *scene.mMeshes[node.mMeshes[m]];
    const int base = static_cast<int>(out.vertices.size());
    for (unsigned v = 0; v < mesh.mNumVertices; ++v) {
      const aiVector3D p = frame * mesh.mVertices[v];
      out.vertices.emplace_back(scale * static_cast<double>(p.x), scale * static_cast<double>(p.y),
                                scale * static_cast<double>(p.z));
    }
    for (unsigned f = 0; f < mesh.mNumFaces; ++f) {
      const aiFace& face = mesh.mFaces[f];
      if (face.mNumIndices != 3) continue;  // points and lines carry no surface
      out.facets.push_back({base + static_cast<int>(face.mIndices[0]), base + static_cast<int>(face.mIndices[1]),
                            base + static_cast<int>(face.mIndices[2])});
    }
  }
  for (unsigned c = 0; c < node.mNumChildren; ++c) collect(scene, *node.mChildren[c], frame, scale, out);
}

}  // namespace

TriangleMesh import_surface(const std::string& path, double metres_per_unit) {
  if (!(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit)) {
    throw InputError(path, "metres per unit " + std::to_string(metres_per_unit),
                     "a finite positive unit (1e-3 for millimetres)");
  }
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw InputError(path, "no such file", "a surface file (STL, OBJ, PLY)");
  }
  Assimp::Importer importer;
  // Triangulate only: no joining of identical vertices (we weld ourselves), no normals.
  const aiScene* scene = importer.ReadFile(path, aiProcess_Triangulate);
  if (scene == nullptr || scene->mRootNode == nullptr) {
    throw InputError(path, std::string("a file assimp cannot read (") + importer.GetErrorString() + ")",
                     "a surface file (STL, OBJ, PLY)");
  }
  TriangleMesh out;
  collect(*scene, *scene->mRootNode, aiMatrix4x4(), metres_per_unit, out);
  if (out.facets.empty()) {
    throw InputError(path, "no triangles (" + std::to_string(scene->mNumMeshes) + " meshes)",
                     "a surface with at least one triangle");
  }
  return out;
}

}  // namespace endo::anatomy
