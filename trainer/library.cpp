// Generated inputs of the scenario library (see library.h).
#include "trainer/library.h"

#include <filesystem>

#include "engine/anatomy/volume_io.h"
#include "engine/error.h"

namespace endo::trainer {

std::vector<LibraryVolume> library_volumes() {
  anatomy::PhantomParams renal;
  renal.kind = anatomy::PhantomKind::Renal;
  renal.spacing = Eigen::Vector3d::Constant(1e-3);
  renal.noise_sigma_hu = 15.0;
  renal.seed = 1;
  renal.tortuosity = 1.0;
  renal.supersampling = 3;
  renal = anatomy::cropped_phantom_params(renal, 4e-3);
  return {{"out/phantoms/renal_ct.nrrd", renal, "renal phantom CTA, 1 mm isotropic, 15 HU noise"}};
}

std::vector<std::string> generate_library_volumes(const std::string& root, bool overwrite) {
  namespace fs = std::filesystem;
  std::vector<std::string> written;
  for (const LibraryVolume& v : library_volumes()) {
    const fs::path path = fs::path(root) / v.path;
    std::error_code ec;
    if (!overwrite && fs::exists(path, ec)) continue;
    fs::create_directories(path.parent_path(), ec);
    if (ec) throw InputError(path.parent_path().string(), "cannot create the folder (" + ec.message() + ")", "a writable location");
    anatomy::write_volume(anatomy::make_phantom(v.params).volume, path.string());
    written.push_back(path.string());
  }
  return written;
}

}  // namespace endo::trainer
