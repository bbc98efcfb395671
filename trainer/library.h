// Generated inputs of the scenario library (scenarios/): the CT volumes that
// volume-based scenarios refer to are produced by the project's own phantom
// generator (engine/anatomy/phantom.h), not downloaded and not kept in git.
#pragma once

#include <string>
#include <vector>

#include "engine/anatomy/phantom.h"

namespace endo::trainer {

struct LibraryVolume {
  std::string path;                // relative to the repository root, e.g. "out/phantoms/renal_ct.nrrd"
  anatomy::PhantomParams params;   // what make_phantom generates
  std::string description;
};

// The volumes the library's scenarios refer to:
//   out/phantoms/renal_ct.nrrd — the renal phantom, 1 mm isotropic, cropped to
//   the anatomy with a 4 mm margin, 15 HU noise, seed 1, tortuosity 1,
//   supersampling 3 (ct_renal_from_volume.yaml).
std::vector<LibraryVolume> library_volumes();

// Writes every library volume under `root` (folders created as needed; files
// written atomically), skipping files that exist unless `overwrite`. Returns
// the paths written. Throws endo::InputError on failure.
std::vector<std::string> generate_library_volumes(const std::string& root, bool overwrite = false);

}  // namespace endo::trainer
