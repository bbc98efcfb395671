#include "engine/contact/fcl_lumen.h"

#include <string>

#include <fcl/fcl.h>

#include "engine/error.h"

namespace endo::contact {

struct FclLumen::Impl {
  std::shared_ptr<fcl::BVHModel<fcl::OBBRSSd>> model;
  std::shared_ptr<fcl::Sphered> probe;
  double radius = 0.0;
};

FclLumen::FclLumen(const std::vector<anatomy::Vec3>& vertices, const std::vector<anatomy::Facet>& facets)
    : impl_(std::make_unique<Impl>()) {
  const char* where = "FclLumen";
  if (facets.empty()) throw InputError(where, "an empty lumen mesh", "at least one facet");
  const int nv = static_cast<int>(vertices.size());
  Vec3 lo = Vec3::Constant(INFINITY), hi = Vec3::Constant(-INFINITY);
  std::vector<fcl::Triangle> tris;
  tris.reserve(facets.size());
  for (size_t f = 0; f < facets.size(); ++f) {
    for (int v : facets[f]) {
      if (v < 0 || v >= nv) {
        throw InputError(std::string(where) + ": facet " + std::to_string(f), "vertex index " + std::to_string(v),
                         "an index in [0, " + std::to_string(nv) + ")");
      }
      lo = lo.cwiseMin(vertices[static_cast<size_t>(v)]);
      hi = hi.cwiseMax(vertices[static_cast<size_t>(v)]);
    }
    tris.emplace_back(static_cast<size_t>(facets[f][0]), static_cast<size_t>(facets[f][1]),
                      static_cast<size_t>(facets[f][2]));
  }
  const double scale = (hi - lo).norm();
  if (!(scale > 0.0) || !std::isfinite(scale)) throw InputError(where, "a lumen of zero extent", "a finite surface");
  std::vector<fcl::Vector3d> points(vertices.begin(), vertices.end());
  impl_->model = std::make_shared<fcl::BVHModel<fcl::OBBRSSd>>();
  impl_->model->beginModel(static_cast<int>(tris.size()), static_cast<int>(points.size()));
  impl_->model->addSubModel(points, tris);
  impl_->model->endModel();
  impl_->radius = 1e-9 * scale;
  impl_->probe = std::make_shared<fcl::Sphered>(impl_->radius);
}

FclLumen::~FclLumen() = default;
FclLumen::FclLumen(FclLumen&&) noexcept = default;
FclLumen& FclLumen::operator=(FclLumen&&) noexcept = default;

FclLumen::Nearest FclLumen::nearest(const Vec3& p) const {
  Nearest out;
  if (!p.allFinite()) return out;
  fcl::CollisionObjectd mesh(impl_->model, fcl::Transform3d::Identity());
  fcl::Transform3d at = fcl::Transform3d::Identity();
  at.translation() = p;
  fcl::CollisionObjectd probe(impl_->probe, at);
  fcl::DistanceRequestd request(true);
  fcl::DistanceResultd result;
  fcl::distance(&mesh, &probe, request, result);
  if (!(result.min_distance > 0.0)) return out;  // probe touches the surface
  out.facet = result.b1;
  out.distance = result.min_distance + impl_->radius;
  out.point = result.nearest_points[0];
  out.ok = out.facet >= 0;
  return out;
}

}  // namespace endo::contact
