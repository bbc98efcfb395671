// FCL's bounding-volume hierarchy over the whole lumen, for distance queries
// (issue 4 item 1: "FCL's BVH (OBBRSS or RSS) for the queries inside").
//
// fcl::BVHModel<fcl::OBBRSSd> (REFERENCES.md: in FCL 0.7 never KDOP or AABB
// trees: they deep-copy the mesh per query and their distance queries are
// unsupported). nearest() asks FCL for the distance between the model and a
// sphere of radius 1e-9 × the lumen's diagonal centred on the query point
// (adding the radius back), and returns the facet FCL reports.
//
// FCL allocates inside its queries: bake time, tests and relocalisation only,
// never the 1 ms step (the step uses nearest_facet of broad_phase.h, which is
// allocation-free and gives the same answer).
#pragma once

#include <memory>
#include <vector>

#include "engine/anatomy/mesh.h"
#include "engine/contact/geometry.h"

namespace endo::contact {

class FclLumen {
 public:
  // Throws InputError for an empty mesh, an index out of range or a zero extent.
  FclLumen(const std::vector<anatomy::Vec3>& vertices, const std::vector<anatomy::Facet>& facets);
  ~FclLumen();
  FclLumen(FclLumen&&) noexcept;
  FclLumen& operator=(FclLumen&&) noexcept;

  struct Nearest {
    int facet = -1;
    double distance = 0.0;  // from the query point to the surface (m)
    Vec3 point = Vec3::Zero();  // nearest surface point (world frame)
    bool ok = false;  // false when the query point is within the probe radius of the surface
  };
  Nearest nearest(const Vec3& p) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace endo::contact
